"""On-disk dataset format shared by real rigs, the simulator and the service capture.

```
ROOT/dataset.json          {"pixel_size_um", "tip_diameter_um", "modality", "source", ...}
ROOT/images/NAME.png|tif   8- or 16-bit, grey or RGB(A); float32 TIFF (also .tiff, .jpg, .jpeg,
                           .bmp on read)
ROOT/contacts/NAME.csv     header x,y,height_um[,kind]; x = column, y = row in pixels, µm
ROOT/depth/NAME.tif        optional float32 (H, W) µm dense ground truth (synthetic only)
```

Every field of ``dataset.json`` is optional (defaults: 0.293 µm/px, 0.5 µm tip,
modality and source ``"unknown"``); unknown keys are kept in ``DatasetMeta.extra``.
A folder with no ``dataset.json`` reads with the defaults.

Images are read by the service's own decoder (celldepth.core.imageio.decode_image: a TIFF's
first page, bool as uint8 0/255, other floats as float32), so a sample reads back exactly as
the engine decodes the same file. Writes are atomic: a hidden temporary ``.NAME.*.tmp`` in
the same folder (never matched by the reader), fsync, rename, fsync of the folder; a sample's
image is renamed into place last, so a reader never sees half a sample, even after a crash.
Contacts are written with Python's shortest round-trip float repr: they read back exactly.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import tifffile

from celldepth.core import depthio, imageio
from celldepth.core.errors import CellDepthError, DatasetError

IMAGE_EXTENSIONS = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp")
KINDS = ("cell", "substrate", "unknown")
DEFAULT_PIXEL_SIZE_UM = 0.293
DEFAULT_TIP_DIAMETER_UM = 0.5
_META_KEYS = ("pixel_size_um", "tip_diameter_um", "modality", "source")


@dataclass
class DatasetMeta:
    """``dataset.json``: pixel size (µm/px), tip outer diameter (µm), modality, source."""

    pixel_size_um: float = DEFAULT_PIXEL_SIZE_UM
    tip_diameter_um: float = DEFAULT_TIP_DIAMETER_UM
    modality: str = "unknown"
    source: str = "unknown"
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "pixel_size_um": self.pixel_size_um,
            "tip_diameter_um": self.tip_diameter_um,
            "modality": self.modality,
            "source": self.source,
        }
        out.update({k: v for k, v in self.extra.items() if k not in out})
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any], where: str = "dataset.json") -> DatasetMeta:
        if not isinstance(data, dict):
            raise DatasetError(f"{where}: expected a JSON object, got {type(data).__name__}")
        meta = cls(extra={k: v for k, v in data.items() if k not in _META_KEYS})
        for key in ("pixel_size_um", "tip_diameter_um"):
            if key in data:
                value = data[key]
                if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                    raise DatasetError(f"{where}: {key} must be a positive number, got {value!r}")
                setattr(meta, key, float(value))
        for key in ("modality", "source"):
            if key in data:
                setattr(meta, key, str(data[key]))
        return meta


@dataclass
class SampleContacts:
    """Contacts of one sample (ContactSet-like): ``points`` (N, 3) float64 x, y, height_um."""

    points: np.ndarray
    kinds: list[str]
    merged: int = 0

    def __len__(self) -> int:
        return len(self.kinds)


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path``: hidden temporary file ``.NAME.*.tmp`` in the same folder,
    fsync, rename over ``path``, fsync of the folder (so the rename survives a power loss)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def parse_contacts_csv(text: str, where: str = "contacts") -> SampleContacts:
    """Parse ``x,y,height_um[,kind]`` CSV text; errors name the file and data row (0-based)."""
    rows = list(csv.reader(io.StringIO(text.lstrip("\ufeff"))))
    rows = [r for r in rows if r and any(c.strip() for c in r)]
    if not rows:
        raise DatasetError(f"{where}: empty file, expected header x,y,height_um[,kind]")
    header = [c.strip().lower() for c in rows[0]]
    if header[:3] != ["x", "y", "height_um"] or len(header) > 4 or header[3:] not in ([], ["kind"]):
        raise DatasetError(f"{where}: header must be x,y,height_um[,kind], got {','.join(header)}")
    points = np.zeros((len(rows) - 1, 3), dtype=np.float64)
    kinds: list[str] = []
    for i, row in enumerate(rows[1:]):
        if len(row) != len(header):
            raise DatasetError(f"{where}: row {i}: expected {len(header)} fields, got {len(row)}")
        try:
            points[i] = [float(c) for c in row[:3]]
        except ValueError as exc:
            raise DatasetError(f"{where}: row {i}: not a number ({exc})") from None
        kind = row[3].strip().lower() if len(row) == 4 else "unknown"
        if kind not in KINDS:
            raise DatasetError(f"{where}: row {i}: kind must be one of {KINDS}, got {kind!r}")
        kinds.append(kind)
    if not np.isfinite(points).all():
        bad = int(np.flatnonzero(~np.isfinite(points).all(axis=1))[0])
        raise DatasetError(f"{where}: row {bad}: non-finite value")
    return SampleContacts(points=points, kinds=kinds)


def format_contacts_csv(points: np.ndarray, kinds: Sequence[str]) -> str:
    """CSV text ``x,y,height_um,kind`` for (N, 3) points (pixels, µm), each number in Python's
    shortest round-trip repr (it parses back to the same float64)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(kinds) != len(pts):
        raise ValueError(f"kinds: {len(kinds)} entries for {len(pts)} points")
    lines = ["x,y,height_um,kind"]
    for (x, y, h), k in zip(pts.tolist(), kinds, strict=True):
        if k not in KINDS:
            raise ValueError(f"kinds: {k!r} is not one of {KINDS}")
        lines.append(f"{x!r},{y!r},{h!r},{k}")
    return "\n".join(lines) + "\n"


def read_image(path: Path) -> np.ndarray:
    """The image as the engine decodes the same bytes (celldepth.core.imageio.decode_image, no
    size limits): (H, W) or (H, W, 3|4) uint8/uint16 (float32 for float TIFFs), RGB(A) order."""
    data = path.read_bytes()
    try:
        return imageio.decode_image(data, max_bytes=len(data), max_pixels=2**62)
    except CellDepthError as exc:  # its errors name the request field "image": name the file
        reason = exc.errors[0].reason if exc.errors else exc.detail
        raise DatasetError(f"{path}: cannot decode image ({reason})") from None


def encode_image(image: np.ndarray) -> tuple[str, bytes]:
    """(extension, bytes) storing ``image`` losslessly: uint8/uint16 (H, W) or (H, W, 3|4) as
    PNG, float32 (H, W) or (H, W, 3|4) as a float32 TIFF."""
    img = np.asarray(image)
    if img.dtype == np.float32:
        out = io.BytesIO()
        tifffile.imwrite(out, img, photometric="minisblack" if img.ndim == 2 else "rgb")
        return ".tif", out.getvalue()
    return ".png", encode_png(img)


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of a uint8/uint16 grey (H, W) or RGB (H, W, 3) image."""
    img = np.asarray(image)
    if img.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"image: dtype must be uint8 or uint16, got {img.dtype}")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR if img.shape[2] == 3 else cv2.COLOR_RGBA2BGRA)
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise ValueError("image: PNG encoding failed")
    return buf.tobytes()


def write_meta(root: str | Path, meta: DatasetMeta) -> None:
    """Write ``ROOT/dataset.json`` (atomic)."""
    text = json.dumps(meta.to_json(), indent=2, sort_keys=False) + "\n"
    atomic_write(Path(root) / "dataset.json", text.encode())


def write_sample(
    root: str | Path,
    name: str,
    image: np.ndarray,
    points: np.ndarray,
    kinds: Sequence[str],
    depth: np.ndarray | None = None,
) -> Path:
    """Write ``contacts/NAME.csv``, optionally ``depth/NAME.tif``, then ``images/NAME.png``
    (``.tif`` for a float32 image, :func:`encode_image`); returns the image's path.

    ``image`` uint8/uint16/float32 (H, W) or (H, W, 3|4); ``points`` (N, 3) x, y (px), height
    (µm); ``depth`` float32 (H, W) µm. The image is written last so that a sample is listed
    only once all its files exist.
    """
    if not name or "/" in name or "\\" in name or name.startswith("."):
        raise ValueError(f"name: {name!r} is not a plain file stem")
    root = Path(root)
    img = np.asarray(image)
    if depth is not None:
        d = np.asarray(depth, dtype=np.float32)
        if d.shape != img.shape[:2]:
            raise ValueError(f"depth: shape {d.shape} differs from image shape {img.shape[:2]}")
        atomic_write(root / "depth" / f"{name}.tif", depthio.encode_tiff_f32(d))
    atomic_write(root / "contacts" / f"{name}.csv", format_contacts_csv(points, kinds).encode())
    ext, data = encode_image(img)
    atomic_write(root / "images" / f"{name}{ext}", data)
    return root / "images" / f"{name}{ext}"


class Dataset:
    """Read a dataset folder (real rig or synthetic). ``names`` are image stems, sorted."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(f"{self.root}: dataset folder does not exist")
        self.meta = self._read_meta()
        self._images = self._index_images()
        self.names: list[str] = sorted(self._images)

    def _read_meta(self) -> DatasetMeta:
        path = self.root / "dataset.json"
        if not path.exists():
            return DatasetMeta()
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise DatasetError(f"{path}: invalid JSON ({exc})") from None
        return DatasetMeta.from_json(data, where=str(path))

    def _index_images(self) -> dict[str, Path]:
        folder = self.root / "images"
        if not folder.is_dir():
            raise DatasetError(f"{folder}: missing images/ folder")
        found: dict[str, Path] = {}
        for path in sorted(folder.iterdir()):
            if path.name.startswith(".") or path.suffix.lower() not in IMAGE_EXTENSIONS:
                continue
            if path.stem in found:
                raise DatasetError(
                    f"{folder}: two images named {path.stem!r}: "
                    f"{found[path.stem].name} and {path.name}"
                )
            found[path.stem] = path
        return found

    def __len__(self) -> int:
        return len(self.names)

    def _check(self, name: str) -> None:
        if name not in self._images:
            raise KeyError(f"{self.root}: no image named {name!r} in images/")

    def image_path(self, name: str) -> Path:
        self._check(name)
        return self._images[name]

    def image(self, name: str) -> np.ndarray:
        """The image as stored: (H, W) or (H, W, C) uint8/uint16 (RGB order)."""
        return read_image(self.image_path(name))

    def contacts_path(self, name: str) -> Path:
        self._check(name)
        return self.root / "contacts" / f"{name}.csv"

    def contacts(self, name: str) -> SampleContacts:
        """Contacts of ``name``: points (N, 3) float64 x, y (px), height_um; kinds."""
        path = self.contacts_path(name)
        if not path.exists():
            raise DatasetError(
                f"{path}: missing contacts file for image {name!r} "
                f"(expected contacts/{name}.csv with header x,y,height_um[,kind])"
            )
        return parse_contacts_csv(path.read_text(encoding="utf-8"), where=str(path))

    def has_depth(self, name: str) -> bool:
        self._check(name)
        return (self.root / "depth" / f"{name}.tif").exists()

    def depth(self, name: str) -> np.ndarray | None:
        """Dense ground truth float32 (H, W) µm, or None when ``depth/NAME.tif`` is absent."""
        if not self.has_depth(name):
            return None
        d = tifffile.imread(self.root / "depth" / f"{name}.tif")
        return np.asarray(d, dtype=np.float32)
