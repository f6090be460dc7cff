"""Spread-out point sampling for the contact planner (numpy + scipy only).

``spread`` is a weighted farthest-point sampler with a hard minimum spacing: among the
candidate pixels it repeatedly takes the one maximizing ``min(distance to every point
placed so far, cap) × weight``, and never one closer than ``spacing`` to a placed point.
Candidates are a random subset of a mask's pixels, so the seed decides ties and jitter.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

MAX_CANDIDATES = 6000


def candidates(mask: np.ndarray, limit: int, rng: np.random.Generator) -> np.ndarray:
    """At most ``limit`` random pixels of a bool (H,W) ``mask``: int64 (K,2) columns x, y."""
    ys, xs = np.nonzero(mask)
    if xs.size > limit:
        keep = np.sort(rng.choice(xs.size, size=limit, replace=False))
        xs, ys = xs[keep], ys[keep]
    return np.stack([xs, ys], axis=1).astype(np.int64)


def spread(
    cands: np.ndarray,
    weight: np.ndarray,
    k: int,
    spacing: float,
    placed: np.ndarray,
    cap: float,
) -> np.ndarray:
    """Choose up to ``k`` of ``cands`` (K,2) by weighted farthest-point sampling.

    Args:
        cands: int64 (K,2) candidate pixels x, y.
        weight: float (K,) ≥ 0 preference of each candidate.
        k: how many to choose; fewer are returned when no candidate keeps ``spacing``.
        spacing: minimum distance (px) to every placed and chosen point.
        placed: (P,2) points already placed (they repel, they are not returned).
        cap: distances above ``cap`` px count as ``cap`` (so weight decides among far points).
    Returns:
        int64 (k',2) chosen pixels, k' ≤ k, in the order chosen.
    """
    if k <= 0 or cands.shape[0] == 0:
        return np.zeros((0, 2), np.int64)
    c = cands.astype(np.float64)
    if placed.shape[0]:
        dmin, _ = cKDTree(np.asarray(placed, np.float64)).query(c, k=1)
        dmin = np.minimum(dmin, cap)
    else:
        dmin = np.full(c.shape[0], cap)
    w = np.asarray(weight, np.float64) + 1e-6
    chosen: list[int] = []
    for _ in range(k):
        score = np.where(dmin >= spacing, dmin * w, -1.0)
        i = int(np.argmax(score))
        if score[i] < 0:
            break
        chosen.append(i)
        dmin = np.minimum(dmin, np.hypot(c[:, 0] - c[i, 0], c[:, 1] - c[i, 1]))
    return cands[np.asarray(chosen, np.int64)].reshape(-1, 2)
