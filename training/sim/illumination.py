"""Illumination field (``rig-facts.md``, "Optics and camera"; drift ranges *typical*).

Vignetting I0·(1 − a·(r/rmax)²), a = 0.05–0.2, around a jittered centre; a linear gradient
of 2–5 %; 0–3 soft out-of-focus dust discs of 20–80 px at 1–3 % contrast; a smooth
low-frequency non-uniformity of 0–3 % (condenser/lamp drift) and a row-wise intensity drift
of 0–1 % during a rolling-shutter readout (lamp flicker).
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from celldepth.training.sim.cell_layout import smooth_noise
from celldepth.training.sim.render_config import RenderConfig


def _drift(
    shape: tuple[int, int], cfg: RenderConfig, rng: np.random.Generator, params: dict[str, Any]
) -> np.ndarray:
    """Multiplicative drift field float32 (H, W): smooth non-uniformity × row flicker."""
    h, w = shape
    amp = float(rng.uniform(*cfg.illumination_drift))
    field = 1.0 + amp * smooth_noise(shape, max(h, w) / 4.0, rng)
    flicker = float(rng.uniform(*cfg.flicker))
    period = rng.uniform(40.0, 400.0)
    rows = 1.0 + flicker * np.sin(2 * np.pi * np.arange(h) / period + rng.uniform(0, 2 * np.pi))
    params.update(illumination_drift=amp, flicker=flicker)
    return (field * rows[:, None].astype(np.float32)).astype(np.float32)


def illumination(
    shape: tuple[int, int], cfg: RenderConfig, rng: np.random.Generator, params: dict[str, Any]
) -> np.ndarray:
    """I0 field (mean ≈ 1), float32 (H, W); ``params`` records what was drawn."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    cx, cy = w / 2 * (1 + rng.normal(0, 0.1)), h / 2 * (1 + rng.normal(0, 0.1))
    r2 = (xx - cx) ** 2 + (yy - cy) ** 2
    a = float(rng.uniform(*cfg.vignetting))
    field = 1.0 - a * r2 / r2.max()
    g = float(rng.uniform(*cfg.gradient))
    ang = rng.uniform(0, 2 * np.pi)
    proj = np.cos(ang) * xx + np.sin(ang) * yy
    field *= 1.0 + g * ((proj - proj.min()) / (np.ptp(proj) + 1e-6) - 0.5)
    n_dust = int(rng.integers(0, cfg.max_dust + 1))
    for _ in range(n_dust):
        rad = rng.uniform(10, 40)
        disc = (xx - rng.uniform(0, w)) ** 2 + (yy - rng.uniform(0, h)) ** 2 < rad * rad
        soft = cv2.GaussianBlur(disc.astype(np.float32), (0, 0), 0.25 * rad)
        field *= 1.0 - rng.uniform(0.01, 0.03) * soft
    params.update(vignetting=a, gradient=g, n_dust=n_dust)
    return (field * _drift(shape, cfg, rng, params)).astype(np.float32)
