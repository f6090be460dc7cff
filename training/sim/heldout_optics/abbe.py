"""Partially coherent image of a thin complex object by Abbe's method (source-point sum).

I(x) = Σ_k w_k |F⁻¹[T(f)·P(f + k)·D(f)]|² over the condenser's source points k
(:func:`celldepth.training.sim.heldout_optics.pupil.source_points`), T the object's spectrum,
P the pupil, D the DIC interference factor −i·sin(π f·s − β) (1 otherwise), normalized by the
image of an empty field so the background is 1. One forward FFT, one inverse FFT per source
point, at a fast FFT size of the canvas (edge-padded).
"""

from __future__ import annotations

import numpy as np
from scipy import fft

from celldepth.training.sim.heldout_optics.params import Optics
from celldepth.training.sim.heldout_optics.pupil import frequencies, pupil, source_points


def dic_factor(fx: np.ndarray, fy: np.ndarray, o: Optics) -> np.ndarray:
    """sin(π·s·(f·u) − β) (broadcast shape, float64), u = (cos, sin) of the shear direction:
    ½[e^{iβ}·shift(+s/2) − e^{−iβ}·shift(−s/2)] up to the constant −i."""
    fu = fx * np.cos(o.shear_angle_rad) + fy * np.sin(o.shear_angle_rad)
    return np.sin(np.pi * o.shear_um * fu - o.bias_rad)


def background(o: Optics) -> float:
    """Intensity of an empty field (t = 1): Σ_k w_k |P(k)|² (× sin²β in DIC)."""
    k, w = source_points(o)
    direct = np.abs(pupil(k[:, 0], k[:, 1], o)) ** 2
    level = float(np.sum(w * direct))
    return level * (float(np.sin(o.bias_rad)) ** 2 if o.mode == "dic" else 1.0)


def intensity(t: np.ndarray, px: float, o: Optics) -> np.ndarray:
    """Relative image float32 (H, W) of the complex transmission ``t`` (H, W) at ``px`` µm/px:
    Abbe's sum (module docstring) over the background of an empty field."""
    h, w = t.shape
    size = (fft.next_fast_len(h), fft.next_fast_len(w))
    padded = np.pad(t.astype(np.complex64), ((0, size[0] - h), (0, size[1] - w)), mode="edge")
    spec = fft.fft2(padded, workers=1)
    fx, fy = frequencies(size, px)
    if o.mode == "dic":
        spec = spec * dic_factor(fx, fy, o).astype(np.float32)
    out = np.zeros(size, np.float32)
    passed = np.zeros(size, np.complex64)
    for (kx, ky), weight in zip(*source_points(o), strict=True):
        rows, cols = _support(fy[:, 0] + ky, fx[0] + kx, o.na / o.wavelength_um)
        window = np.ix_(rows, cols)
        passed[:] = 0
        passed[window] = spec[window] * pupil(fx[:, cols] + kx, fy[rows] + ky, o)
        field = fft.ifft2(passed, workers=1)
        out += np.float32(weight) * (field.real**2 + field.imag**2)
    return out[:h, :w] / np.float32(background(o))


def _support(qy: np.ndarray, qx: np.ndarray, cut: float) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices whose pupil frequency (cycles/µm, (H,), (W,)) lies within the
    aperture's bounding square |q| ≤ ``cut``: the pupil is evaluated there only."""
    return np.flatnonzero(np.abs(qy) <= cut), np.flatnonzero(np.abs(qx) <= cut)
