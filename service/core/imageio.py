"""Image decoding with limits, and depth-map encoders (opencv + tifffile + numpy).

``decode_image`` accepts PNG, TIFF, JPEG and BMP; 8- or 16-bit; grey, RGB or RGBA. It reads
the declared width and height from the header first (PNG IHDR, BMP info header, JPEG SOFn,
TIFF first IFD via tifffile) and refuses an image over ``max_pixels`` *before* decoding, so a
small file declaring 100000×100000 pixels is rejected without allocating. Every error names
the field ``image``:

- empty, corrupt or truncated data → MalformedInput (REST 400)
- not one of the four formats, or an unusual sample type → UnsupportedMediaType (415)
- more than ``max_bytes`` bytes or ``max_pixels`` declared pixels → PayloadTooLarge (413)
- smaller than ``MIN_SIDE`` × ``MIN_SIDE`` (8×8) → InvalidInput (422)

Decoded arrays: (H,W) grey or (H,W,3|4) RGB(A) (opencv's BGR order converted to RGB),
dtype uint8 or uint16 as stored (float32 for float TIFFs; bool TIFFs become uint8 0/255).
"""

from __future__ import annotations

import io
import struct

import cv2
import numpy as np
import tifffile

from service.core.errors import (
    FieldError,
    InvalidInput,
    MalformedInput,
    PayloadTooLarge,
    UnsupportedMediaType,
)

MAX_BYTES = 64 * 1024 * 1024
MAX_PIXELS = 40_000_000
MIN_SIDE = 8
FORMATS = ("png", "tiff", "jpeg", "bmp")
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def _fail(cls: type[Exception], reason: str) -> Exception:
    return cls(f"image: {reason}", [FieldError("image", reason)])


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


def _png_size(data: bytes) -> tuple[int, int]:
    if len(data) < 24 or data[12:16] != b"IHDR":
        raise _fail(MalformedInput, "PNG without an IHDR header (corrupt or truncated)")
    w, h = struct.unpack(">II", data[16:24])
    return w, h


def _bmp_size(data: bytes) -> tuple[int, int]:
    if len(data) < 26:
        raise _fail(MalformedInput, "BMP header truncated")
    (header,) = struct.unpack("<I", data[14:18])
    if header == 12:  # OS/2 BITMAPCOREHEADER: 16-bit sizes
        w, h = struct.unpack("<HH", data[18:22])
        return w, h
    w, h = struct.unpack("<ii", data[18:26])
    return abs(w), abs(h)


def _jpeg_size(data: bytes) -> tuple[int, int]:
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            raise _fail(MalformedInput, f"JPEG marker expected at byte {i} (corrupt)")
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2 : i + 4])
        if marker in _SOF:
            if i + 9 > len(data):
                break
            h, w = struct.unpack(">HH", data[i + 5 : i + 9])
            return w, h
        if marker in (0xD9, 0xDA):  # end of image / start of scan before any frame header
            break
        i += 2 + length
    raise _fail(MalformedInput, "JPEG without a frame header (corrupt or truncated)")


def _tiff_page(data: bytes) -> tuple[tifffile.TiffFile, tifffile.TiffPage]:
    try:
        tif = tifffile.TiffFile(io.BytesIO(data))
        page = tif.pages.first
    except Exception as exc:  # tifffile raises many types on bad headers
        raise _fail(MalformedInput, f"corrupt TIFF header ({type(exc).__name__})") from None
    return tif, page


def _check_size(w: int, h: int, max_pixels: int) -> None:
    if w <= 0 or h <= 0:
        raise _fail(MalformedInput, f"header declares an empty image ({w}×{h})")
    if w * h > max_pixels:
        reason = f"{w}×{h} = {w * h} pixels declared, over the limit of {max_pixels}"
        raise _fail(PayloadTooLarge, reason)
    if w < MIN_SIDE or h < MIN_SIDE:
        raise _fail(InvalidInput, f"{w}×{h} is too small (at least {MIN_SIDE}×{MIN_SIDE})")


def _decode_cv(data: bytes, fmt: str) -> np.ndarray:
    if fmt == "jpeg" and data.rfind(b"\xff\xd9") < data.find(b"\xff\xda"):
        raise _fail(MalformedInput, "JPEG truncated (no end-of-image marker after the scan)")
    if fmt == "png" and b"IEND" not in data[-64:]:
        raise _fail(MalformedInput, "PNG truncated (no IEND chunk)")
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
    data: bytes, max_bytes: int = MAX_BYTES, max_pixels: int = MAX_PIXELS
) -> np.ndarray:
    """Decode PNG/TIFF/JPEG/BMP bytes → (H,W) or (H,W,3|4) uint8/uint16 (see module doc)."""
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
            _check_size(int(page.imagewidth), int(page.imagelength), max_pixels)
        except Exception:
            tif.close()
            raise
        img = _decode_tiff(tif, page, data)
    else:
        size = {"png": _png_size, "bmp": _bmp_size, "jpeg": _jpeg_size}[fmt](data)
        _check_size(*size, max_pixels)
        img = _decode_cv(data, fmt)
    return _normalize_shape(img)


def _as_depth(depth: np.ndarray) -> np.ndarray:
    arr = np.asarray(depth, dtype=np.float32)
    if arr.ndim != 2:
        raise ValueError(f"depth must be (H,W), got shape {arr.shape}")
    return arr


def encode_png16(depth: np.ndarray) -> bytes:
    """Depth µm (H,W) → 16-bit grey PNG in nanometres (round, clip to 0..65535 nm; NaN → 0)."""
    nm = np.nan_to_num(_as_depth(depth).astype(np.float64) * 1000.0, nan=0.0)
    ok, buf = cv2.imencode(".png", np.clip(np.round(nm), 0, 65535).astype(np.uint16))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def encode_tiff_f32(depth: np.ndarray) -> bytes:
    """Depth µm (H,W) → single-page float32 TIFF (µm)."""
    out = io.BytesIO()
    tifffile.imwrite(out, _as_depth(depth), photometric="minisblack")
    return out.getvalue()


def encode_npy(depth: np.ndarray) -> bytes:
    """Depth µm (H,W) → ``.npy`` bytes, little-endian float32."""
    out = io.BytesIO()
    np.save(out, _as_depth(depth).astype("<f4"), allow_pickle=False)
    return out.getvalue()


def decode_png16(data: bytes) -> np.ndarray:
    """Inverse of :func:`encode_png16`: float32 (H,W) µm."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.dtype != np.uint16:
        raise ValueError("not a 16-bit PNG")
    return img.astype(np.float32) / 1000.0


def decode_tiff_f32(data: bytes) -> np.ndarray:
    """Inverse of :func:`encode_tiff_f32`: float32 (H,W) µm."""
    return np.asarray(tifffile.imread(io.BytesIO(data)), np.float32)


def decode_npy(data: bytes) -> np.ndarray:
    """Inverse of :func:`encode_npy` (no pickles)."""
    return np.asarray(np.load(io.BytesIO(data), allow_pickle=False))
