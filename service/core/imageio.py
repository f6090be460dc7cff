"""Image decoding with limits (opencv + tifffile + numpy); the depth-map encoders live in
:mod:`celldepth.core.depthio` and are re-exported here.

``decode_image`` accepts PNG, TIFF, JPEG and BMP; 8- or 16-bit; grey, RGB or RGBA. It reads
the header first (:mod:`celldepth.core.image_header`: PNG IHDR, BMP info header, JPEG SOFn, TIFF
first IFD via tifffile) and refuses, *before* decoding, an image over ``max_pixels`` declared
pixels or whose decoded size (width × height × samples × bytes per sample) is over
``max_decoded_bytes`` (default ``max_pixels`` × :data:`DECODED_BYTES_PER_PIXEL`, the size of a
16-bit RGBA image of ``max_pixels``): a small file declaring 100000×100000 pixels, or 2048×2048
pixels of 64 samples, is rejected without allocating. Every error names the field ``image``:

- empty, corrupt or truncated data → MalformedInput (REST 400); a JPEG whose scan data libjpeg
  would only warn about (:mod:`celldepth.core.jpeg_scan`) counts as corrupt; bytes after a PNG's
  IEND chunk are ignored, as most decoders do
- not one of the four formats, or an unusual sample type → UnsupportedMediaType (415)
- more than ``max_bytes`` bytes, ``max_pixels`` declared pixels or ``max_decoded_bytes``
  decoded bytes → PayloadTooLarge (413)
- smaller than ``MIN_SIDE`` × ``MIN_SIDE`` (8×8) → InvalidInput (422)

Decoded arrays: (H,W) grey or (H,W,3|4) RGB(A) (opencv's BGR order converted to RGB),
dtype uint8 or uint16 as stored (float32 for float TIFFs; bool TIFFs become uint8 0/255).
"""

from __future__ import annotations

import io

import cv2
import numpy as np
import tifffile

from celldepth.core import image_header, jpeg_scan
from celldepth.core.depthio import (
    decode_npy,
    decode_png16,
    decode_tiff_f32,
    encode_npy,
    encode_png16,
    encode_tiff_f32,
)
from celldepth.core.errors import (
    InvalidInput,
    MalformedInput,
    PayloadTooLarge,
    UnsupportedMediaType,
)

MAX_BYTES = 64 * 1024 * 1024
MAX_PIXELS = 40_000_000
MIN_SIDE = 8
DECODED_BYTES_PER_PIXEL = 8
"""Default decoded-size budget per allowed pixel: 4 channels × 2 bytes (16-bit RGBA)."""
FORMATS = ("png", "tiff", "jpeg", "bmp")
PNG_IEND = b"\0\0\0\0IEND\xaeB`\x82"  # the whole IEND chunk: length 0, type, CRC


__all__ = [
    "decode_image",
    "decode_npy",
    "decode_png16",
    "decode_tiff_f32",
    "encode_npy",
    "encode_png16",
    "encode_tiff_f32",
    "sniff_format",
]
_fail = image_header.fail


def sniff_format(data: bytes) -> str | None:
    """``"png" | "tiff" | "jpeg" | "bmp"`` from the magic bytes, or None."""
    if data.startswith(b"\x89PNG\r\n\x1a\n"):
        return "png"
    if data[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
        return "tiff"
    if data.startswith(b"\xff\xd8\xff"):
        return "jpeg"
    if data.startswith(b"BM"):
        return "bmp"
    return None


def _tiff_page(data: bytes) -> tuple[tifffile.TiffFile, tifffile.TiffPage]:
    try:
        tif = tifffile.TiffFile(io.BytesIO(data))
        page = tif.pages.first
    except Exception as exc:  # tifffile raises many types on bad headers
        raise _fail(MalformedInput, f"corrupt TIFF header ({type(exc).__name__})") from None
    return tif, page


def _check_size(header: image_header.Declared, max_pixels: int, max_decoded: int) -> None:
    w, h = header.width, header.height
    if w <= 0 or h <= 0:
        raise _fail(MalformedInput, f"header declares an empty image ({w}×{h})")
    if w * h > max_pixels:
        reason = f"{w}×{h} = {w * h} pixels declared, over the limit of {max_pixels}"
        raise _fail(PayloadTooLarge, reason)
    if header.decoded_bytes > max_decoded:
        reason = (
            f"{w}×{h} of {header.layout} decodes to {header.decoded_bytes} bytes, "
            f"over the limit of {max_decoded}"
        )
        raise _fail(PayloadTooLarge, reason)
    if w < MIN_SIDE or h < MIN_SIDE:
        raise _fail(InvalidInput, f"{w}×{h} is too small (at least {MIN_SIDE}×{MIN_SIDE})")


def _decode_cv(data: bytes, fmt: str) -> np.ndarray:
    if fmt == "jpeg" and data.rfind(b"\xff\xd9") < data.find(b"\xff\xda"):
        raise _fail(MalformedInput, "JPEG truncated (no end-of-image marker after the scan)")
    if fmt == "png" and PNG_IEND not in data:  # bytes after IEND are ignored
        raise _fail(MalformedInput, "PNG truncated (no IEND chunk)")
    if fmt == "jpeg" and (reason := jpeg_scan.scan_error(data)) is not None:
        raise _fail(MalformedInput, f"corrupt JPEG: {reason}")
    buf = np.frombuffer(data, np.uint8)
    try:
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    except cv2.error:
        img = None
    if img is None or img.size == 0:
        raise _fail(MalformedInput, f"corrupt or truncated {fmt.upper()} data")
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    elif img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA)
    return np.asarray(img)


def _tiff_via_opencv(data: bytes) -> np.ndarray | None:
    """Fallback for compressions tifffile cannot decode without imagecodecs (LZW, Deflate, …).

    OpenCV's libtiff handles them; returns None when OpenCV cannot decode either.
    """
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        return None
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    elif img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA)
    return np.asarray(img)


def _decode_tiff(tif: tifffile.TiffFile, page: tifffile.TiffPage, data: bytes) -> np.ndarray:
    try:
        img = np.asarray(page.asarray())
    except Exception as exc:
        fallback = _tiff_via_opencv(data) if page.compression != 1 else None
        if fallback is None:
            raise _fail(
                MalformedInput, f"corrupt or truncated TIFF data ({type(exc).__name__})"
            ) from None
        img = fallback
    finally:
        tif.close()
    if img.ndim == 3 and img.shape[0] in (3, 4) and img.shape[2] not in (3, 4):
        img = np.moveaxis(img, 0, -1)  # planar (separate) samples
    if img.dtype == bool:
        img = img.astype(np.uint8) * 255
    elif img.dtype.kind == "f":
        if not np.isfinite(img).all():
            raise _fail(InvalidInput, "float TIFF contains NaN or infinity")
        img = img.astype(np.float32)
    elif img.dtype not in (np.uint8, np.uint16):
        raise _fail(UnsupportedMediaType, f"TIFF sample type {img.dtype} (use 8/16-bit)")
    return img


def _normalize_shape(img: np.ndarray) -> np.ndarray:
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[..., 0]
    if img.ndim == 3 and img.shape[2] == 2:  # grey + alpha: keep grey
        img = img[..., 0]
    if img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (3, 4)):
        raise _fail(UnsupportedMediaType, f"decoded shape {img.shape} is not grey, RGB or RGBA")
    return np.ascontiguousarray(img)


def decode_image(
    data: bytes,
    max_bytes: int = MAX_BYTES,
    max_pixels: int = MAX_PIXELS,
    max_decoded_bytes: int | None = None,
) -> np.ndarray:
    """Decode PNG/TIFF/JPEG/BMP bytes → (H,W) or (H,W,3|4) uint8/uint16 (see module doc).

    ``max_decoded_bytes`` defaults to ``max_pixels × DECODED_BYTES_PER_PIXEL``.
    """
    max_decoded = max_pixels * DECODED_BYTES_PER_PIXEL
    if max_decoded_bytes is not None:
        max_decoded = max_decoded_bytes
    if not data:
        raise _fail(MalformedInput, "empty")
    if len(data) > max_bytes:
        raise _fail(PayloadTooLarge, f"{len(data)} bytes, over the limit of {max_bytes}")
    fmt = sniff_format(bytes(data[:16]))
    if fmt is None:
        raise _fail(UnsupportedMediaType, f"not a {', '.join(FORMATS)} image")
    data = bytes(data)
    if fmt == "tiff":
        tif, page = _tiff_page(data)
        try:
            _check_size(image_header.tiff(page), max_pixels, max_decoded)
        except Exception:
            tif.close()
            raise
        img = _decode_tiff(tif, page, data)
    else:
        read = {"png": image_header.png, "bmp": image_header.bmp, "jpeg": image_header.jpeg}
        _check_size(read[fmt](data), max_pixels, max_decoded)
        img = _decode_cv(data, fmt)
    return _normalize_shape(img)
