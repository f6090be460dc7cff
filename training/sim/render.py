"""Synthetic rig, part 2: image formation from a height map (see ``rig-facts.md``).

1. Optical path: refractive-index excess over the medium per cell (cytoplasm Δn 0.02–0.04,
   nucleus slightly lower, nucleoli higher, granule texture) times the height; debris adds
   absorption and a little phase but no height. φ = 2π·OPL/λ.
2. Optics, in Fourier space on the padded canvas:
   - bright field, defocus Δz (|Δz| ∈ [0.5, 3] µm, either sign): weak-phase/weak-amplitude
     transfer Ĩ = I0[δ + 2 sin(χ) φ̃ − 2 cos(χ) μ̃], χ = πλΔz|f|²/n, damped by a Gaussian
     partial-coherence envelope;
   - phase contrast: g = (δ − airy) ∗ φ with the Zernike ring's low-pass (a soft disc in
     frequency, i.e. an Airy-like kernel) → I = C·exp(−κ g): dark cells, bright halo, shade-off;
   - bright field through the coherent pupil (cut-off NA/λ: the weak-object transfer at a
     small condenser aperture), phase contrast through the incoherent OTF (NA 0.45: Airy
     radius ≈ 0.75 µm, ~2.5 px at 20×).
3. Illumination: vignetting I0(1 − a(r/rmax)²), linear gradient, out-of-focus dust discs.
4. Camera (IMX249): PRNU, Poisson shot noise, read noise, gain, offset, 12-bit clip, → 8 bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from training.sim.cell_layout import smooth_noise

FULL_WELL_E = 32000.0
READ_NOISE_E = 7.0
ADC_MAX = 4095
REFERENCE_FIELD_UM2 = 640 * 480 * 0.293**2  # the rig's 20× field


@dataclass
class RenderConfig:
    """Ranges the renderer draws from (µm, rad, fractions); ``defocus_sign`` +1, -1, 0 = mixed."""

    wavelength_um: float = 0.55
    n_medium: float = 1.335
    na: float = 0.45
    defocus_um: tuple[float, float] = (0.5, 3.0)
    defocus_sign: int = 0
    coherence_na: tuple[float, float] = (0.05, 0.2)
    dn_cytoplasm: tuple[float, float] = (0.02, 0.04)
    background_fraction: tuple[float, float] = (0.4, 0.8)
    vignetting: tuple[float, float] = (0.05, 0.2)
    gradient: tuple[float, float] = (0.02, 0.05)
    max_debris: int = 20
    max_dust: int = 3
    prnu: float = 0.01


def freq_grid(shape: tuple[int, int], px: float) -> np.ndarray:
    """|f| in cycles/µm, float64 (H, W//2+1), laid out for ``np.fft.rfft2``."""
    fy = np.fft.fftfreq(shape[0], d=px)[:, None]
    fx = np.fft.rfftfreq(shape[1], d=px)[None, :]
    return np.sqrt(fx * fx + fy * fy)


def coherent_pupil(f: np.ndarray, na: float, wavelength: float, soft: float = 0.3) -> np.ndarray:
    """Amplitude transfer: 1 well inside NA/λ, a linear roll-off of ±``soft``·NA/λ around it
    (a partially coherent condenser smooths the coherent cut-off and its ringing)."""
    cut = na / wavelength
    return np.clip(0.5 - (f - cut) / (2 * soft * cut), 0.0, 1.0)


def objective_otf(f: np.ndarray, na: float, wavelength: float) -> np.ndarray:
    """Incoherent OTF of a circular pupil: (2/π)(acos ν − ν√(1−ν²)), ν = f λ / (2 NA)."""
    nu = np.clip(f * wavelength / (2.0 * na), 0.0, 1.0)
    return (2.0 / np.pi) * (np.arccos(nu) - nu * np.sqrt(1.0 - nu * nu))


def _blobs(
    shape: tuple[int, int], centres: np.ndarray, radii: np.ndarray, values: np.ndarray
) -> np.ndarray:
    """Sum of hemispherical bumps value·√(1 − (r/R)²) at (x, y) px centres, float32 (H, W)."""
    h, w = shape
    out = np.zeros(shape, np.float32)
    for (cx, cy), r, v in zip(centres, radii, values, strict=True):
        x0, x1 = max(0, int(cx - r)), min(w, int(cx + r) + 2)
        y0, y1 = max(0, int(cy - r)), min(h, int(cy + r) + 2)
        if x0 >= x1 or y0 >= y1:
            continue
        dx = np.arange(x0, x1)[None, :] - cx
        dy = np.arange(y0, y1)[:, None] - cy
        q = 1.0 - (dx * dx + dy * dy) / max(r * r, 0.25)
        out[y0:y1, x0:x1] += v * np.sqrt(np.clip(q, 0.0, 1.0)).astype(np.float32)
    return out


def _nucleoli(
    nuclei: np.ndarray,
    shape: tuple[int, int],
    px: float,
    rng: np.random.Generator,
    dn_cyto: np.ndarray,
) -> np.ndarray:
    """OPL (µm) of 2–5 nucleoli of 1–3 µm per nucleus (Δn 0.02–0.04 above the nucleus)."""
    centres, radii, values = [], [], []
    for lab, cx, cy, a, b, theta in nuclei:
        k = int(rng.integers(2, 6))
        r = 0.6 * np.sqrt(rng.random(k))
        ang = rng.uniform(0, 2 * np.pi, k)
        u, v = r * np.cos(ang) * a, r * np.sin(ang) * b
        c, s = np.cos(theta), np.sin(theta)
        centres += list(zip(cx + (c * u - s * v) / px, cy + (s * u + c * v) / px, strict=True))
        rad = rng.uniform(0.5, 1.5, k)
        radii += list(rad / px)
        values += list(rng.uniform(0.02, 0.04, k) * 2 * rad * dn_cyto[int(lab)] / 0.03)
    if not centres:
        return np.zeros(shape, np.float32)
    return _blobs(shape, np.asarray(centres), np.asarray(radii), np.asarray(values))


def _granules(
    labels: np.ndarray, rho: np.ndarray, own: np.ndarray, px: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Sub-resolution vesicles/mitochondria, denser around the nucleus: (OPL µm, absorbance)."""
    cell_px = np.flatnonzero(labels > 0)
    out_opl = np.zeros(labels.shape, np.float32)
    out_abs = np.zeros(labels.shape, np.float32)
    if cell_px.size == 0:
        return out_opl, out_abs
    n = int(cell_px.size * px * px * rng.uniform(0.1, 0.3))
    pick = cell_px[rng.integers(0, cell_px.size, n)]
    r = rho.ravel()[pick]
    near = own.ravel()[pick]
    keep = rng.random(n) < np.where(near, np.where(r < 1, 0.15, np.exp(-(r - 1) * 1.5)), 0.08)
    pick = pick[keep]
    sigma = 0.25 / px
    area = 2 * np.pi * sigma * sigma
    np.add.at(out_opl.ravel(), pick, rng.uniform(0.008, 0.04, pick.size) * area)
    np.add.at(out_abs.ravel(), pick, rng.exponential(0.01, pick.size) * area)
    blur_opl = np.asarray(cv2.GaussianBlur(out_opl, (0, 0), sigma), np.float32)
    blur_abs = np.asarray(cv2.GaussianBlur(out_abs, (0, 0), sigma), np.float32)
    return blur_opl, blur_abs


def _debris(
    shape: tuple[int, int], px: float, cfg: RenderConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, int]:
    """Debris of 1–10 µm: (OPL µm, absorbance, count); it has no height.

    0–``max_debris`` particles per 640×480 field at 20× (26 370 µm²), scaled by area; each is
    a main blob with two satellites, absorbance 0.02–0.15 and OPL 0.02–0.15 µm at its core.
    """
    field = shape[0] * shape[1] * px * px / REFERENCE_FIELD_UM2
    k = int(rng.poisson(rng.uniform(0, cfg.max_debris) * field))
    centres = rng.random((k, 2)) * np.array([shape[1], shape[0]])
    size = np.exp(rng.uniform(np.log(0.5), np.log(5.0), k)) / px  # radius px
    mu, opl = rng.uniform(0.02, 0.15, k), rng.uniform(0.02, 0.15, k)
    owner = np.repeat(np.arange(k), 2)
    sat = centres[owner] + rng.normal(0, 0.5, (2 * k, 2)) * size[owner, None]
    centres = np.concatenate([centres, sat])
    size = np.concatenate([size, size[owner] * rng.uniform(0.3, 0.7, 2 * k)])
    mu, opl = np.concatenate([mu, mu[owner]]), np.concatenate([opl, opl[owner]])
    mu_map = np.minimum(_blobs(shape, centres, size, mu), 0.3)
    opl_map = np.minimum(_blobs(shape, centres, size, opl), 0.3)
    return opl_map, mu_map, k


def optical_path(
    height: np.ndarray,
    labels: np.ndarray,
    rho: np.ndarray,
    owner: np.ndarray,
    nuclei: np.ndarray,
    px: float,
    cfg: RenderConfig,
    rng: np.random.Generator,
    params: dict[str, Any],
) -> tuple[np.ndarray, np.ndarray]:
    """(OPL µm, absorbance) float32 (H, W) of the scene; ``params`` records what was drawn."""
    n = int(labels.max())
    dn = np.zeros(max(n, int(nuclei[:, 0].max()) if len(nuclei) else 0) + 1, np.float32)
    dn[1:] = rng.uniform(*cfg.dn_cytoplasm, dn.size - 1)
    own = (owner == labels) & (labels > 0)
    nuc = np.where(own, np.clip((1.15 - rho) / 0.3, 0.0, 1.0), 0.0)  # soft nuclear envelope
    dn_map = dn[labels] * (1.0 - nuc * rng.uniform(0.1, 0.25))
    texture = 1.0 + 0.02 * smooth_noise(labels.shape, 0.6 / px, rng)
    opl = dn_map * height * texture
    opl += _nucleoli(nuclei, labels.shape, px, rng, dn)
    g_opl, g_abs = _granules(labels, rho, own, px, rng)
    d_opl, d_abs, k = _debris(labels.shape, px, cfg, rng)
    params.update(n_debris=k)
    return (opl + g_opl + d_opl).astype(np.float32), (g_abs + d_abs).astype(np.float32)


def brightfield(
    opl: np.ndarray,
    absorb: np.ndarray,
    px: float,
    cfg: RenderConfig,
    rng: np.random.Generator,
    params: dict[str, Any],
) -> np.ndarray:
    """Defocused bright-field intensity relative to I0, float32 (H, W)."""
    sign = cfg.defocus_sign if cfg.defocus_sign else rng.choice([-1, 1])
    dz = float(sign * rng.uniform(*cfg.defocus_um))
    na_c = float(rng.uniform(*cfg.coherence_na))
    f = freq_grid(opl.shape, px)
    chi = np.pi * cfg.wavelength_um * dz * f * f / cfg.n_medium
    envelope = np.exp(-((np.pi * na_c / cfg.n_medium * dz * f) ** 2))
    otf = coherent_pupil(f, cfg.na, cfg.wavelength_um) * envelope  # weak-object transfer
    phi = np.fft.rfft2(2 * np.pi * opl / cfg.wavelength_um)
    mu = np.fft.rfft2(absorb)
    spec = otf * (2.0 * np.sin(chi) * phi - 2.0 * np.cos(chi) * mu)
    params.update(defocus_um=dz, coherence_na=na_c)
    out = 1.0 + np.fft.irfft2(spec, s=opl.shape)
    return np.clip(out, 0.02, None).astype(np.float32)


def phase_contrast(
    opl: np.ndarray,
    absorb: np.ndarray,
    px: float,
    cfg: RenderConfig,
    rng: np.random.Generator,
    params: dict[str, Any],
) -> np.ndarray:
    """Positive (dark) Zernike phase contrast, relative intensity float32 (H, W).

    g = (δ − airy) ∗ φ (Yin et al. 2012), where the Zernike ring passes the low spatial
    frequencies unconverted: ``airy`` is the ring's low-pass, a soft disc of radius
    ``f_ring`` in frequency (an Airy-like kernel in space). I = C·(1 − A·tanh(κ g / A)):
    linear for thin lamellae, saturating (at ±A) for nuclei and rounded cells; thick regions
    are dark with a bright halo around them, and broad flat regions shade off to grey.
    """
    f_ring = float(rng.uniform(0.03, 0.08))  # cycles/µm: halo of ~12–35 µm
    kappa = float(rng.uniform(0.8, 1.3))  # per radian
    sat = float(rng.uniform(0.5, 0.7))
    f = freq_grid(opl.shape, px)
    ring = 1.0 / (1.0 + np.exp((f - f_ring) / (0.2 * f_ring)))
    ring /= ring.flat[0]
    otf = objective_otf(f, cfg.na, cfg.wavelength_um)
    phi = np.fft.rfft2(2 * np.pi * opl / cfg.wavelength_um)
    g = np.fft.irfft2(otf * (1.0 - ring) * phi, s=opl.shape)
    mu = np.fft.irfft2(otf * np.fft.rfft2(absorb), s=opl.shape)
    out = (1.0 - sat * np.tanh(kappa * g / sat)) * np.clip(1.0 - 2.0 * mu, 0.02, None)
    params.update(ring_cutoff_per_um=f_ring, phase_gain_per_rad=kappa, phase_saturation=sat)
    return np.clip(out, 0.02, None).astype(np.float32)


def illumination(
    shape: tuple[int, int], cfg: RenderConfig, rng: np.random.Generator, params: dict[str, Any]
) -> np.ndarray:
    """I0 field (mean ≈ 1): vignetting, linear gradient and out-of-focus dust, float32 (H, W)."""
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
    return field.astype(np.float32)


def camera(
    intensity: np.ndarray, cfg: RenderConfig, rng: np.random.Generator, params: dict[str, Any]
) -> np.ndarray:
    """IMX249 model: relative intensity (H, W) → uint8 (H, W) via 12-bit ADC."""
    bg = float(rng.uniform(*cfg.background_fraction))
    prnu = 1.0 + rng.normal(0, rng.uniform(0.2, 1.0) * cfg.prnu, intensity.shape)
    electrons = np.clip(intensity * prnu * bg * FULL_WELL_E, 0, None)
    electrons = rng.poisson(electrons).astype(np.float32)
    electrons += rng.normal(0, READ_NOISE_E, intensity.shape).astype(np.float32)
    electrons = np.clip(electrons, 0, FULL_WELL_E)
    gain = ADC_MAX / FULL_WELL_E * rng.uniform(0.95, 1.0)
    offset = float(rng.uniform(8, 40))
    adu = np.clip(np.round(electrons * gain + offset), 0, ADC_MAX)
    params.update(background_fraction=bg, adc_offset=offset)
    return np.clip(np.round(adu / 16.0), 0, 255).astype(np.uint8)


def render_scene(
    height: np.ndarray,
    labels: np.ndarray,
    rho: np.ndarray,
    owner: np.ndarray,
    nuclei: np.ndarray,
    modality: str,
    px: float,
    crop: tuple[slice, slice],
    cfg: RenderConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Image uint8 of the ``crop`` window of a padded canvas, and the drawn render parameters."""
    params: dict[str, Any] = {}
    opl, absorb = optical_path(height, labels, rho, owner, nuclei, px, cfg, rng, params)
    optics = brightfield if modality == "brightfield" else phase_contrast
    rel = optics(opl, absorb, px, cfg, rng, params)[crop]
    rel = rel * illumination(rel.shape, cfg, rng, params)
    return camera(rel, cfg, rng, params), params
