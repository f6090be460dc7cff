"""Paired bootstrap 95 % confidence intervals over scenes.

A test set's scenes are the unit of resampling: ``n`` scenes are drawn with replacement
``resamples`` times (default 2000) from ``numpy.random.default_rng([seed, SALT, n])``, and
the statistic is recomputed on each draw; the interval is the 2.5th and 97.5th percentile of
the draws (percentile bootstrap). The draw depends only on (seed, n), so every method scored
on the same scenes is resampled with the *same* scene indices: a ratio to Delaunay is the
ratio of the two means on each draw (paired), not a ratio of two independent intervals.
Scenes where a value is missing (no dense truth, no held-out contact) are left out of that
statistic before drawing.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

SALT = 7919  # keeps the bootstrap's draws apart from the input/held-out split's
RESAMPLES = 2000
LEVEL = 0.95

Interval = tuple[float, float]


def draws(n: int, resamples: int, seed: int) -> np.ndarray:
    """Scene indices (resamples, n) int64, the same for every statistic over ``n`` scenes."""
    return np.random.default_rng([seed, SALT, n]).integers(0, n, size=(resamples, n))


def _bounds(stats: np.ndarray, level: float) -> Interval:
    lo, hi = np.percentile(stats, [50 * (1 - level), 50 * (1 + level)])
    return float(lo), float(hi)


def _as_array(values: Sequence[float | None]) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=np.float64)


def mean_ci(
    values: Sequence[float | None],
    resamples: int = RESAMPLES,
    seed: int = 0,
    level: float = LEVEL,
) -> Interval | None:
    """Interval of the mean of the finite ``values`` (one per scene); None if there are none."""
    v = _as_array(values)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    return _bounds(v[draws(v.size, resamples, seed)].mean(axis=1), level)


def ratio_ci(
    num: Sequence[float | None],
    den: Sequence[float | None],
    resamples: int = RESAMPLES,
    seed: int = 0,
    level: float = LEVEL,
) -> Interval | None:
    """Interval of mean(num) / mean(den) over the scenes where both are finite, the scenes
    resampled together (paired); None if no scene has both or a draw's denominator is 0."""
    a, b = _as_array(num), _as_array(den)
    if a.shape != b.shape:
        raise ValueError(f"num, den: one value per scene each, got {a.shape} and {b.shape}")
    keep = np.isfinite(a) & np.isfinite(b)
    a, b = a[keep], b[keep]
    if a.size == 0:
        return None
    idx = draws(a.size, resamples, seed)
    den_means = b[idx].mean(axis=1)
    if np.any(den_means == 0):
        return None
    return _bounds(a[idx].mean(axis=1) / den_means, level)
