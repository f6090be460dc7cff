"""Hoffman modulation contrast (``rig-facts.md``, "More contrast modes").

An off-axis slit is imaged onto a modulator plate in the objective's back focal plane with
three zones: dark (t_d ≈ 1 %), grey (t_g ≈ 15 %) and clear (100 %). The slit image covers
the grey zone; a phase gradient along the slit axis x' deflects the light by
α = (λ/2π)·∂φ/∂x' and moves a fraction s of the slit image into the clear (s > 0) or dark
(s < 0) zone, s = k·∂φ/∂x' (k in µm/rad). Relative to the grey background the intensity is
1 + (1/t_g − 1)·s for s ≥ 0 and 1 − (1 − t_d/t_g)·|s| for s < 0, saturating softly at
|s| = 1: the linear law I ≈ I0·(1 + k'·∂φ/∂x') for small gradients, with a pseudo-relief
("shadow-cast") look along the slit's angle, no halo. A polarizer over part of the slit
passes a fraction b of the background unmodulated (lower contrast). The gradient is taken
through the objective's incoherent OTF and a Gaussian partial-coherence blur (slit width).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from celldepth.training.sim.optics.common import (
    absorbed,
    blurred_otf,
    directional_filter,
    freq_grid,
    phase,
)
from celldepth.training.sim.render_config import RenderConfig


def draw(cfg: RenderConfig, rng: np.random.Generator) -> dict[str, Any]:
    """Scene parameters: slit angle (rad, any), gain k (µm/rad), zones, unmodulated part."""
    return {
        "slit_angle_rad": float(rng.uniform(0.0, 2 * np.pi)),
        "hoffman_gain_um_per_rad": float(rng.uniform(0.3, 1.5)),
        "zone_dark": float(rng.uniform(0.005, 0.02)),
        "zone_grey": float(rng.uniform(0.1, 0.2)),
        "unmodulated": float(rng.uniform(0.0, 0.5)),
        "slit_blur_um": float(rng.uniform(0.2, 0.6)),
    }


def _soft_unit(s: np.ndarray) -> np.ndarray:
    """|s| softly limited to [0, 1): tanh-like saturation of the slit image's shift."""
    return np.tanh(np.abs(s))


def modulator(s: np.ndarray, t_dark: float, t_grey: float) -> np.ndarray:
    """Relative intensity of the shifted slit image (s in slit widths), 1 at s = 0."""
    u = _soft_unit(s)
    return np.where(s >= 0, 1.0 + (1.0 / t_grey - 1.0) * u, 1.0 - (1.0 - t_dark / t_grey) * u)


def gradient_along(
    opl: np.ndarray, px: float, angle: float, transfer: np.ndarray, wavelength: float
) -> np.ndarray:
    """∂φ/∂x' (rad/µm, float64 (H, W)) along ``angle`` of φ = 2π·OPL/λ, through ``transfer``."""
    phi = phase(opl, wavelength)
    return directional_filter(phi, px, angle, transfer, lambda fu: 2j * np.pi * fu)


def form(
    opl: np.ndarray, absorb: np.ndarray, px: float, cfg: RenderConfig, p: dict[str, Any], dz: float
) -> np.ndarray:
    """Relative intensity float32 (H, W) at focus error ``dz`` µm of OPL/absorbance (H, W)."""
    f = freq_grid(opl.shape, px)
    otf = blurred_otf(f, p["na"], cfg.wavelength_um, cfg.n_medium, dz, p["slit_blur_um"])
    grad = gradient_along(opl, px, p["slit_angle_rad"], otf, cfg.wavelength_um)
    s = p["hoffman_gain_um_per_rad"] * grad
    mod = modulator(s, p["zone_dark"], p["zone_grey"])
    b = p["unmodulated"]
    return absorbed((1.0 - b) * mod + b, absorb, otf)
