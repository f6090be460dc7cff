"""Capture for retraining (``--capture-dir DIR``, off by default).

Each successful /v1/complete becomes one sample of the dataset format (DESIGN.md):
``contacts/NAME.csv`` then ``images/NAME.png|tif``. Every file is written to a hidden temporary
name, fsynced and renamed. ``service.core.dataset.Dataset`` lists samples by their image, so the
image is renamed into place LAST: a sample is visible exactly when it is complete, and a crash
(even kill -9) never exposes half a sample. Leftover temporary files and contacts without an
image are removed when capture starts. A failing write
(full disk, permissions) is logged and counted, and never fails the request.

Requests whose pixel size differs from DIR's ``dataset.json`` go to the sub-dataset
``DIR/px{SIZE}um/`` so one dataset never mixes scales.
"""

from __future__ import annotations

import json
import logging
import os
import re
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np

from service.metrics import Metrics

log = logging.getLogger("celldepth.capture")
MAX_PENDING = 32
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
TIFF_MAGICS = (b"II*\x00", b"MM\x00*")


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a hidden temp file in the same folder, fsync, rename."""
    tmp = path.parent / f".{path.name}.{uuid.uuid4().hex[:8]}.tmp"
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def image_file(data: bytes) -> tuple[str, bytes]:
    """(extension, bytes) to store: PNG/TIFF verbatim, others re-encoded losslessly as PNG."""
    if data.startswith(PNG_MAGIC):
        return ".png", data
    if data.startswith(TIFF_MAGICS):
        return ".tif", data
    arr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if arr is None:
        raise ValueError("cannot decode image for capture")
    ok, buf = cv2.imencode(".png", arr)
    if not ok:
        raise ValueError("cannot re-encode image as PNG")
    return ".png", buf.tobytes()


def contacts_csv(points: np.ndarray, kinds: list[str]) -> bytes:
    """CSV ``x,y,height_um,kind`` of (N,3) points (pixels, pixels, µm)."""
    rows = ["x,y,height_um,kind"]
    for (x, y, h), kind in zip(points.tolist(), kinds, strict=True):
        rows.append(f"{x!r},{y!r},{h!r},{kind}")
    return ("\n".join(rows) + "\n").encode()


class Capture:
    """Background writer of samples into a dataset folder."""

    def __init__(self, root: Path, metrics: Metrics, tip_diameter_um: float = 0.5) -> None:
        self.root = Path(root)
        self.metrics = metrics
        self.tip_diameter_um = tip_diameter_um
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="capture")
        self._pending = 0
        self._lock = threading.Lock()
        self._count = 0
        self.root.mkdir(parents=True, exist_ok=True)
        self.recover(self.root)

    @staticmethod
    def recover(root: Path) -> int:
        """Delete temp files and contacts without an image under root (and sub-datasets)."""
        removed = 0
        for tmp in root.rglob(".*.tmp"):
            tmp.unlink(missing_ok=True)
            removed += 1
        for contacts in root.rglob("contacts"):
            images = contacts.parent / "images"
            stems = {p.stem for p in images.iterdir()} if images.is_dir() else set()
            for csv in contacts.glob("*.csv"):
                if csv.stem not in stems:
                    csv.unlink(missing_ok=True)
                    removed += 1
        return removed

    def submit(
        self, image: bytes, points: np.ndarray, kinds: list[str], pixel_size_um: float, rid: str
    ) -> None:
        """Queue one sample; drops it (logged) when MAX_PENDING writes are already waiting."""
        with self._lock:
            if self._pending >= MAX_PENDING:
                self.metrics.captures.labels("dropped").inc()
                log.warning("capture queue full; sample %s dropped", rid)
                return
            self._pending += 1
        self._pool.submit(self._write_logged, image, points.copy(), list(kinds), pixel_size_um, rid)

    def _write_logged(
        self, image: bytes, points: np.ndarray, kinds: list[str], px: float, rid: str
    ) -> None:
        try:
            name = self.write(image, points, kinds, px, rid)
            self.metrics.captures.labels("ok").inc()
            log.debug("captured %s", name)
        except Exception as exc:  # full disk, permissions, undecodable image: never the request's
            self.metrics.captures.labels("failed").inc()
            log.error("capture of %s failed: %s", rid, exc)
        finally:
            with self._lock:
                self._pending -= 1

    def write(self, image: bytes, points: np.ndarray, kinds: list[str], px: float, rid: str) -> str:
        """Write one sample synchronously; returns its NAME."""
        folder = self._dataset_for(px)
        with self._lock:
            self._count += 1
            n = self._count
        safe = re.sub(r"[^A-Za-z0-9_-]", "", rid)[:24] or "req"
        name = f"{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}-{safe}-{n:06d}"
        ext, data = image_file(image)
        for sub in ("images", "contacts"):
            (folder / sub).mkdir(exist_ok=True)
        atomic_write(folder / "contacts" / f"{name}.csv", contacts_csv(points, kinds))
        atomic_write(folder / "images" / f"{name}{ext}", data)  # last: makes the sample visible
        return name

    def _dataset_for(self, px: float) -> Path:
        meta_path = self.root / "dataset.json"
        if not meta_path.exists():
            self._write_meta(self.root, px)
            return self.root
        root_px = float(json.loads(meta_path.read_text())["pixel_size_um"])
        if abs(root_px - px) <= 1e-9 * max(1.0, px):
            return self.root
        sub = self.root / f"px{px:g}um"
        sub.mkdir(exist_ok=True)
        if not (sub / "dataset.json").exists():
            self._write_meta(sub, px)
        return sub

    def _write_meta(self, folder: Path, px: float) -> None:
        meta = {
            "pixel_size_um": px,
            "tip_diameter_um": self.tip_diameter_um,
            "modality": "unknown",
            "source": "celldepth serve --capture-dir",
        }
        atomic_write(folder / "dataset.json", (json.dumps(meta, indent=2) + "\n").encode())

    def close(self, wait: bool = True) -> None:
        self._pool.shutdown(wait=wait)
