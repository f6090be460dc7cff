"""Content negotiation of /v1/complete: which representation of the depth map to send.

``application/x-npz`` (NumPy .npz, uncompressed) is the binary answer that carries both maps:
``depth`` and, when the answer has one, ``uncertainty`` (float32 (H, W) µm each). The other
binary types carry the depth alone; JSON carries both (``depth_b64``, ``uncertainty_b64``).
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable

import numpy as np

from celldepth.core import imageio
from celldepth.core.errors import FieldError, NotAcceptable

JSON = "application/json"
NPY = "application/x-npy"
TIFF = "image/tiff"
PNG = "image/png"
NPZ = "application/x-npz"
# preference order when the client accepts several equally
OFFERED = (JSON, NPY, TIFF, PNG, NPZ)
# (depth float32 (H, W) µm, pixel size µm/px) -> body; the TIFF carries the µm calibration
ENCODERS: dict[str, Callable[[np.ndarray, float], bytes]] = {
    NPY: lambda depth, _px: imageio.encode_npy(depth),
    TIFF: imageio.encode_tiff_f32,
    PNG: lambda depth, _px: imageio.encode_png16(depth),
}


def _parse(accept: str) -> list[tuple[str, float, int]]:
    """[(media range, q, position)] of an Accept header; a malformed or non-finite q counts
    as 0."""
    out = []
    for pos, part in enumerate(accept.split(",")):
        pieces = [p.strip() for p in part.split(";")]
        media = pieces[0].lower()
        if not media:
            continue
        q = 1.0
        for param in pieces[1:]:
            if param.lower().startswith("q="):
                try:
                    q = float(param[2:])
                except ValueError:
                    q = 0.0
                q = q if math.isfinite(q) else 0.0
        out.append((media, q, pos))
    return out


def _matches(media_range: str, offered: str) -> bool:
    if media_range in ("*/*", offered):
        return True
    major, _, minor = media_range.partition("/")
    return minor == "*" and offered.startswith(major + "/")


def choose(accept: str | None) -> str:
    """The media type to answer with, or NotAcceptable naming what is offered."""
    if not accept or not accept.strip():
        return JSON
    ranges = sorted(_parse(accept), key=lambda r: (-r[1], r[2]))
    for media_range, q, _ in ranges:
        if q <= 0:
            continue
        for offered in OFFERED:
            if _matches(media_range, offered):
                return offered
    reason = f"{accept[:100]!r} matches none of {', '.join(OFFERED)}"
    raise NotAcceptable(f"Accept {reason}", [FieldError("Accept", reason)])


def encode_npz(depth: np.ndarray, uncertainty: np.ndarray | None) -> bytes:
    """An uncompressed .npz with float32 (H, W) µm arrays ``depth`` and (if given)
    ``uncertainty``."""
    arrays = {"depth": np.ascontiguousarray(depth, dtype="<f4")}
    if uncertainty is not None:
        arrays["uncertainty"] = np.ascontiguousarray(uncertainty, dtype="<f4")
    out = io.BytesIO()
    np.savez(out, **arrays)  # type: ignore[arg-type]
    return out.getvalue()
