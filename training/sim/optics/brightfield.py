"""Defocused bright field (``rig-facts.md``, "Image formation").

Weak-phase/weak-amplitude transfer Ĩ = I0[δ + 2 sin(χ) φ̃ − 2 cos(χ) μ̃],
χ = πλΔz|f|²/n, through the coherent pupil (cut-off NA/λ: the weak-object transfer at a small
condenser aperture), damped by a Gaussian partial-coherence envelope
exp(−(π·NA_c/n·Δz·|f|)²). Cells are nearly invisible in focus; the contrast sign flips with
the side of focus, so the nominal defocus is drawn with |Δz| ∈ [0.5, 3] µm and either sign.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from celldepth.training.sim.optics.common import coherent_pupil, freq_grid, phase
from celldepth.training.sim.render_config import RenderConfig


def draw(cfg: RenderConfig, rng: np.random.Generator) -> dict[str, Any]:
    """Scene parameters: nominal defocus (µm, signed) and condenser NA."""
    sign = cfg.defocus_sign if cfg.defocus_sign else rng.choice([-1, 1])
    dz = float(sign * rng.uniform(*cfg.defocus_um))
    na_c = float(rng.uniform(*cfg.coherence_na))
    return {"defocus_um": dz, "coherence_na": na_c}


def form(
    opl: np.ndarray, absorb: np.ndarray, px: float, cfg: RenderConfig, p: dict[str, Any], dz: float
) -> np.ndarray:
    """Relative intensity float32 (H, W) at defocus ``dz`` µm of OPL/absorbance (H, W)."""
    f = freq_grid(opl.shape, px)
    chi = np.pi * cfg.wavelength_um * dz * f * f / cfg.n_medium
    envelope = np.exp(-((np.pi * p["coherence_na"] / cfg.n_medium * dz * f) ** 2))
    otf = coherent_pupil(f, p["na"], cfg.wavelength_um) * envelope  # weak-object transfer
    phi = np.fft.rfft2(phase(opl, cfg.wavelength_um))
    mu = np.fft.rfft2(absorb)
    spec = otf * (2.0 * np.sin(chi) * phi - 2.0 * np.cos(chi) * mu)
    out = 1.0 + np.fft.irfft2(spec, s=opl.shape)
    return np.clip(out, 0.02, None).astype(np.float32)
