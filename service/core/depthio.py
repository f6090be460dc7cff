"""Depth-map files: encoders and decoders of a float32 (H, W) height map in µm (opencv,
tifffile, numpy). Kept apart from :mod:`celldepth.core.imageio`'s input decoding so that the client
SDK, which writes answers to files, needs none of the server's image checks (nor numba)."""

from __future__ import annotations

import base64
import io

import cv2
import numpy as np
import tifffile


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


def encode_tiff_f32(depth: np.ndarray, pixel_size_um: float | None = None) -> bytes:
    """Depth µm (H,W) → single-page float32 TIFF (µm).

    With ``pixel_size_um`` the file is calibrated as Fiji/ImageJ reads it: an ImageJ TIFF with
    ``unit=um`` in its description, X/YResolution = 1/pixel_size_um pixels per µm and
    ResolutionUnit NONE.
    """
    out = io.BytesIO()
    if pixel_size_um is None:
        tifffile.imwrite(out, _as_depth(depth), photometric="minisblack")
    else:
        per_um = 1.0 / float(pixel_size_um)
        tifffile.imwrite(
            out,
            _as_depth(depth),
            imagej=True,
            resolution=(per_um, per_um),
            metadata={"unit": "um", "axes": "YX"},
        )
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


def encode_f32(arr: np.ndarray) -> bytes:
    """A float32 (H, W) µm map as raw little-endian, row-major bytes: the layout of both
    transports' maps (gRPC ``depth``, ``uncertainty``; base64 of it in JSON)."""
    return np.ascontiguousarray(arr, dtype="<f4").tobytes()


def encode_f32_b64(arr: np.ndarray) -> str:
    """Base64 of :func:`encode_f32` (the JSON answer's ``depth_b64``, ``uncertainty_b64``)."""
    return base64.b64encode(encode_f32(arr)).decode("ascii")


def decode_f32(raw: bytes, height: int, width: int) -> np.ndarray:
    """Inverse of :func:`encode_f32`: a writable float32 (height, width) array; ValueError if
    ``raw`` does not hold height × width values."""
    return np.frombuffer(raw, dtype="<f4").reshape(height, width).astype(np.float32)
