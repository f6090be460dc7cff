"""Request payloads the contract tests generate themselves: images (numpy + cv2.imencode) and
contacts on a known plane, so that an exact answer is known for the interpolating methods.

Coordinates: x = column, y = row, pixel centres at integers, origin top-left. Heights in µm.
"""

from __future__ import annotations

import base64
import io
import json
import struct
import zlib
from collections.abc import Sequence

import cv2
import numpy as np
import tifffile

# A tilted plane (µm) over the image: linear interpolation reproduces it exactly inside the hull.
PLANE = (1.0, 0.01, 0.02)  # height_um = a + b·x + c·y
# the service's non-network methods
CLASSICAL = ("delaunay", "nearest", "bilinear", "ellipse", "edge-aware")
SHAPE = (48, 64)  # (H, W) pixels: small, so that every request is cheap


def plane_height(x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
    """Height in µm of the reference plane at pixel (x, y)."""
    a, b, c = PLANE
    return np.asarray(a + b * np.asarray(x) + c * np.asarray(y), dtype=np.float64)


def make_image(
    rng: np.random.Generator,
    shape: tuple[int, int] = SHAPE,
    dtype: type = np.uint8,
    channels: int = 0,
) -> np.ndarray:
    """A cell-dish-like test image: smooth blobs on a flat background plus noise.

    Returns (H, W) or (H, W, channels) array of ``dtype`` (uint8 or uint16).
    """
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    img = np.full(shape, 0.5)
    for _ in range(4):
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        r = rng.uniform(4, max(5.0, min(h, w) / 3))
        img += 0.3 * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * r * r))
    img += rng.normal(0.0, 0.02, shape)
    top = float(np.iinfo(dtype).max)
    out = (np.clip(img / img.max(), 0, 1) * top).astype(dtype)
    if channels:
        out = np.repeat(out[..., None], channels, axis=2)
    return out


def encode(image: np.ndarray, ext: str = ".png") -> bytes:
    """Encode an array as an image file (``.png``, ``.tif``, ``.jpg``, ``.bmp``) with OpenCV.

    OpenCV writes TIFF LZW-compressed; ``ext=".tif-raw"`` writes an uncompressed TIFF (tifffile).
    """
    if ext == ".tif-raw":
        out = io.BytesIO()
        tifffile.imwrite(out, image, photometric="rgb" if image.ndim == 3 else "minisblack")
        return out.getvalue()
    ok, buf = cv2.imencode(ext, image)
    assert ok, f"cv2.imencode({ext}) failed"
    return buf.tobytes()


def png_bytes(rng: np.random.Generator, shape: tuple[int, int] = SHAPE) -> bytes:
    """An 8-bit grey PNG of ``shape``."""
    return encode(make_image(rng, shape), ".png")


def plane_contacts(
    rng: np.random.Generator, shape: tuple[int, int] = SHAPE, n: int = 30
) -> list[dict[str, float | str]]:
    """``n`` contacts at distinct integer pixels on the reference plane, the 4 corners included.

    The corners make the convex hull the whole image, so a linear fill equals the plane everywhere.
    """
    h, w = shape
    corners = [(0, 0), (w - 1, 0), (0, h - 1), (w - 1, h - 1)]
    chosen = set(corners)
    while len(chosen) < n:
        chosen.add((int(rng.integers(0, w)), int(rng.integers(0, h))))
    out: list[dict[str, float | str]] = []
    for x, y in sorted(chosen):
        kind = "substrate" if (x + y) % 3 == 0 else "cell"
        out.append(
            {"x": float(x), "y": float(y), "height_um": float(plane_height(x, y)), "kind": kind}
        )
    return out


def contacts_json(contacts: Sequence[dict[str, float | str]]) -> str:
    return json.dumps(list(contacts))


def contacts_csv(contacts: Sequence[dict[str, float | str]]) -> str:
    """CSV text with header ``x,y,height_um,kind``."""
    rows = ["x,y,height_um,kind"]
    rows += [f"{c['x']},{c['y']},{c['height_um']},{c.get('kind', 'unknown')}" for c in contacts]
    return "\n".join(rows) + "\n"


def b64(data: bytes) -> str:
    return base64.b64encode(data).decode("ascii")


def decode_depth_json(body: dict[str, object]) -> np.ndarray:
    """The float32 (H, W) µm map of a JSON ``/v1/complete`` answer (``depth_b64``, LE row-major)."""
    raw = base64.b64decode(str(body["depth_b64"]))
    h, w = int(body["height"]), int(body["width"])  # type: ignore[call-overload]
    return np.frombuffer(raw, dtype="<f4").reshape(h, w)


def decode_npy(data: bytes) -> np.ndarray:
    return np.load(io.BytesIO(data), allow_pickle=False)


def huge_png_header(width: int = 100_000, height: int = 100_000) -> bytes:
    """A tiny, well-formed PNG whose header claims ``width`` × ``height`` 8-bit grey pixels.

    A decoder that trusts the header allocates ~10 GB: the server must refuse from the header.
    """

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(kind + data) & 0xFFFFFFFF
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    idat = zlib.compress(b"\x00" * 64)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")
