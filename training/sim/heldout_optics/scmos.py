"""The held-out model's camera: a CMOS / sCMOS sensor after EMVA 1288 (release 4.0).

Electrons = Poisson(signal · PRNU + dark) + hot-pixel signal + read noise (per pixel: the
sCMOS read-noise map of Huang et al., Nat. Methods 10, 2013, a log-normal spread of 25 %
about the drawn median); clipped at full well, converted with the system gain, plus an
offset and a per-column offset (column fixed-pattern noise), quantized by the ADC, then
passed through a gamma look-up table into the output's bit depth. Exposure puts the
background at 30–70 % of full well, lowered (not below 15 %) where the brightest 0.1 % of the
frame would pass 90 %.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Sensor:
    """Ranges of one camera class: ADC and output bits, full well and median read noise (e⁻),
    offset (ADC ADU), column offset spread (e⁻ rms), look-up-table gamma."""

    adc_bits: int
    out_bits: int
    full_well_e: tuple[float, float]
    read_noise_e: tuple[float, float]
    offset_adu: tuple[float, float]
    column_offset_e: tuple[float, float]
    lut_gamma: tuple[float, float]


SENSORS: dict[int, Sensor] = {  # typical industrial CMOS (8, 12 bit) and sCMOS (16 bit)
    8: Sensor(12, 8, (8000.0, 20000.0), (3.0, 10.0), (16.0, 64.0), (0.5, 3.0), (0.6, 1.0)),
    12: Sensor(12, 12, (15000.0, 30000.0), (2.0, 6.0), (16.0, 64.0), (0.5, 2.0), (0.97, 1.03)),
    16: Sensor(16, 16, (25000.0, 50000.0), (0.9, 2.5), (90.0, 500.0), (0.2, 1.5), (0.97, 1.03)),
}
BACKGROUND = (0.3, 0.7)  # of full well
PRNU = (0.002, 0.01)  # rms gain non-uniformity
DARK_E = (0.0, 5.0)  # mean dark signal per exposure
HOT_FRACTION = (0.0, 5e-4)  # share of hot pixels; their signal exponential, mean 5–50 % of well


def _exposure(rel: np.ndarray, rng: np.random.Generator) -> float:
    """Background level as a fraction of full well (module docstring)."""
    level = float(rng.uniform(*BACKGROUND))
    top = float(np.percentile(rel[::3, ::3], 99.9))
    return max(min(level, 0.9 / max(top, 1e-6)), 0.15)


def _electrons(
    rel: np.ndarray, full_well: float, read: float, rng: np.random.Generator, p: dict[str, Any]
) -> np.ndarray:
    """Electrons float32 (H, W) of relative irradiance ``rel`` (H, W), clipped at full well."""
    level = _exposure(rel, rng) * full_well
    prnu = 1.0 + rng.normal(0.0, rng.uniform(*PRNU), rel.shape)
    dark = float(rng.uniform(*DARK_E))
    e = rng.poisson(np.clip(rel * prnu * level + dark, 0.0, None)).astype(np.float32)
    hot = rng.random(rel.shape) < rng.uniform(*HOT_FRACTION)
    n_hot = int(hot.sum())
    e[hot] += rng.exponential(rng.uniform(0.05, 0.5) * full_well, n_hot).astype(np.float32)
    sigma = read * np.exp(rng.normal(0.0, 0.25, rel.shape))
    e += (rng.standard_normal(rel.shape) * sigma).astype(np.float32)
    p.update(background_fraction=level / full_well, dark_e=dark, hot_pixels=n_hot)
    return np.clip(e, 0.0, full_well)


def expose(
    rel: np.ndarray, bit_depth: int, rng: np.random.Generator, params: dict[str, Any]
) -> np.ndarray:
    """Relative irradiance float (H, W) → image (H, W): uint8 for 8 bit, else uint16 (12 bit:
    0..4095); ``params`` records what was drawn."""
    if bit_depth not in SENSORS:
        raise ValueError(f"bit_depth: must be one of {tuple(SENSORS)}, got {bit_depth}")
    s = SENSORS[bit_depth]
    full_well = float(rng.uniform(*s.full_well_e))
    read = float(rng.uniform(*s.read_noise_e))
    e = _electrons(rel, full_well, read, rng, params)
    adc_max = 2**s.adc_bits - 1
    gain = adc_max / full_well * float(rng.uniform(0.85, 0.98))  # ADU/e⁻: headroom to clip
    offset = float(rng.uniform(*s.offset_adu))
    col_e = float(rng.uniform(*s.column_offset_e))
    columns = rng.normal(0.0, col_e * gain, rel.shape[1]).astype(np.float32)
    adu = np.clip(np.round(e * gain + offset + columns[None, :]), 0, adc_max)
    gamma = float(rng.uniform(*s.lut_gamma))
    out_max = 2**s.out_bits - 1
    out = np.round(out_max * (adu / adc_max) ** gamma)
    params.update(
        bit_depth=bit_depth,
        full_well_e=full_well,
        read_noise_e=read,
        adc_offset=offset,
        column_offset_e=col_e,
        lut_gamma=gamma,
    )
    return out.astype(np.uint8 if s.out_bits == 8 else np.uint16)
