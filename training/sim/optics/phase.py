"""Positive (dark) Zernike phase contrast (Yin et al. 2012; ``rig-facts.md``).

g = (δ − airy) ∗ φ, where the Zernike ring passes the low spatial frequencies unconverted:
``airy`` is the ring's low-pass, a soft disc of radius ``f_ring`` in frequency (an Airy-like
kernel in space). I = C·(1 − A·tanh(κ g / A)): linear for thin lamellae, saturating (at ±A)
for nuclei and rounded cells; thick regions are dark with a bright halo, broad flat regions
shade off to grey. Imaged through the incoherent OTF of the objective; off focus, a
geometric defocus blur and the defocus (transport-of-intensity) term 2·sin(χ)·φ̃ add in.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from celldepth.training.sim.optics.common import (
    absorbed,
    defocus_mtf,
    freq_grid,
    objective_otf,
    phase,
)
from celldepth.training.sim.render_config import RenderConfig


def draw(cfg: RenderConfig, rng: np.random.Generator) -> dict[str, Any]:
    """Scene parameters: ring cut-off (cycles/µm), gain (per rad), saturation."""
    f_ring = float(rng.uniform(0.03, 0.08))  # cycles/µm: halo of ~12–35 µm
    kappa = float(rng.uniform(0.8, 1.3))  # per radian
    sat = float(rng.uniform(0.5, 0.7))
    return {"ring_cutoff_per_um": f_ring, "phase_gain_per_rad": kappa, "phase_saturation": sat}


def form(
    opl: np.ndarray, absorb: np.ndarray, px: float, cfg: RenderConfig, p: dict[str, Any], dz: float
) -> np.ndarray:
    """Relative intensity float32 (H, W) at focus error ``dz`` µm of OPL/absorbance (H, W)."""
    f_ring, sat = p["ring_cutoff_per_um"], p["phase_saturation"]
    f = freq_grid(opl.shape, px)
    ring = 1.0 / (1.0 + np.exp((f - f_ring) / (0.2 * f_ring)))
    ring /= ring.flat[0]
    otf = objective_otf(f, p["na"], cfg.wavelength_um)
    if dz:
        otf = otf * defocus_mtf(f, dz, p["na"], cfg.n_medium)
    phi = np.fft.rfft2(phase(opl, cfg.wavelength_um))
    spec = otf * (1.0 - ring) * phi
    if dz:
        chi = np.pi * cfg.wavelength_um * dz * f * f / cfg.n_medium
        spec = spec - otf * 2.0 * np.sin(chi) * phi / p["phase_gain_per_rad"]
    g = np.fft.irfft2(spec, s=opl.shape)
    dark = 1.0 - sat * np.tanh(p["phase_gain_per_rad"] * g / sat)
    return absorbed(dark, absorb, otf)
