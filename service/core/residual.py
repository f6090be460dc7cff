"""Contact-consistency correction of a network's height map (post-processing, numpy only).

The network reproduces each given contact on its own footprint (the NSPN re-injects them),
but the surface *around* a contact can sit above or below it: a bias that varies slowly
over the frame (a lamella read 0.2 µm too low over a whole cell, say). The contacts measure
that bias. Per contact, the residual is its height minus the median of the map on a ring
around it (outside the re-injected footprint); residuals are clipped (a failed contact
reads 0.5–2 µm off, rig-facts), interpolated over the frame by the same Delaunay fill as
the network's global input, smoothed by a Gaussian, and added; the contacts are then
re-injected as the NSPN does and the map clamped at 0.

The parameters live in the model's metadata (``postprocess``, written at export and chosen
on validation contacts with ``celldepth.training.tuning.residual_sweep``), so the engine and the
evaluation
apply exactly what the model was shipped with; a model without them is used as is.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np

from celldepth.core.augment import global_fill


@dataclass(frozen=True)
class ResidualCorrection:
    """Ring radii (px, model scale), Gaussian sigma (px), residual clip (µm), and the contact
    density (contacts per megapixel at model scale) below which the map is left as is (few
    contacts give a residual field too coarse to trust; 0 = always correct)."""

    ring_inner_px: float = 3.0
    ring_outer_px: float = 5.0
    sigma_px: float = 8.0
    clip_um: float = 1.0
    min_density_per_mpx: float = 0.0

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(
                    f"residual correction {name}: must be a number >= 0, got {value!r}"
                )
        if not self.ring_outer_px >= self.ring_inner_px:
            raise ValueError("residual correction: ring_outer_px must be >= ring_inner_px")

    def to_json(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


def from_metadata(meta: dict[str, Any]) -> ResidualCorrection | None:
    """The correction a model's decoded metadata asks for (``postprocess`` →
    ``residual_correction``), or None. Raises ValueError for a malformed entry."""
    post = meta.get("postprocess")
    if isinstance(post, str):
        post = json.loads(post)
    if not post:
        return None
    if not isinstance(post, dict):
        raise ValueError(f"postprocess: expected a JSON object, got {type(post).__name__}")
    params = post.get("residual_correction")
    if params is None:
        return None
    return from_params(params, "postprocess.residual_correction")


def from_params(params: object, where: str | None = None) -> ResidualCorrection:
    """A correction from its JSON object ({ring_inner_px: …, …}); ValueError (prefixed with
    ``where`` if given) if it is not an object, TypeError/ValueError for bad keys or values."""
    if not isinstance(params, dict):
        raise ValueError(f"{where + ': ' if where else ''}expected a JSON object")
    return ResidualCorrection(**{k: float(v) for k, v in params.items()})


def ring_offsets(inner: float, outer: float) -> tuple[np.ndarray, np.ndarray]:
    """(dy, dx) int arrays of the pixels whose centres lie at distance [inner, outer]."""
    k = math.ceil(outer)
    yy, xx = np.mgrid[-k : k + 1, -k : k + 1]
    d = np.hypot(xx, yy)
    keep = (d >= inner) & (d <= outer)
    return yy[keep], xx[keep]


def residuals(depth: np.ndarray, points: np.ndarray, params: ResidualCorrection) -> np.ndarray:
    """(N,) µm: contact height minus the map's median on its ring, clipped to ±clip_um.

    ``depth`` float32 (H, W) µm; ``points`` (N, 3) x, y (px), height (µm).
    """
    h, w = depth.shape
    dy, dx = ring_offsets(params.ring_inner_px, params.ring_outer_px)
    xi = np.clip(np.rint(points[:, 0]).astype(np.int64), 0, w - 1)
    yi = np.clip(np.rint(points[:, 1]).astype(np.int64), 0, h - 1)
    if dy.size == 0:
        ring = depth[yi, xi][:, None]
    else:
        ring = depth[np.clip(yi[:, None] + dy, 0, h - 1), np.clip(xi[:, None] + dx, 0, w - 1)]
    r = points[:, 2] - np.median(ring, axis=1)
    return np.clip(r, -params.clip_um, params.clip_um)


def smooth(field: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gaussian blur of a float32 (H, W) field, edges replicated. For sigma >= 8 px it is
    computed on a grid 1/floor(sigma/4) as fine and resized back bilinearly (the field is
    smooth at that scale; ~10x cheaper than the full-resolution kernel at sigma 16)."""
    if sigma_px <= 0:
        return field
    f = int(sigma_px // 4)
    if f < 2:
        return cv2.GaussianBlur(field, (0, 0), sigma_px, borderType=cv2.BORDER_REPLICATE)
    h, w = field.shape
    small = cv2.resize(field, (max(1, w // f), max(1, h // f)), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), sigma_px / f, borderType=cv2.BORDER_REPLICATE)
    return np.asarray(cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR), np.float32)


def correct(
    depth: np.ndarray,
    points: np.ndarray,
    sparse: np.ndarray,
    weight: np.ndarray,
    params: ResidualCorrection,
) -> np.ndarray:
    """Corrected float32 (H, W) µm map (module docstring).

    ``depth`` the network's map, ``sparse``/``weight`` its local-spread inputs (H, W) (µm,
    [0, 1]) and ``points`` (N, 3) the contacts, all at the same (model) scale.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    d = np.asarray(depth, dtype=np.float32)
    if len(pts) == 0 or len(pts) < params.min_density_per_mpx * d.size / 1e6:
        return d
    r = residuals(d, pts, params)
    field = smooth(global_fill(np.column_stack([pts[:, :2], r]), d.shape), params.sigma_px)
    out = d + field
    s = np.asarray(sparse, dtype=np.float32).reshape(d.shape)
    wgt = np.asarray(weight, dtype=np.float32).reshape(d.shape)
    out = out + wgt * (s - out)
    return np.maximum(out, 0.0).astype(np.float32)
