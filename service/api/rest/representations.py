"""Content negotiation of /v1/complete: which representation of the depth map to send."""

from __future__ import annotations

import base64
from collections.abc import Callable

import numpy as np

from service.api.rest.errors import NotAcceptable
from service.core import imageio
from service.core.errors import FieldError

JSON = "application/json"
NPY = "application/x-npy"
TIFF = "image/tiff"
PNG = "image/png"
# preference order when the client accepts several equally
OFFERED = (JSON, NPY, TIFF, PNG)
# (depth float32 (H, W) µm, pixel size µm/px) -> body; the TIFF carries the µm calibration
ENCODERS: dict[str, Callable[[np.ndarray, float], bytes]] = {
    NPY: lambda depth, _px: imageio.encode_npy(depth),
    TIFF: imageio.encode_tiff_f32,
    PNG: lambda depth, _px: imageio.encode_png16(depth),
}


def _parse(accept: str) -> list[tuple[str, float, int]]:
    """[(media range, q, position)] of an Accept header; malformed q counts as 0."""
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


def depth_b64(depth: np.ndarray) -> str:
    """Base64 of float32 little-endian, row-major (H, W) µm."""
    return base64.b64encode(np.ascontiguousarray(depth, dtype="<f4").tobytes()).decode("ascii")
