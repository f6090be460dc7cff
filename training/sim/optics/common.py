"""Fourier-optics helpers shared by the contrast modes (frequencies in cycles/µm)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def freq_grid(shape: tuple[int, int], px: float) -> np.ndarray:
    """|f| in cycles/µm, float64 (H, W//2+1), laid out for ``np.fft.rfft2``."""
    fy = np.fft.fftfreq(shape[0], d=px)[:, None]
    fx = np.fft.rfftfreq(shape[1], d=px)[None, :]
    return np.sqrt(fx * fx + fy * fy)


def freq_xy(shape: tuple[int, int], px: float) -> tuple[np.ndarray, np.ndarray]:
    """(fx, fy) in cycles/µm, float64 broadcastable to (H, W//2+1), for ``np.fft.rfft2``."""
    fy = np.fft.fftfreq(shape[0], d=px)[:, None]
    fx = np.fft.rfftfreq(shape[1], d=px)[None, :]
    return fx, fy


def directional_filter(
    field: np.ndarray,
    px: float,
    angle: float,
    transfer: np.ndarray,
    response: Callable[[np.ndarray], np.ndarray],
) -> np.ndarray:
    """``field`` (H, W) filtered by ``transfer`` (rfft2 layout) and by ``response(f_u)``, a
    function of the frequency f_u (cycles/µm) along the direction ``angle`` (rad); float64."""
    fx, fy = freq_xy(field.shape, px)
    fu = fx * np.cos(angle) + fy * np.sin(angle)
    spec = np.fft.rfft2(field) * transfer * response(fu)
    return np.fft.irfft2(spec, s=field.shape)


def coherent_pupil(f: np.ndarray, na: float, wavelength: float, soft: float = 0.3) -> np.ndarray:
    """Amplitude transfer: 1 well inside NA/λ, a linear roll-off of ±``soft``·NA/λ around it
    (a partially coherent condenser smooths the coherent cut-off and its ringing)."""
    cut = na / wavelength
    return np.clip(0.5 - (f - cut) / (2 * soft * cut), 0.0, 1.0)


def objective_otf(f: np.ndarray, na: float, wavelength: float) -> np.ndarray:
    """Incoherent OTF of a circular pupil: (2/π)(acos ν − ν√(1−ν²)), ν = f λ / (2 NA)."""
    nu = np.clip(f * wavelength / (2.0 * na), 0.0, 1.0)
    return (2.0 / np.pi) * (np.arccos(nu) - nu * np.sqrt(1.0 - nu * nu))


def defocus_mtf(f: np.ndarray, dz: float, na: float, n_medium: float) -> np.ndarray:
    """Geometric defocus blur: a Gaussian MTF exp(−(π·σ·f)²·2) with σ = |Δz|·NA/(2n) µm
    (half the blur-disc radius), 1 in focus."""
    sigma = abs(dz) * na / (2.0 * n_medium)
    return np.exp(-2.0 * (np.pi * sigma * f) ** 2)


def phase(opl: np.ndarray, wavelength: float) -> np.ndarray:
    """Phase φ = 2π·OPL/λ (rad), same shape and dtype kind as ``opl`` (µm)."""
    return 2 * np.pi * opl / wavelength


def blurred_otf(
    f: np.ndarray, na: float, wavelength: float, n_medium: float, dz: float, blur_um: float
) -> np.ndarray:
    """Incoherent OTF (shape of ``f``) of the objective at focus error ``dz`` µm, times a
    Gaussian partial-coherence blur exp(−2(π·blur·f)²) of ``blur_um`` µm (condenser, slit)."""
    otf = objective_otf(f, na, wavelength)
    otf = otf * defocus_mtf(f, dz, na, n_medium)
    return otf * np.exp(-2.0 * (np.pi * blur_um * f) ** 2)


def absorbed(rel: np.ndarray, absorb: np.ndarray, otf: np.ndarray) -> np.ndarray:
    """Relative intensity ``rel`` (H, W) times the transmission 1 − 2μ of the absorbance
    (H, W) imaged through ``otf`` (rfft2 layout), both floored at 0.02; float32 (H, W)."""
    mu = np.fft.irfft2(otf * np.fft.rfft2(absorb), s=absorb.shape)
    out = rel * np.clip(1.0 - 2.0 * mu, 0.02, None)
    return np.clip(out, 0.02, None).astype(np.float32)
