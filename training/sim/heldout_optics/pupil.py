"""The objective's pupil and the condenser's source points, in spatial frequency (cycles/µm).

A pupil coordinate q is a spatial frequency; the aperture is |q| ≤ NA/λ. For the source
point k (the transverse frequency of its tilted plane wave) the object frequency f reaches
the pupil at q = f + k (Abbe's view of the microscope: the tilted plane wave shifts the
object's spectrum across the pupil).
"""

from __future__ import annotations

import numpy as np

from celldepth.training.sim.heldout_optics.params import Optics

GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))


def frequencies(shape: tuple[int, int], px: float) -> tuple[np.ndarray, np.ndarray]:
    """(fx (1, W), fy (H, 1)) in cycles/µm, float64, in ``np.fft.fft2`` layout for pixel ``px``."""
    fy = np.fft.fftfreq(shape[0], d=px)[:, None]
    fx = np.fft.fftfreq(shape[1], d=px)[None, :]
    return fx, fy


def pupil(qx: np.ndarray, qy: np.ndarray, o: Optics) -> np.ndarray:
    """Complex pupil P(q) (broadcast shape of ``qx``, ``qy``; complex64): the circular aperture
    NA/λ, the defocus phase 2π·Δz·(√((n/λ)² − |q|²) − n/λ), primary spherical aberration
    2π·a·(6ρ⁴ − 6ρ² + 1) with ρ = |q|·λ/NA and, in phase contrast, the phase ring
    τ·exp(iθ) on |ρ − ρ_ring| ≤ w/2."""
    qx, qy = np.asarray(qx, np.float32), np.asarray(qy, np.float32)
    q2 = qx * qx + qy * qy
    k = np.float32(o.n_medium / o.wavelength_um)
    rho2 = q2 * np.float32((o.wavelength_um / o.na) ** 2)
    wave = np.float32(2 * np.pi * o.defocus_um) * (np.sqrt(np.maximum(k * k - q2, 0)) - k)
    if o.spherical_waves:
        zernike = np.float32(6) * rho2 * rho2 - np.float32(6) * rho2 + np.float32(1)
        wave = wave + np.float32(2 * np.pi * o.spherical_waves) * zernike
    p = np.zeros(wave.shape, np.complex64)
    inside = rho2 <= 1.0
    p.real[inside], p.imag[inside] = np.cos(wave[inside]), np.sin(wave[inside])
    if o.mode == "phase":
        on_ring = np.abs(np.sqrt(rho2) - np.float32(o.ring_radius_ratio)) <= o.ring_width_ratio / 2
        p[on_ring] *= np.complex64(o.ring_amplitude * np.exp(1j * o.ring_phase_rad))
    return p


def source_points(o: Optics) -> tuple[np.ndarray, np.ndarray]:
    """Condenser source points: (k (N, 2) kx, ky cycles/µm, weights (N,) summing to 1).

    Phase contrast: N points evenly on the annulus of radius ρ_ring·NA/λ. Bright field and
    DIC: N points of a sunflower pattern filling the disc σ·NA/λ (equal areas, so equal
    weights), or the single on-axis point when σ = 0. Both rotated by the drawn angle.
    """
    n = max(int(o.source_points), 1)
    cut = o.na / o.wavelength_um
    j = np.arange(n, dtype=np.float64)
    if o.mode == "phase":
        radius = np.full(n, o.ring_radius_ratio * cut)
        angle = 2 * np.pi * j / n + o.source_rotation_rad
    elif o.condenser_ratio <= 0.0:
        return np.zeros((1, 2)), np.ones(1)
    else:
        radius = o.condenser_ratio * cut * np.sqrt((j + 0.5) / n)
        angle = GOLDEN_ANGLE * j + o.source_rotation_rad
    k = np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])
    return k, np.full(n, 1.0 / n)
