"""The network inputs of every fold in one frame: one network pass scores all folds of the
self-check (celldepth.core.folds) instead of one pass per fold.

Each pixel belongs to the fold of its nearest contact (the contacts' Voronoi cells, coloured by
fold). There it gets the contact inputs (local spread, global fill, as
celldepth.core.preprocess.network_inputs makes them) made from the contacts of the *other*
folds — the inputs the map without its fold has — and the image input is shared. At a held-out
contact the network sees the inputs of its own fold's map nearby; beyond the contact's Voronoi
cell it sees other folds' inputs, which hold that contact (a leak that grows with the network's
reach). Measured against one pass per fold, the held-out MAE of the mosaic is within a few per
cent (docs/uncertainty.md, "The self-check", with the command).

Shapes: norm (h, w) float32 (celldepth.core.preprocess.normalize_image); points (N, 3) float64
x, y (px), height (µm) on the same grid; fold (N,) int64 in [0, k); contacts sharing a pixel
share a fold (celldepth.core.folds keeps them in one block).
"""

from __future__ import annotations

import numpy as np

from celldepth.core.augment import footprint, footprint_radius_px, global_fill
from celldepth.core.metrics import sample_bilinear
from celldepth.core.preprocess import INPUT_NAMES, local_spread_inputs

ROUNDING_SLACK_PX = 4.0  # contacts and regions at rounded pixels, chamfer distances (< 2 %)


def _offsets(tip_diameter_um: float, pixel_size_um: float, use_local: bool) -> np.ndarray:
    """(M, 2) int64 pixel offsets (dx, dy) of a contact's local-spread footprint, as
    celldepth.core.preprocess.local_spread_inputs spreads it."""
    tip, px = (tip_diameter_um, pixel_size_um) if use_local else (1e-6, 1.0)
    dx, dy, _ = footprint(footprint_radius_px(tip_diameter_um=tip, pixel_size_um=px))
    return np.stack([dx, dy], axis=1)


def reach_px(tip_diameter_um: float, pixel_size_um: float, use_local: bool = True) -> float:
    """The farthest (px) a contact's local-spread footprint reaches from its pixel."""
    return float(np.hypot(*_offsets(tip_diameter_um, pixel_size_um, use_local).T).max())


def mosaic_inputs(
    norm: np.ndarray,
    points: np.ndarray,
    fold: np.ndarray,
    nearest: np.ndarray,
    held_distance: np.ndarray,
    tip_diameter_um: float,
    pixel_size_um: float,
    use_local: bool = True,
    use_global: bool = True,
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The four network inputs (``image, sparse, weight, fill``, float32 (1, 1, h, w)) of the
    module doc, and (N,) float64 µm: each fold's global fill at the contacts it holds out (the
    Delaunay fill's fold maps, celldepth.core.augment.global_fill; zeros without a global
    input). nearest: (h, w) int64, the contact nearest to each pixel
    (celldepth.core.folds.nearest_contact); held_distance: (N,) px, each contact's distance to
    the nearest contact of another fold; the flags and the tip as for
    celldepth.core.preprocess.network_inputs. Extra memory: one fold's maps at a time.

    A footprint reaches another fold's region only from a contact that has a contact of another
    fold within twice its reach (plus rounding): only those contacts' local spread is made per
    fold, on the box their footprints cover (every other footprint lies in its own contact's
    region, where that contact is held out, so the mosaic's local spread is zero there).
    """
    shape = (int(norm.shape[0]), int(norm.shape[1]))
    region = fold[nearest]
    reach = reach_px(tip_diameter_um, pixel_size_um, use_local)
    crossing = np.asarray(held_distance) <= 2.0 * reach + ROUNDING_SLACK_PX
    sparse, weight, fill = (np.zeros(shape, np.float32) for _ in range(3))
    fill_at = np.zeros(len(points), np.float64)
    for f in range(int(fold.max()) + 1):
        own, held = region == f, fold == f
        near = crossing & ~held
        if near.any():
            _paste_spread(
                points[near],
                region,
                f,
                (sparse, weight),
                reach,
                tip_diameter_um,
                pixel_size_um,
                use_local,
            )
        if use_global:
            part_fill = global_fill(points[~held], shape)
            np.copyto(fill, part_fill, where=own)
            fill_at[held] = sample_bilinear(part_fill, points[held, :2])
    arrays = dict(zip(INPUT_NAMES, (norm, sparse, weight, fill), strict=True))
    inputs = {n: np.ascontiguousarray(arrays[n][None, None], dtype=np.float32) for n in INPUT_NAMES}
    return inputs, fill_at


def _paste_spread(
    points: np.ndarray,
    region: np.ndarray,
    f: int,
    out: tuple[np.ndarray, np.ndarray],
    reach: float,
    tip_diameter_um: float,
    pixel_size_um: float,
    use_local: bool,
) -> None:
    """The local spread of ``points`` (N, 3), made on the box of their footprints, written into
    ``out`` (sparse, weight: (h, w)) at their footprints' pixels where ``region`` is ``f``."""
    h, w = region.shape
    pad = int(np.ceil(reach)) + 1
    x0, y0 = (max(int(np.rint(v)) - pad, 0) for v in points[:, :2].min(axis=0))
    x1, y1 = (int(np.rint(v)) + pad + 1 for v in points[:, :2].max(axis=0))
    x1, y1 = min(x1, w), min(y1, h)
    local = points - np.array([x0, y0, 0.0])
    box = (y1 - y0, x1 - x0)
    maps = local_spread_inputs(local, box, tip_diameter_um, pixel_size_um, use_local)
    offsets = _offsets(tip_diameter_um, pixel_size_um, use_local)
    xy = np.rint(local[:, None, :2]).astype(np.int64) + offsets[None]
    px, py = xy[..., 0].ravel(), xy[..., 1].ravel()
    inside = (px >= 0) & (px < box[1]) & (py >= 0) & (py < box[0])
    px, py = px[inside], py[inside]
    keep = region[py + y0, px + x0] == f
    px, py = px[keep], py[keep]
    for target, part in zip(out, maps, strict=True):
        target[py + y0, px + x0] = part[py, px]
