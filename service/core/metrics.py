"""Depth-completion metrics (per image; average over images with :func:`mean_metrics`).

Against dense ground truth (:func:`depth_metrics`), over pixels where the truth is finite
(and inside ``mask``):

* MAE  = mean |pred - gt| (µm);  RMSE = sqrt(mean (pred - gt)²) (µm).
* iMAE = mean |1/pred' - 1/gt| (1/µm); iRMSE = sqrt(mean (1/pred' - 1/gt)²) (1/µm),
  only where gt >= :data:`INVERSE_FLOOR_UM`, with pred' = max(pred, floor). Heights go
  to 0 on the substrate, where an inverse metric is undefined; the floor keeps iMAE about
  the cells, and clamping the prediction stops one near-zero pixel from dominating.
  (KITTI-style inverse metrics are in 1/km for depth in km; the paper reports them in µm,
  which an inverse quantity cannot have, so its numbers are not comparable.)

Without dense truth (:func:`heldout_metrics`): score a map at held-out contacts, i.e.
contacts that were not given to the fill, sampling the map bilinearly at (x, y).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np

INVERSE_FLOOR_UM = 0.5


def _check_pair(pred: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(pred, dtype=np.float64)
    g = np.asarray(gt, dtype=np.float64)
    p, g = np.squeeze(p), np.squeeze(g)
    if p.shape != g.shape:
        raise ValueError(f"pred shape {np.shape(pred)} != gt shape {np.shape(gt)}")
    return p, g


def depth_metrics(
    pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None
) -> dict[str, float]:
    """MAE, RMSE (µm) and iMAE, iRMSE (1/µm) of ``pred`` against ``gt``, both (H, W) µm.

    Valid pixels: finite gt, finite pred, and ``mask`` (bool (H, W)) if given. Keys
    ``mae, rmse, imae, irmse``; NaN when no pixel is valid (inverse metrics: when no valid
    pixel has gt >= INVERSE_FLOOR_UM).
    """
    p, g = _check_pair(pred, gt)
    valid = np.isfinite(g) & np.isfinite(p)
    if mask is not None:
        m = np.squeeze(np.asarray(mask, dtype=bool))
        if m.shape != g.shape:
            raise ValueError(f"mask shape {np.shape(mask)} != gt shape {g.shape}")
        valid &= m
    out = {"mae": math.nan, "rmse": math.nan, "imae": math.nan, "irmse": math.nan}
    if not valid.any():
        return out
    err = p[valid] - g[valid]
    out["mae"] = float(np.mean(np.abs(err)))
    out["rmse"] = float(np.sqrt(np.mean(err**2)))
    inv = valid & (g >= INVERSE_FLOOR_UM)
    if inv.any():
        ierr = 1.0 / np.maximum(p[inv], INVERSE_FLOOR_UM) - 1.0 / g[inv]
        out["imae"] = float(np.mean(np.abs(ierr)))
        out["irmse"] = float(np.sqrt(np.mean(ierr**2)))
    return out


def sample_bilinear(image: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Bilinear samples of an (H, W) map at (M, 2) points x (column), y (row) in pixels.

    Pixel centres are at integers; points beyond the outer centres are clamped to them.
    Returns (M,) float64.
    """
    img = np.asarray(image)  # only the sampled values are converted to float64
    h, w = img.shape
    x = np.clip(xy[:, 0], 0.0, w - 1.0)
    y = np.clip(xy[:, 1], 0.0, h - 1.0)
    x0 = np.minimum(np.floor(x).astype(np.int64), max(w - 2, 0))
    y0 = np.minimum(np.floor(y).astype(np.int64), max(h - 2, 0))
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = x - x0, y - y0

    def at(rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        return np.asarray(img[rows, cols], np.float64)

    top = at(y0, x0) * (1 - fx) + at(y0, x1) * fx
    bottom = at(y1, x0) * (1 - fx) + at(y1, x1) * fx
    return top * (1 - fy) + bottom * fy


def heldout_metrics(pred: np.ndarray, points: np.ndarray) -> dict[str, float]:
    """MAE, RMSE (µm) of an (H, W) µm map at held-out contacts (M, 3) x, y (px), height (µm).

    The map is sampled bilinearly at each contact; rows with non-finite values are skipped.
    Keys ``mae, rmse, n`` (n = contacts scored; metrics NaN when n == 0).
    """
    p = np.squeeze(np.asarray(pred, dtype=np.float64))
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if pts.shape[0] == 0:
        return {"mae": math.nan, "rmse": math.nan, "n": 0}
    err = sample_bilinear(p, pts[:, :2]) - pts[:, 2]
    finite = np.isfinite(err)
    err = err[finite]
    if err.size == 0:
        return {"mae": math.nan, "rmse": math.nan, "n": 0}
    return {
        "mae": float(np.mean(np.abs(err))),
        "rmse": float(np.sqrt(np.mean(err**2))),
        "n": int(err.size),
    }


def mean_metrics(results: Iterable[Mapping[str, float]]) -> dict[str, float]:
    """Average per-image metric dicts key by key, ignoring NaN; counts (key ``n``) are summed.

    Keys present in every dict are kept; a key that is NaN everywhere stays NaN.
    Returns {} for no input.
    """
    items = list(results)
    if not items:
        return {}
    keys = [k for k in items[0] if all(k in d for d in items)]
    out: dict[str, float] = {}
    for key in keys:
        values = np.array([float(d[key]) for d in items])
        if key == "n":
            out[key] = int(values.sum())
            continue
        finite = values[np.isfinite(values)]
        out[key] = float(finite.mean()) if finite.size else math.nan
    return out
