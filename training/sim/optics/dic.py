"""Differential interference contrast, Nomarski (``rig-facts.md``, "More contrast modes").

Two orthogonally polarized beams sheared by s (0.1–0.5 µm) along an axis x' interfere
after the analyser: I ∝ sin²(π·Δ/λ + β), Δ = OPL(x + s/2) − OPL(x − s/2), with the bias β
set by the compensator (either sign, 0.15–0.8 rad: near extinction strong relief on a dark
background, near β = π/4 a linear, greyer image). Shown relative to the background
sin²(β). The OPL is imaged through the objective's OTF, a partial-coherence blur and, off
focus, a defocus blur; absorption multiplies. The shear is applied exactly in Fourier space
(Δ̃ = OPL̃ · 2i·sin(π·s·f_x')).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from celldepth.training.sim.optics.common import (
    absorbed,
    blurred_otf,
    directional_filter,
    freq_grid,
)
from celldepth.training.sim.render_config import RenderConfig


def draw(cfg: RenderConfig, rng: np.random.Generator) -> dict[str, Any]:
    """Scene parameters: shear (µm), shear angle (rad), bias β (rad), condenser blur (µm)."""
    return {
        "shear_um": float(rng.uniform(0.1, 0.5)),
        "shear_angle_rad": float(rng.uniform(0.0, np.pi)),
        "bias_rad": float(rng.choice([-1.0, 1.0]) * rng.uniform(0.15, 0.8)),
        "condenser_blur_um": float(rng.uniform(0.1, 0.4)),
    }


def sheared_difference(
    opl: np.ndarray, px: float, shear: float, angle: float, transfer: np.ndarray
) -> np.ndarray:
    """Δ = OPL(x + s/2·u) − OPL(x − s/2·u) (µm, float64 (H, W)), u = (cos, sin)(angle)."""
    return directional_filter(opl, px, angle, transfer, lambda fu: 2j * np.sin(np.pi * shear * fu))


def form(
    opl: np.ndarray, absorb: np.ndarray, px: float, cfg: RenderConfig, p: dict[str, Any], dz: float
) -> np.ndarray:
    """Relative intensity float32 (H, W) at focus error ``dz`` µm of OPL/absorbance (H, W)."""
    f = freq_grid(opl.shape, px)
    otf = blurred_otf(f, p["na"], cfg.wavelength_um, cfg.n_medium, dz, p["condenser_blur_um"])
    delta = sheared_difference(opl, px, p["shear_um"], p["shear_angle_rad"], otf)
    beta = p["bias_rad"]
    rel = np.sin(np.pi * delta / cfg.wavelength_um + beta) ** 2 / np.sin(beta) ** 2
    return absorbed(rel, absorb, otf)
