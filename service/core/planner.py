"""Contact planning: where to touch the dish with the micropipette.

``plan(image, count, strategy, tip_diameter_um=…, pixel_size_um=…)`` returns integer pixel
targets (x = column, y = row, origin top-left). Strategies:

- ``uniform``: stratified random sampling on a jittered grid.
- ``regions``: the paper's planner (4×4 sub-regions, ORB similarity groups that share a
  budget); see :mod:`celldepth.core.planner_regions`.
- ``ellipse5``: five targets per detected cell for the ellipse baseline.

``next`` (where the next contacts most reduce the expected error) needs the network's
uncertainty map, so it is not one of :data:`STRATEGIES`: the engine plans it
(celldepth.core.planner_next) when a network model is loaded.

Spacing rule (all strategies): no two targets closer than ``min_spacing_px`` =
2 × the tip footprint width, where the footprint width is ``2·ceil(r) + 1`` pixels and
``r = tip_diameter_um / pixel_size_um / 2`` (3 px, so 6 px spacing at 0.5 µm / 0.293 µm).
When the image cannot hold ``count`` targets at that spacing, as many as fit are returned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from celldepth.core import sampling
from celldepth.core.ellipses import cell_ellipses
from celldepth.core.errors import FieldError, InvalidInput
from celldepth.core.planner_regions import plan_regions
from celldepth.core.segment import segment_cells

STRATEGIES = ("regions", "uniform", "ellipse5")
MAX_COUNT = 20000
GRID = 4  # the paper's 4×4 sub-regions
# regions falls back to the jittered grid above capacity / DENSE_FRACTION targets: at that
# density the grid samples every structure anyway and farthest-point sampling gets slow.
DENSE_FRACTION = 4


@dataclass(frozen=True)
class Target:
    """One planned contact: pixel column ``x``, row ``y`` and a ``region`` id.

    ``region`` is the 4×4 sub-region index (row-major, 0..15) for ``uniform`` and
    ``regions``; for ``ellipse5`` it is the cell label (1..n) or 0 for substrate.
    """

    x: int
    y: int
    region: int


def min_spacing_px(*, tip_diameter_um: float, pixel_size_um: float) -> int:
    """Minimum distance between two targets in pixels (2 × footprint width) for a tip of
    ``tip_diameter_um`` (µm) on an image of ``pixel_size_um`` (µm/px)."""
    radius = tip_diameter_um / pixel_size_um / 2.0
    footprint = 2 * math.ceil(radius) + 1
    return 2 * footprint


def region_index(x: np.ndarray, y: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """4×4 sub-region index (row-major) of integer pixels ``x``, ``y`` in an image ``shape``."""
    h, w = shape
    col = np.minimum(np.asarray(x) * GRID // w, GRID - 1)
    row = np.minimum(np.asarray(y) * GRID // h, GRID - 1)
    return (row * GRID + col).astype(np.int64)


def _check(image: np.ndarray, count: int, strategy: str, tip: float, pixel: float) -> None:
    if strategy not in STRATEGIES:
        reason = f"unknown strategy {strategy!r}; valid: {', '.join(STRATEGIES)}"
        raise InvalidInput(f"strategy: {reason}", [FieldError("strategy", reason)])
    if isinstance(count, bool) or not isinstance(count, int | np.integer):
        raise InvalidInput("count must be an integer", [FieldError("count", "must be an integer")])
    if count < 1 or count > MAX_COUNT:
        reason = f"must be between 1 and {MAX_COUNT}, got {count}"
        raise InvalidInput(f"count: {reason}", [FieldError("count", reason)])
    for name, value in (("tip_diameter_um", tip), ("pixel_size_um", pixel)):
        if not (math.isfinite(value) and value > 0):
            reason = f"must be a positive number, got {value}"
            raise InvalidInput(f"{name}: {reason}", [FieldError(name, reason)])
    if image.ndim not in (2, 3) or image.shape[0] < 1 or image.shape[1] < 1:
        reason = f"must be (H,W) or (H,W,C), got shape {image.shape}"
        raise InvalidInput(f"image: {reason}", [FieldError("image", reason)])
    if image.dtype.kind == "f" and not np.isfinite(image).all():
        reason = "contains NaN or infinity"
        raise InvalidInput(f"image: {reason}", [FieldError("image", reason)])


def _axis_bounds(n: int, length: int) -> tuple[np.ndarray, np.ndarray]:
    edges = np.floor(np.arange(n + 1) * length / n).astype(np.int64)
    return edges[:-1], edges[1:] - 1


def jittered_grid(
    shape: tuple[int, int], count: int, spacing: int, rng: np.random.Generator
) -> np.ndarray:
    """Stratified random integer points, (K,2) int64 columns x, y; K = min(count, capacity).

    The image is cut into ``nx × ny`` integer cells (about square, at least ``count`` of them,
    none narrower than ``spacing``); ``count`` cells are drawn at random and one pixel is drawn
    in each, kept ``(spacing-1)//2`` from the cell's left/top edge and ``spacing-1-that`` from
    its right/bottom edge, so points in different cells are at least ``spacing`` apart.
    """
    h, w = shape
    nx = max(1, math.ceil(math.sqrt(count * w / h)))
    nx = min(nx, max(1, w // spacing))
    ny = min(max(1, math.ceil(count / nx)), max(1, h // spacing))
    cells = rng.permutation(nx * ny)[: min(count, nx * ny)]
    cx, cy = cells % nx, cells // nx
    lo = (spacing - 1) // 2
    hi = spacing - 1 - lo
    pts = np.empty((cells.size, 2), np.int64)
    for axis, (n, length, idx) in enumerate(((nx, w, cx), (ny, h, cy))):
        a, b = _axis_bounds(n, length)
        a, b = a[idx], b[idx]
        start = np.minimum(a + lo, b)
        stop = np.maximum(b - hi, start)
        pts[:, axis] = start + np.floor(rng.random(idx.size) * (stop - start + 1)).astype(np.int64)
    return pts


def _dense_fill(
    placed: np.ndarray, fg: np.ndarray, k: int, spacing: int, rng: np.random.Generator
) -> np.ndarray:
    """Up to ``k`` jittered-grid points (K,2) at ``spacing`` from ``placed``, substrate first."""
    shape = (int(fg.shape[0]), int(fg.shape[1]))
    grid = jittered_grid(shape, shape[0] * shape[1], spacing, rng)
    if len(placed):
        dist, _ = cKDTree(placed.astype(np.float64)).query(grid.astype(np.float64), k=1)
        grid = grid[dist >= spacing]
    order = np.argsort(fg[grid[:, 1], grid[:, 0]], kind="stable")  # substrate (False) first
    return grid[order[:k]]


def _to_targets(pts: np.ndarray, regions: np.ndarray) -> list[Target]:
    return [Target(int(x), int(y), int(r)) for (x, y), r in zip(pts, regions, strict=True)]


def targets_of(pts: np.ndarray, shape: tuple[int, int]) -> list[Target]:
    """Targets of integer points (K, 2) x, y in an image ``shape``, region = 4×4 sub-region."""
    pts = np.asarray(pts, np.int64).reshape(-1, 2)
    return _to_targets(pts, region_index(pts[:, 0], pts[:, 1], shape))


def plan(
    image: np.ndarray,
    count: int,
    strategy: str = "regions",
    seed: int = 0,
    *,
    tip_diameter_um: float,
    pixel_size_um: float,
) -> list[Target]:
    """Plan ``count`` contact targets on ``image`` ((H,W) or (H,W,C), any dtype) for a tip of
    ``tip_diameter_um`` (µm) on an image of ``pixel_size_um`` (µm/px).

    Returns exactly ``count`` targets when the image can hold them at the spacing rule,
    else as many as fit. Deterministic for a given ``seed``.
    Raises InvalidInput (field ``strategy`` / ``count`` / ``image``).
    """
    image = np.asarray(image)
    _check(image, count, strategy, tip_diameter_um, pixel_size_um)
    shape = (int(image.shape[0]), int(image.shape[1]))
    spacing = min_spacing_px(tip_diameter_um=tip_diameter_um, pixel_size_um=pixel_size_um)
    rng = np.random.default_rng(seed)
    capacity = max(1, shape[0] // spacing) * max(1, shape[1] // spacing)
    if strategy == "ellipse5":
        pts, regions = plan_ellipse5(image, int(count), spacing, pixel_size_um, rng)
        return _to_targets(pts, regions)
    if strategy == "regions" and count <= capacity // DENSE_FRACTION:
        pts = plan_regions(image, int(count), spacing, pixel_size_um, rng)
    else:
        pts = jittered_grid(shape, int(count), spacing, rng)
    return _to_targets(pts, region_index(pts[:, 0], pts[:, 1], shape))


def plan_ellipse5(
    image: np.ndarray, count: int, spacing: int, pixel_size_um: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Five targets per cell, largest cells first, then substrate fill.

    Returns int64 (K,2) x, y and int64 (K,) regions (cell label, 0 = substrate). A point
    closer than ``spacing`` to an earlier one (a tiny cell) is skipped and the next cell's
    points are used instead; when cells run out the remainder is spread evenly (farthest-point)
    on the substrate, then anywhere.
    """
    shape = (int(image.shape[0]), int(image.shape[1]))
    labels = segment_cells(image, pixel_size_um=pixel_size_um)
    fg = labels > 0
    pts: list[tuple[int, int]] = []
    regs: list[int] = []
    for ell in cell_ellipses(labels):
        if len(pts) == count:
            break
        for x, y in ell.five_points()[: count - len(pts)]:
            xi = int(np.clip(round(x), 0, shape[1] - 1))
            yi = int(np.clip(round(y), 0, shape[0] - 1))
            if not pts or np.hypot(*(np.array(pts) - (xi, yi)).T).min() >= spacing:
                pts.append((xi, yi))
                regs.append(ell.label)
    placed = np.array(pts, np.int64).reshape(-1, 2)
    capacity = max(1, shape[0] // spacing) * max(1, shape[1] // spacing)
    if count - len(placed) > capacity // DENSE_FRACTION:
        grid = _dense_fill(placed, fg, count - len(placed), spacing, rng)
        placed = np.concatenate([placed, grid])
        regs.extend(int(labels[y, x]) for x, y in grid)
    for pool in (~fg, np.ones(shape, bool)):
        k = count - len(placed)
        if k <= 0 or not pool.any():
            continue
        cands = sampling.candidates(pool, min(sampling.MAX_CANDIDATES, max(1500, 30 * k)), rng)
        cap = max(1.5 * float(np.sqrt(pool.sum() / k)), spacing)
        new = sampling.spread(cands, np.ones(len(cands)), k, spacing, placed, cap)
        placed = np.concatenate([placed, new])
        regs.extend(int(labels[y, x]) for x, y in new)
    return placed, np.asarray(regs, np.int64)
