"""Where the simulated rig touches: the service planner's strategies and two of its own.

- ``regions``, ``uniform``, ``ellipse5``: :func:`celldepth.core.planner.plan` on the image
  (what the deployed service would plan). Training data must not change silently when the
  planner does: :func:`planner_fingerprint` hashes the planner's output on a fixed image;
  ``celldepth-train simulate`` records it in ``dataset.json`` and the golden test pins it
  (with the planner's targets on every golden scene), so a planner change fails that test
  and forces a new generator version.
- ``random``: independent uniform positions (kept ``min_spacing_px`` apart, the planner's
  spacing rule): an unplanned operator.
- ``clusters``: an operator probing a few chosen cells: 2–6 cells (larger ones likelier)
  each get a Gaussian cloud of contacts around their centroid (σ 0.4–0.8 × the cell's
  equivalent radius, so some fall on the substrate nearby), plus 10–20 % of the budget
  spread over the frame as anchors (mostly substrate, for the zero).
"""

from __future__ import annotations

import hashlib

import numpy as np

from celldepth.core import planner
from celldepth.core.dataset import DEFAULT_PIXEL_SIZE_UM, DEFAULT_TIP_DIAMETER_UM

PLANNER_STRATEGIES = tuple(planner.STRATEGIES)
SIM_STRATEGIES = ("random", "clusters")
CONTACT_STRATEGIES = PLANNER_STRATEGIES + SIM_STRATEGIES


def _spaced(cands: np.ndarray, count: int, spacing: float, shape: tuple[int, int]) -> np.ndarray:
    """Greedy pick (K, 2) int64 of candidates (M, 2) px, in order, ≥ ``spacing`` apart."""
    h, w = shape
    pts = np.clip(np.round(cands), 0, [w - 1, h - 1]).astype(np.int64)
    cell = max(float(spacing), 1.0)
    grid: dict[tuple[int, int], list[int]] = {}
    out: list[int] = []
    for i, (x, y) in enumerate(pts):
        gx, gy = int(x // cell), int(y // cell)
        near = [
            j for dx in (-1, 0, 1) for dy in (-1, 0, 1) for j in grid.get((gx + dx, gy + dy), [])
        ]
        if near and np.min(np.hypot(*(pts[near] - pts[i]).T)) < spacing:
            continue
        grid.setdefault((gx, gy), []).append(i)
        out.append(i)
        if len(out) == count:
            break
    return pts[out].reshape(-1, 2)


def plan_random(
    shape: tuple[int, int], count: int, spacing: float, rng: np.random.Generator
) -> np.ndarray:
    """Uniform random targets (K ≤ count, 2) int64 x, y px, ≥ ``spacing`` apart."""
    cands = rng.random((8 * count + 64, 2)) * [shape[1] - 1, shape[0] - 1]
    return _spaced(cands, count, spacing, shape)


def plan_clusters(
    labels: np.ndarray, count: int, spacing: float, rng: np.random.Generator
) -> np.ndarray:
    """Operator-like clusters around chosen cells (``labels`` int32 (H, W), 0 = substrate)."""
    shape = (int(labels.shape[0]), int(labels.shape[1]))
    n = int(labels.max())
    area = np.bincount(labels.ravel(), minlength=n + 1)[1:].astype(np.float64)
    anchors = round(count * rng.uniform(0.1, 0.2))
    cands = [rng.random((4 * anchors + 8, 2)) * [shape[1] - 1, shape[0] - 1]]
    if n and area.sum() > 0:
        k = int(min(rng.integers(2, 7), np.count_nonzero(area)))
        chosen = rng.choice(n, size=k, replace=False, p=area / area.sum()) + 1
        share = rng.dirichlet(np.ones(k)) * (count - anchors)
        ys, xs = np.indices(shape)
        for lab, m in zip(chosen, share, strict=True):
            inside = labels == lab
            centre = np.array([xs[inside].mean(), ys[inside].mean()])
            sigma = rng.uniform(0.4, 0.8) * np.sqrt(inside.sum() / np.pi)
            cands.append(centre + rng.normal(0, sigma, (int(6 * m) + 8, 2)))
    pts = np.concatenate(cands)
    pts = pts[(pts[:, 0] >= 0) & (pts[:, 0] <= shape[1] - 1)]
    pts = pts[(pts[:, 1] >= 0) & (pts[:, 1] <= shape[0] - 1)]
    return _spaced(pts[rng.permutation(len(pts))], count, spacing, shape)


def plan_contacts(
    image: np.ndarray,
    labels: np.ndarray,
    count: int,
    strategy: str,
    rng: np.random.Generator,
    tip_diameter_um: float,
    pixel_size_um: float,
) -> np.ndarray:
    """Planned targets (K ≤ count, 2) float64 x, y px for one frame.

    ``image`` the camera image (the planner sees only it); ``labels`` int32 (H, W) the true
    cells (the ``clusters`` operator sees them); ``strategy`` one of
    :data:`CONTACT_STRATEGIES`.
    """
    spacing = planner.min_spacing_px(tip_diameter_um=tip_diameter_um, pixel_size_um=pixel_size_um)
    shape = (int(image.shape[0]), int(image.shape[1]))
    if strategy in PLANNER_STRATEGIES:
        seed = int(rng.integers(2**31))
        targets = planner.plan(
            image,
            count,
            strategy=strategy,
            seed=seed,
            tip_diameter_um=tip_diameter_um,
            pixel_size_um=pixel_size_um,
        )
        pts = np.array([[t.x, t.y] for t in targets], dtype=np.float64)
    elif strategy == "random":
        pts = plan_random(shape, count, spacing, rng).astype(np.float64)
    elif strategy == "clusters":
        pts = plan_clusters(labels, count, spacing, rng).astype(np.float64)
    else:
        raise ValueError(f"strategy: must be one of {CONTACT_STRATEGIES}, got {strategy!r}")
    return pts.reshape(-1, 2)


def _reference_image() -> np.ndarray:
    """A fixed 120×160 uint8 test card (integer arithmetic only: identical everywhere)."""
    yy, xx = np.mgrid[0:120, 0:160]
    img = np.full((120, 160), 128, np.int64)
    for cx, cy, r in ((40, 40, 18), (110, 35, 14), (70, 85, 22), (135, 95, 12)):
        d2 = (xx - cx) ** 2 + (yy - cy) ** 2
        img -= 60 * ((d2 <= r * r) & (d2 >= (r - 3) ** 2))
        img += 25 * (d2 < (r // 2) ** 2)
    img += (xx * 7 + yy * 13) % 5
    return img.astype(np.uint8)


def planner_fingerprint() -> str:
    """sha256 of every planner strategy's targets (60 contacts, seed 0) on a fixed image."""
    img = _reference_image()
    digest = hashlib.sha256()
    tip, px = DEFAULT_TIP_DIAMETER_UM, DEFAULT_PIXEL_SIZE_UM
    for strategy in PLANNER_STRATEGIES:
        targets = planner.plan(img, 60, strategy, 0, tip_diameter_um=tip, pixel_size_um=px)
        digest.update(strategy.encode())
        digest.update(np.array([[t.x, t.y] for t in targets], "<i8").tobytes())
    return digest.hexdigest()
