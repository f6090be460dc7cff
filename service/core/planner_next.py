"""Next-best contacts: where the next ``count`` contacts most reduce the expected error.

Input: the calibrated per-pixel uncertainty σ (µm, E|error| = σ; celldepth.core.uncertainty) of
the map completed from the contacts taken so far. A contact at p is modelled as removing the
expected error around it with a Gaussian profile k_p(q) = exp(−|p − q|² / 2ℓ²), so its gain is
G(p) = Σ_q σ(q)·k_p(q), the σ map blurred with a Gaussian of width ℓ. Greedy batch selection:

0. discount the map around every contact taken so far, σ ← σ·Π_c (1 − k_c);
1. take the pixel of largest G among the allowed ones (none within the planner's minimum
   spacing, celldepth.core.planner.min_spacing_px, of a contact taken or a target chosen);
2. discount the map around it, σ ← σ·(1 − k_p), recompute G, repeat.

Step 2 is the batch diversity: after one target, its neighbourhood has little left to gain,
so ten targets spread over ten uncertain places instead of crowding one cell. Step 0 carries the
same rule across batches: the ensemble-spread σ does not fall near contacts as fast as the error
does (the passes keep disagreeing on steep cell rims however many contacts sit there), and
without it successive batches piled onto the few tallest cells (``discount_taken=False``; the
closed-loop benchmark's ``--ablation`` compares the two, docs/uncertainty.md). ℓ is the
correlation length of σ (the lag where its autocorrelation falls to 1/e; σ rises between
contacts and vanishes at them, so ℓ tracks the contact spacing), clipped to
[``spacing``, a quarter of the frame's shorter side].
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from celldepth.core.errors import FieldError, InvalidInput

STRATEGY = "next"


def correlation_length_px(sigma: np.ndarray) -> float:
    """Lag (px) where the radially averaged autocorrelation of σ − mean(σ) falls below 1/e.

    sigma: float (H, W). A constant map gives the frame's shorter side.
    """
    s = np.asarray(sigma, np.float64)
    s = s - s.mean()
    if not np.any(s):
        return float(min(s.shape))
    h, w = s.shape
    f = np.fft.rfft2(s, (2 * h, 2 * w))
    ac = np.fft.irfft2(f * np.conj(f), (2 * h, 2 * w))
    ac = np.fft.fftshift(ac / ac[0, 0])
    yy, xx = np.indices(ac.shape)
    r = np.hypot(yy - h, xx - w).astype(np.int64)
    limit = min(h, w)
    keep = r < limit
    radial = np.bincount(r[keep], ac[keep]) / np.maximum(np.bincount(r[keep]), 1)
    below = np.nonzero(radial < math.exp(-1.0))[0]
    return float(below[0]) if below.size else float(limit)


def _blur(arr: np.ndarray, ell: float) -> np.ndarray:
    return np.asarray(cv2.GaussianBlur(arr, (0, 0), ell, borderType=cv2.BORDER_REFLECT), np.float32)


def _blocks(arr: np.ndarray, q: int, reduce: str) -> np.ndarray:
    """(H, W) -> (ceil(H/q), ceil(W/q)) block means (``"mean"``) or any-of (``"any"``); the
    frame is padded by edge replication (means) or with False (any)."""
    h, w = arr.shape
    hc, wc = -(-h // q), -(-w // q)
    pad = ((0, hc * q - h), (0, wc * q - w))
    if reduce == "any":
        return np.asarray(np.pad(arr, pad).reshape(hc, q, wc, q).any(axis=(1, 3)))
    return np.pad(arr, pad, mode="edge").reshape(hc, q, wc, q).mean(axis=(1, 3), dtype=np.float64)


def _block(allowed: np.ndarray, x: float, y: float, spacing: int) -> None:
    """Forbid every pixel closer than ``spacing`` to (x, y)."""
    h, w = allowed.shape
    y0, y1 = max(int(y) - spacing, 0), min(int(y) + spacing + 2, h)
    x0, x1 = max(int(x) - spacing, 0), min(int(x) + spacing + 2, w)
    yy, xx = np.mgrid[y0:y1, x0:x1]
    allowed[y0:y1, x0:x1] &= (xx - x) ** 2 + (yy - y) ** 2 >= spacing * spacing


def _pixel_in(allowed: np.ndarray, cell: tuple[int, int], q: int) -> tuple[int, int]:
    """The allowed pixel (x, y) of coarse cell (row, col) nearest the cell's centre."""
    r, c = cell
    sub = allowed[r * q : (r + 1) * q, c * q : (c + 1) * q]
    yy, xx = np.nonzero(sub)
    centre = (sub.shape[0] - 1) / 2.0, (sub.shape[1] - 1) / 2.0
    i = int(np.argmin((yy - centre[0]) ** 2 + (xx - centre[1]) ** 2))
    return c * q + int(xx[i]), r * q + int(yy[i])


def _kept(cx: np.ndarray, cy: np.ndarray, x: float, y: float, ell: float) -> np.ndarray:
    """1 − k_p at block centres (cx, cy): what a contact at (x, y) leaves of the error."""
    k = np.exp(-((cx - x) ** 2 + (cy - y) ** 2) / (2.0 * ell * ell))
    return (1.0 - k).astype(np.float32)


def plan_next(
    sigma: np.ndarray,
    points: np.ndarray,
    count: int,
    spacing: int,
    length_px: float | None = None,
    discount_taken: bool = True,
) -> np.ndarray:
    """Up to ``count`` next targets, int64 (K, 2) x (column), y (row), best first.

    sigma: float32 (H, W) µm, the current map's uncertainty; points: (N, >=2) x, y px of the
    contacts taken so far (N ≥ 1); spacing: the minimum distance (px) between any two of
    contacts and targets; length_px: ℓ (default :func:`correlation_length_px`, clipped);
    discount_taken: step 0 of the module docstring.
    The gain is computed on blocks of q = max(1, ⌊ℓ/4⌋) pixels (it is smooth on the scale ℓ);
    a target is the allowed pixel nearest its block's centre. Fewer than ``count`` when no
    allowed pixel is left. InvalidInput naming ``contacts`` when there are none.
    """
    pts = np.asarray(points, np.float64)
    if pts.size == 0:
        reason = "strategy next needs the contacts taken so far (at least one)"
        raise InvalidInput(f"contacts: {reason}", [FieldError("contacts", reason)])
    s = np.asarray(sigma, np.float32)
    shape = (int(s.shape[0]), int(s.shape[1]))
    lo, hi = float(spacing), max(float(spacing), min(shape) / 4.0)
    ell = float(np.clip(length_px or correlation_length_px(s), lo, hi))
    q = max(1, int(ell // 4))
    coarse = _blocks(s, q, "mean").astype(np.float32)
    yy, xx = np.indices(coarse.shape)
    cy = np.asarray(yy * q + (q - 1) / 2.0)  # block centres, full-frame px
    cx = np.asarray(xx * q + (q - 1) / 2.0)
    allowed = np.ones(shape, bool)
    for x, y in pts[:, :2]:
        _block(allowed, float(x), float(y), spacing)
        if discount_taken:
            coarse *= _kept(cx, cy, float(x), float(y), ell)
    chosen: list[tuple[int, int]] = []
    while len(chosen) < count:
        gain = np.where(_blocks(allowed, q, "any"), _blur(coarse, ell / q), -np.inf)
        cell = np.unravel_index(int(np.argmax(gain)), gain.shape)
        if not np.isfinite(gain[cell]):
            break
        x, y = _pixel_in(allowed, (int(cell[0]), int(cell[1])), q)
        chosen.append((x, y))
        _block(allowed, float(x), float(y), spacing)
        coarse *= _kept(cx, cy, float(x), float(y), ell)
    return np.array(chosen, np.int64).reshape(-1, 2)
