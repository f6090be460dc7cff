"""Calibration of a predicted uncertainty: interval coverage and a reliability curve.

A model that outputs ``uncertainty`` (float32 (H, W) µm, the scale of a per-pixel error
distribution centred on the predicted height) claims that the central interval
``depth ± half_width(uncertainty, p)`` holds the true height with probability ``p``:

- ``laplace`` (σ = the Laplace scale b): half width = −b · ln(1 − p);
- ``gaussian`` (σ = the standard deviation): half width = σ · Φ⁻¹((1 + p) / 2).

Coverage = the fraction of truths inside; calibrated means coverage ≈ p for every p. Over
pixels the truth is the dense ``depth/`` map; over held-out contacts the map and σ are
sampled bilinearly at each contact (celldepth.core.metrics.sample_bilinear). Per image the
fraction is taken, then averaged over images (as every other metric of the evaluation).
"""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np

from celldepth.core.metrics import sample_bilinear

DISTRIBUTIONS = ("laplace", "gaussian")
NOMINAL = (0.5, 0.9)  # the two intervals the tables report
CURVE = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95)  # the reliability diagram's


def half_width_factor(p: float, distribution: str) -> float:
    """k such that the central ``p`` interval is ± k·σ for the named distribution."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"p: must be in (0, 1), got {p}")
    if distribution == "laplace":
        return -math.log(1.0 - p)
    if distribution == "gaussian":
        return NormalDist().inv_cdf((1.0 + p) / 2.0)
    raise ValueError(f"distribution: must be one of {DISTRIBUTIONS}, got {distribution!r}")


def coverage(
    err: np.ndarray, sigma: np.ndarray, levels: tuple[float, ...], distribution: str
) -> dict[str, float]:
    """{f"{p:g}": fraction of finite |err| ≤ k(p)·σ} for arrays of errors and σ (µm, same
    shape); NaN values when nothing is finite."""
    e = np.abs(np.asarray(err, dtype=np.float64)).ravel()
    s = np.asarray(sigma, dtype=np.float64).ravel()
    ok = np.isfinite(e) & np.isfinite(s)
    e, s = e[ok], np.maximum(s[ok], 0.0)
    out = {}
    for p in levels:
        k = half_width_factor(p, distribution)
        out[f"{p:g}"] = float(np.mean(e <= k * s)) if e.size else math.nan
    return out


def scene_coverage(
    depth: np.ndarray,
    sigma: np.ndarray,
    gt: np.ndarray | None,
    held: np.ndarray,
    distribution: str,
    levels: tuple[float, ...] = CURVE,
) -> dict[str, dict[str, float]]:
    """{"pixels": coverage vs ``gt`` (if any), "heldout": coverage at ``held`` (M, 3) x, y
    (px), height µm (if any)} of one image's map ``depth`` and ``sigma`` (H, W) µm."""
    out: dict[str, dict[str, float]] = {}
    if gt is not None:
        out["pixels"] = coverage(depth - gt, sigma, levels, distribution)
    pts = np.asarray(held, dtype=np.float64).reshape(-1, 3)
    if len(pts):
        d = sample_bilinear(np.asarray(depth, np.float64), pts[:, :2])
        s = sample_bilinear(np.asarray(sigma, np.float64), pts[:, :2])
        out["heldout"] = coverage(d - pts[:, 2], s, levels, distribution)
    return out


def mean_coverage(per_image: list[dict[str, dict[str, float]]]) -> dict[str, dict[str, float]]:
    """Per kind ("pixels", "heldout") and level, the mean over images of their coverage."""
    out: dict[str, dict[str, float]] = {}
    for kind in ("pixels", "heldout"):
        rows = [r[kind] for r in per_image if kind in r]
        if rows:
            out[kind] = {
                p: float(np.nanmean([r[p] for r in rows]))
                if any(np.isfinite(r[p]) for r in rows)
                else math.nan
                for p in rows[0]
            }
    return out
