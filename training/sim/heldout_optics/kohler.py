"""Köhler illumination of the held-out model: the field's relative irradiance (mean ≈ 1).

A cos⁴-like fall-off 1/(1 + c·r²)² about an axis jittered by up to 10 % of the frame
(r: distance over the half diagonal; c 0–0.15, i.e. 0–24 % darker corners) times a smooth
quadratic non-uniformity 1 + Σ a_i·m_i(x, y) over the monomials x, y, x², xy, y² of the
frame's centred coordinates in [−1, 1] (a_i ~ N(0, s²), s 0–0.02: a misaligned lamp).
"""

from __future__ import annotations

from typing import Any

import numpy as np

FALLOFF = (0.0, 0.15)
NONUNIFORMITY = (0.0, 0.02)


def kohler_field(
    shape: tuple[int, int], rng: np.random.Generator, params: dict[str, Any]
) -> np.ndarray:
    """Relative irradiance float32 (H, W); ``params`` records the drawn fall-off and spread."""
    h, w = shape
    y = np.linspace(-1.0, 1.0, h)[:, None]
    x = np.linspace(-1.0, 1.0, w)[None, :]
    cx, cy = rng.uniform(-0.1, 0.1, 2)
    r2 = ((x - cx) ** 2 + (y - cy) ** 2) / 2.0  # 1 at a corner of the centred frame
    c = float(rng.uniform(*FALLOFF))
    s = float(rng.uniform(*NONUNIFORMITY))
    a = rng.normal(0.0, s, 5)
    poly = 1.0 + a[0] * x + a[1] * y + a[2] * x * x + a[3] * x * y + a[4] * y * y
    field = poly / (1.0 + c * r2) ** 2
    params.update(kohler_falloff=c, kohler_nonuniformity=s)
    return (field / field.mean()).astype(np.float32)
