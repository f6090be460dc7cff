"""Optical path of cells, shared by the families (see ``rig-facts.md``, refractive index).

Cytoplasm Δn over the medium is drawn per cell (0.02–0.04: n ≈ 1.360 vs 1.335), the nucleus
is 10–25 % lower, nucleoli 0.02–0.04 higher; a 2 % texture and sub-resolution granules
(vesicles, mitochondria) add fine structure. OPL = Σ Δn · h in µm; φ = 2π·OPL/λ.
"""

from __future__ import annotations

import cv2
import numpy as np

from celldepth.training.sim.cell_layout import smooth_noise


def blobs(
    shape: tuple[int, int], centres: np.ndarray, radii: np.ndarray, values: np.ndarray
) -> np.ndarray:
    """Sum of hemispherical bumps value·√(1 − (r/R)²) at (x, y) px centres, float32 (H, W)."""
    h, w = shape
    out = np.zeros(shape, np.float32)
    for (cx, cy), r, v in zip(centres, radii, values, strict=True):
        x0, x1 = max(0, int(cx - r)), min(w, int(cx + r) + 2)
        y0, y1 = max(0, int(cy - r)), min(h, int(cy + r) + 2)
        if x0 >= x1 or y0 >= y1:
            continue
        dx = np.arange(x0, x1)[None, :] - cx
        dy = np.arange(y0, y1)[:, None] - cy
        q = 1.0 - (dx * dx + dy * dy) / max(r * r, 0.25)
        out[y0:y1, x0:x1] += v * np.sqrt(np.clip(q, 0.0, 1.0)).astype(np.float32)
    return out


def nucleoli(
    nuclei: np.ndarray,
    shape: tuple[int, int],
    px: float,
    rng: np.random.Generator,
    dn_cyto: np.ndarray,
    count: tuple[int, int] = (2, 6),
) -> np.ndarray:
    """OPL (µm, float32 (H, W)) of ``count`` (low, high exclusive) nucleoli of 1–3 µm per
    nucleus (Δn 0.02–0.04 above the nucleus). ``nuclei`` rows: label, cx, cy (px), a, b (µm),
    angle (rad)."""
    centres, radii, values = [], [], []
    for lab, cx, cy, a, b, theta in nuclei:
        k = int(rng.integers(*count))
        r = 0.6 * np.sqrt(rng.random(k))
        ang = rng.uniform(0, 2 * np.pi, k)
        u, v = r * np.cos(ang) * a, r * np.sin(ang) * b
        c, s = np.cos(theta), np.sin(theta)
        centres += list(zip(cx + (c * u - s * v) / px, cy + (s * u + c * v) / px, strict=True))
        rad = rng.uniform(0.5, 1.5, k)
        radii += list(rad / px)
        values += list(rng.uniform(0.02, 0.04, k) * 2 * rad * dn_cyto[int(lab)] / 0.03)
    if not centres:
        return np.zeros(shape, np.float32)
    return blobs(shape, np.asarray(centres), np.asarray(radii), np.asarray(values))


def granules(
    labels: np.ndarray, weight: np.ndarray, px: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Sub-resolution vesicles/mitochondria: (OPL µm, absorbance), float32 (H, W).

    Candidates fall uniformly on cell pixels (0.1–0.3 per µm²) and are kept with the
    probability ``weight`` (float (H, W)) at their pixel, e.g. denser around the nucleus.
    """
    cell_px = np.flatnonzero(labels > 0)
    out_opl = np.zeros(labels.shape, np.float32)
    out_abs = np.zeros(labels.shape, np.float32)
    if cell_px.size == 0:
        return out_opl, out_abs
    n = int(cell_px.size * px * px * rng.uniform(0.1, 0.3))
    pick = cell_px[rng.integers(0, cell_px.size, n)]
    keep = rng.random(n) < weight.ravel()[pick]
    pick = pick[keep]
    sigma = 0.25 / px
    area = 2 * np.pi * sigma * sigma
    np.add.at(out_opl.ravel(), pick, rng.uniform(0.008, 0.04, pick.size) * area)
    np.add.at(out_abs.ravel(), pick, rng.exponential(0.01, pick.size) * area)
    blur_opl = np.asarray(cv2.GaussianBlur(out_opl, (0, 0), sigma), np.float32)
    blur_abs = np.asarray(cv2.GaussianBlur(out_abs, (0, 0), sigma), np.float32)
    return blur_opl, blur_abs


def finish_opl(
    opl_base: np.ndarray,
    labels: np.ndarray,
    nuclei: np.ndarray,
    granule_weight: np.ndarray,
    dn: np.ndarray,
    px: float,
    rng: np.random.Generator,
    nucleoli_count: tuple[int, int] = (2, 6),
) -> tuple[np.ndarray, np.ndarray]:
    """(OPL µm, absorbance) float32 (H, W): ``opl_base`` = Σ Δn·h (µm, float32 (H, W)) times
    a 2 % texture, plus nucleoli (``dn`` per label, float (n+1,)) and granules."""
    texture = 1.0 + 0.02 * smooth_noise(labels.shape, 0.6 / px, rng)
    opl = opl_base * texture
    opl += nucleoli(nuclei, labels.shape, px, rng, dn, nucleoli_count)
    g_opl, g_abs = granules(labels, granule_weight, px, rng)
    return (opl + g_opl).astype(np.float32), g_abs.astype(np.float32)


def cell_opl(
    height: np.ndarray,
    labels: np.ndarray,
    nuc_soft: np.ndarray,
    nuclei: np.ndarray,
    granule_weight: np.ndarray,
    px: float,
    dn_range: tuple[float, float],
    rng: np.random.Generator,
    nucleoli_count: tuple[int, int] = (2, 6),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(OPL µm, absorbance, Δn per label) of one layer of cells; float32 (H, W), (H, W), (n+1,).

    Δn is drawn per label in ``dn_range``; ``nuc_soft`` float (H, W) in [0, 1] is the nuclear
    membership (1 inside, soft envelope), where Δn is 10–25 % lower. ``nuclei`` rows as in
    :func:`nucleoli`; ``granule_weight`` as in :func:`granules`.
    """
    n = int(labels.max())
    dn = np.zeros(n + 1, np.float32)
    dn[1:] = rng.uniform(*dn_range, n)
    dn_map = dn[labels] * (1.0 - nuc_soft * rng.uniform(0.1, 0.25))
    opl, absorb = finish_opl(
        dn_map * height, labels, nuclei, granule_weight, dn, px, rng, nucleoli_count
    )
    return opl, absorb, dn
