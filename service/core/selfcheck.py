"""The self-check's arithmetic: from held-out residuals to the numbers an answer carries.

Input per candidate method (the network, a classical fill): its residual ``r_i`` = map − reading
(µm) at every contact ``i``, the map made by the fold that held ``i`` out (celldepth.core.folds).
Every contact is held out once, so each candidate has one residual per contact.

- **Held-out MAE** (:func:`estimate`), the frame's mean absolute error measured on its contacts::

      heldout_mae_um = mean_i |r_i| · mean_pixels(d_pix^P) / mean_i(d_i^P),   P = DISTANCE_POWER

  ``d_i``: contact i's distance to the nearest contact its map was made from; ``d_pix``: a
  pixel's distance to its nearest contact (all contacts). A held-out contact is farther from
  the contacts of its map than a pixel is from its nearest one (about 2× at 300 spread contacts),
  and a map's error grows with that distance: the factor (``distance_factor``) carries the
  contacts' mean over to the pixels' distances, for an error that grows as d^P (P = 0.5 chosen
  on development scenes; docs/uncertainty.md). ``raw_mae_um`` is the plain mean |r_i|.
- Its 95 % interval: a t-interval of that ratio estimate (Σ|r_i| / Σ d_i^P) with its
  linearized standard error, cluster-robust over the folds' blocks (a block is the unit the
  folds hold out, so residuals that share one count as one draw; Student's t with
  blocks − 1 degrees of freedom). It is the interval over the contacts: it says how well
  these contacts pin the estimate down, not how far the pixels' mean may be from it.
- **The choice** of ``method=auto`` (:func:`choose`): the candidate with the lowest held-out MAE,
  except that the default candidate (the network when the server has one) is kept unless the
  other is better by more than :data:`SWITCH_Z` standard errors of the paired difference of
  |r| (a cluster standard error over the blocks). All candidates share the folds and so the
  distance factor, so the raw means rank them as the estimates do.

Shapes: residuals (N,) float64 µm; blocks (N,) int64 (celldepth.core.folds.Folds.block).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

DISTANCE_POWER = 0.5  # P of the distance factor (module doc)
INTERVAL = 0.95
SWITCH_Z = 2.0  # a non-default candidate must beat the default by this many standard errors
MIN_CONTACTS = 20  # fewer: no self-check (a warning; the answer as without one)
DEFAULT_FOLDS = 5
FOLDS_RANGE = (2, 10)  # folds a request may ask for; 0 turns the self-check off
STATUSES = ("measured", "withheld", "skipped", "off")


@dataclass(frozen=True)
class Estimate:
    """The answering method's held-out MAE (µm), its 95 % interval and plain mean |r| (µm)."""

    mae_um: float
    low_um: float
    high_um: float
    raw_mae_um: float


@dataclass(frozen=True)
class SelfCheck:
    """What an answer says about its own check.

    status: ``measured``; ``withheld`` (a warning doubts the input, ``reason`` its code: the
    numbers are left out); ``skipped`` (too few contacts, ``reason`` the warning code); ``off``
    (the request asked for 0 folds). folds, contacts_scored, block_px: the split; distance_factor:
    mean(d_pix^P) / mean(d_i^P); raw_mae_um: the answer's method's plain mean |r| (µm);
    candidates: held-out MAE (µm) per candidate method; chosen_by: ``auto`` or ``request``;
    sigma_scale: the split-conformal factor applied to σ (None without σ).
    """

    status: str
    reason: str | None = None
    folds: int = 0
    contacts_scored: int = 0
    block_px: int = 0
    distance_factor: float | None = None
    raw_mae_um: float | None = None
    candidates: dict[str, float] = field(default_factory=dict)
    chosen_by: str = "request"
    sigma_scale: float | None = None


def _powered(distance: np.ndarray) -> np.ndarray:
    d = np.asarray(distance)
    return np.sqrt(d) if DISTANCE_POWER == 0.5 else np.power(d, DISTANCE_POWER)


def pixel_moment(pixel_distance: np.ndarray) -> float:
    """mean(d_pix^P) over a frame's (H, W) pixel distances (px)."""
    return float(np.mean(_powered(pixel_distance), dtype=np.float64))


def distance_factor(moment: float, held_distance: np.ndarray) -> float:
    """mean(d_pix^P) / mean(d_i^P): the frame's :func:`pixel_moment` over that of the
    held-out distances (N,) px."""
    held = float(np.mean(_powered(np.asarray(held_distance, np.float64))))
    return moment / held if held > 0 else 1.0


def _block_sums(values: np.ndarray, block: np.ndarray) -> np.ndarray:
    return np.bincount(block, weights=values, minlength=int(block.max()) + 1)


def heldout_mae(residual: np.ndarray, held_distance: np.ndarray, pixel_moment: float) -> float:
    """The held-out MAE (µm) of the module doc: residual (N,) µm, held_distance (N,) px,
    pixel_moment mean(d_pix^P) of the frame."""
    err = np.abs(np.asarray(residual, np.float64))
    g = _powered(np.asarray(held_distance, np.float64))
    return float(pixel_moment * err.sum() / max(g.sum(), 1e-12))


def estimate(
    residual: np.ndarray, held_distance: np.ndarray, block: np.ndarray, pixel_moment: float
) -> Estimate:
    """:func:`heldout_mae` with its 95 % interval (module doc) and the plain mean.

    residual (N,) µm; held_distance (N,) px; block (N,) int64; pixel_moment: mean(d_pix^P)
    over the frame.
    """
    err = np.abs(np.asarray(residual, np.float64))
    g = _powered(np.asarray(held_distance, np.float64))
    a_b, g_b = _block_sums(err, block), _block_sums(g, block)
    keep = np.bincount(block, minlength=len(a_b)) > 0
    a_b, g_b = a_b[keep], g_b[keep]
    ratio = a_b.sum() / max(g_b.sum(), 1e-12)
    m = len(a_b)
    # the ratio's linearized, cluster-robust standard error (blocks as clusters)
    se = math.sqrt(m / max(m - 1, 1) * np.sum((a_b - ratio * g_b) ** 2)) / max(g_b.sum(), 1e-12)
    from scipy import stats  # here: the SDK reads SelfCheck without scipy

    half = float(stats.t.ppf(0.5 + INTERVAL / 2.0, max(m - 1, 1))) * se
    point = pixel_moment * ratio
    low, high = pixel_moment * max(ratio - half, 0.0), pixel_moment * (ratio + half)
    return Estimate(float(point), float(low), float(high), float(err.mean()))


def paired_z(candidate: np.ndarray, default: np.ndarray, block: np.ndarray) -> float:
    """mean(|r_candidate| − |r_default|) over its cluster standard error (blocks as clusters):
    negative when the candidate is better; ±inf when the difference is the same everywhere."""
    diff = np.abs(np.asarray(candidate, np.float64)) - np.abs(np.asarray(default, np.float64))
    d_b = _block_sums(diff, block)
    n_b = np.bincount(block, minlength=len(d_b)).astype(np.float64)
    keep = n_b > 0
    d_b, n_b = d_b[keep], n_b[keep]
    mean = d_b.sum() / n_b.sum()
    clusters = len(d_b)
    var = np.sum((d_b - mean * n_b) ** 2) / n_b.sum() ** 2 * clusters / max(clusters - 1, 1)
    if var <= 0:
        return 0.0 if mean == 0 else math.copysign(math.inf, mean)
    return float(mean / math.sqrt(var))


def choose(residuals: Mapping[str, np.ndarray], default: str, block: np.ndarray) -> str:
    """The method=auto choice of the module doc among ``residuals`` (name -> (N,) µm), which
    holds ``default``; ties keep the earlier name."""
    best = min(residuals, key=lambda name: float(np.mean(np.abs(residuals[name]))))
    if best == default:
        return default
    z = paired_z(residuals[best], residuals[default], block)
    return best if z < -SWITCH_Z else default
