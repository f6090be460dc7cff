"""The paper's two augmentations of sparse contacts: local spread and global fill.

Points are (N, 3) float arrays of x (column, px), y (row, px), height (µm); pixel centres
are at integer coordinates, origin top-left. Outputs are float32 (H, W) maps in µm.

* :func:`local_spread` gives each contact's height to the pixels under the pipette tip,
  with Gaussian weights (the paper's "3×3 footprint" at 0.5 µm tip / 0.293 µm px).
* :func:`global_fill` is the Delaunay + barycentric interpolation of the contacts, with a
  continuous extrapolation outside their convex hull: each outside pixel takes the value
  at its nearest point of the hull boundary (the boundary is piecewise linear in height,
  so the extrapolation is continuous, equals the interior on the boundary, and is linear
  along each hull edge's outward strip and constant in each corner's wedge).

global_fill rasterizes instead of locating every pixel: the triangles, the hull edges'
outward strips and the corners' wedges are all convex polygons on which the fill is one
plane ``z = a·x + b·y + c``; a half-open scanline rule assigns every pixel centre to
exactly one polygon. :func:`celldepth.core.raster.fill_points` picks the path: a compiled
triangulation and scanline pass (``delaunay_jit``, ``raster_jit``), qhull where the compiled
triangulation is not certain, and the vectorized prefix-sum rasterizer as the exact last resort.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import QhullError

from celldepth.core.errors import FieldError, InvalidInput
from celldepth.core.raster import fill_points


def footprint_radius_px(*, tip_diameter_um: float, pixel_size_um: float) -> float:
    """Radius of the pipette tip's footprint in pixels: ``tip_diameter_um / 2 / pixel_size_um``
    (tip diameter in µm, pixel size in µm/px).

    0.5 µm tip at 0.293 µm/px -> 0.853 px (a 1.7 px wide disc touching a 3×3 block).
    """
    for name, value in (("tip_diameter_um", tip_diameter_um), ("pixel_size_um", pixel_size_um)):
        if not (math.isfinite(value) and value > 0):
            reason = f"must be a positive number, got {value!r}"
            raise InvalidInput(f"{name}: {reason}", [FieldError(name, reason)])
    return 0.5 * tip_diameter_um / pixel_size_um


def footprint(radius_px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel offsets (dx, dy) under a tip of ``radius_px`` centred on a pixel, and weights.

    A pixel belongs to the footprint when the tip disc overlaps its square (nearest point
    of the square closer than the radius); the centre pixel always does. Weights are
    ``exp(-(dx² + dy²) / (2 σ²))`` with ``σ = max(radius_px, 0.5)``: exactly 1 at the
    centre, ≈0.50 at edge neighbours and ≈0.25 at corners for the default 0.853 px.
    Returns three 1-D arrays (int64, int64, float64) of equal length.
    """
    k = math.ceil(radius_px)
    d = np.arange(-k, k + 1)
    dx, dy = (a.ravel() for a in np.meshgrid(d, d))
    gap = np.hypot(np.maximum(np.abs(dx) - 0.5, 0.0), np.maximum(np.abs(dy) - 0.5, 0.0))
    keep = (gap < radius_px) | ((dx == 0) & (dy == 0))
    sigma = max(radius_px, 0.5)
    weight = np.exp(-(dx[keep] ** 2 + dy[keep] ** 2) / (2.0 * sigma**2))
    return dx[keep], dy[keep], weight


def _finite_points(points: np.ndarray) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        reason = f"expected an (N, 3) array of x, y, height_um, got shape {pts.shape}"
        raise InvalidInput(f"points: {reason}", [FieldError("points", reason)])
    return pts[np.isfinite(pts).all(axis=1)]


def local_spread(
    points: np.ndarray,
    shape: tuple[int, int],
    *,
    tip_diameter_um: float,
    pixel_size_um: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Spread each contact's height over the tip footprint around its nearest pixel.

    Args:
        points: (N, 3) x, y (px), height (µm); non-finite rows are ignored.
        shape: (H, W) of the output maps.
        tip_diameter_um: the pipette tip's diameter (µm).
        pixel_size_um: the image's pixel size (µm/px).
    Returns:
        depth: float32 (H, W) µm, 0 where no contact reaches.
        weight: float32 (H, W) in [0, 1], the footprint weight of the contact that owns the
        pixel (1 at a contact's own pixel), 0 = no data. Where footprints overlap, the
        contact with the larger weight wins; ties go to the contact nearer to the pixel
        centre, then to the earlier one (merge duplicates first: contacts.validate does).
    """
    h, w = shape
    depth = np.zeros((h, w), np.float32)
    weight = np.zeros((h, w), np.float32)
    pts = _finite_points(points)
    if pts.shape[0] == 0:
        return depth, weight
    dx, dy, wts = footprint(
        footprint_radius_px(tip_diameter_um=tip_diameter_um, pixel_size_um=pixel_size_um)
    )
    cx = np.clip(np.rint(pts[:, 0]), 0, w - 1).astype(np.int64)
    cy = np.clip(np.rint(pts[:, 1]), 0, h - 1).astype(np.int64)
    px, py = cx[:, None] + dx[None, :], cy[:, None] + dy[None, :]
    inside = (px >= 0) & (px < w) & (py >= 0) & (py < h)
    dist2 = (px - pts[:, :1]) ** 2 + (py - pts[:, 1:2]) ** 2
    pix = (py * w + px)[inside]
    wgt = np.broadcast_to(wts, px.shape)[inside]
    hgt = np.broadcast_to(pts[:, 2:3], px.shape)[inside]
    order = np.lexsort((dist2[inside], -wgt, pix))  # by pixel, then weight desc, distance asc
    pix, wgt, hgt = pix[order], wgt[order], hgt[order]
    first = np.ones(pix.size, dtype=bool)
    first[1:] = pix[1:] != pix[:-1]
    depth.ravel()[pix[first]] = hgt[first]
    weight.ravel()[pix[first]] = wgt[first]
    return depth, weight


def global_fill(points: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Delaunay + barycentric fill of the contacts over an (H, W) grid, float32 µm.

    Inside the convex hull of the contacts' (x, y) this equals
    ``scipy.interpolate.LinearNDInterpolator`` (to float rounding) wherever the Delaunay
    triangulation is unique; where four or more integer-pixel contacts are exactly
    cocircular it takes an order-independent tie-break (``delaunay_jit``), LinearND qhull's.
    Outside, each pixel takes the interpolated value at its nearest point of the hull
    boundary (continuous, no NaN). Degenerate input (one point, or all on a line) falls
    back to the value at the nearest point of the contacts' line. Non-finite rows are
    ignored; no finite row raises InvalidInput. Duplicated (x, y) keep one of their
    heights (merge them first).
    """
    pts = _finite_points(points)
    if pts.shape[0] == 0:
        reason = "need at least one finite contact"
        raise InvalidInput(f"points: {reason}", [FieldError("points", reason)])
    h, w = shape
    try:
        return fill_points(np.ascontiguousarray(pts[:, :2]), pts[:, 2], (h, w))
    except (QhullError, ValueError):
        return _fill_line(pts, shape)


def _fill_line(pts: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Fill for points on one line: linear along it, constant across it."""
    h, w = shape
    xy = pts[:, :2] - pts[:, :2].mean(axis=0)
    if np.ptp(xy, axis=0).max() == 0.0:
        return np.full((h, w), pts[:, 2].mean(), np.float32)
    direction = np.linalg.svd(xy, full_matrices=False)[2][0]
    t = xy @ direction
    order = np.argsort(t, kind="stable")
    t_sorted, z_sorted = t[order], pts[order, 2]
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    mean = pts[:, :2].mean(axis=0)
    tq = (xs - mean[0]) * direction[0] + (ys - mean[1]) * direction[1]
    return np.interp(tq, t_sorted, z_sorted).astype(np.float32)
