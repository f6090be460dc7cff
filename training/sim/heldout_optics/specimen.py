"""The specimen as a thin complex object: transmission from OPL and absorbance, and this
model's own substrate particles (dust, precipitate: visible, no height)."""

from __future__ import annotations

import numpy as np

REFERENCE_FIELD_UM2 = 187.5 * 140.6  # a 640×480 frame at 0.293 µm/px (20×)
MAX_PARTICLES = 15  # per reference field
PARTICLE_SIGMA_UM = (0.3, 2.0)
PARTICLE_ABSORBANCE = (0.05, 0.5)
PARTICLE_OPL_UM = (0.0, 0.2)


def transmission(opl: np.ndarray, absorb: np.ndarray, wavelength_um: float) -> np.ndarray:
    """t = exp(−A/2)·exp(i·2π·OPL/λ), complex64 (H, W), of OPL (µm) and absorbance A (H, W)
    (A: natural-log optical density, so |t|² = exp(−A))."""
    a = np.asarray(absorb, np.float32)
    phi = np.float32(2 * np.pi / wavelength_um) * np.asarray(opl, np.float32)
    return (np.exp(-0.5 * a) * np.exp(1j * phi)).astype(np.complex64)


def particles(
    shape: tuple[int, int], px: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, int]:
    """(OPL µm, absorbance, count): Gaussian particles of σ 0.3–2 µm (log-uniform), core
    absorbance 0.05–0.5 and OPL 0–0.2 µm, 0–15 per reference field scaled by area; float32
    (H, W) each."""
    h, w = shape
    area = h * w * px * px / REFERENCE_FIELD_UM2
    count = int(rng.poisson(rng.uniform(0, MAX_PARTICLES) * area))
    opl = np.zeros(shape, np.float32)
    absorb = np.zeros(shape, np.float32)
    lo, hi = np.log(PARTICLE_SIGMA_UM)
    for _ in range(count):
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        sigma = float(np.exp(rng.uniform(lo, hi))) / px
        a, o = rng.uniform(*PARTICLE_ABSORBANCE), rng.uniform(*PARTICLE_OPL_UM)
        r = int(np.ceil(4 * sigma))
        x0, x1, y0, y1 = (
            max(int(cx) - r, 0),
            min(int(cx) + r + 1, w),
            max(int(cy) - r, 0),
            min(int(cy) + r + 1, h),
        )
        yy, xx = np.mgrid[y0:y1, x0:x1]
        bump = np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * sigma * sigma)).astype(np.float32)
        absorb[y0:y1, x0:x1] += np.float32(a) * bump
        opl[y0:y1, x0:x1] += np.float32(o) * bump
    return opl, absorb, count
