"""Camera models: PRNU, Poisson shot noise, read noise, gain, offset, ADC clip, bit depth.

The rig's camera (``rig-facts.md``) is a Sony IMX249 (Basler acA1920-40u): 12-bit ADC,
full well ≈ 32 ke⁻, read noise ≈ 7 e⁻ (EMVA data), background at 40–80 % of full well.
Three output depths, each with its own (typical) sensor ranges:

- 8 bit: a 12-bit ADC read out as 8 bit (12 → 8 bit, the rig's default), full well
  10–32 ke⁻, read noise 5–12 e⁻ (IMX249 and cheaper CMOS cameras): uint8;
- 12 bit: the IMX249 in Mono12, full well 28–34 ke⁻, read noise 6–8 e⁻: uint16 0..4095;
- 16 bit: an sCMOS-like camera, full well 30–45 ke⁻, read noise 1–3 e⁻, offset 100–400 ADU:
  uint16 0..65535.

Exposure keeps the background at 40–80 % of full well, lowered (to no less than 20 %) where
the brightest 0.5 % of the frame would saturate (auto-exposure), as relief contrasts need.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from celldepth.training.sim.render_config import RenderConfig

FULL_WELL_E = 32000.0
READ_NOISE_E = 7.0
ADC_MAX = 4095


@dataclass(frozen=True)
class CameraModel:
    """Ranges of one camera class: ADC bits, output bits, full well and read noise (e⁻),
    offset (ADU of the ADC)."""

    adc_bits: int
    out_bits: int
    full_well_e: tuple[float, float]
    read_noise_e: tuple[float, float]
    offset_adu: tuple[float, float]


CAMERAS: dict[int, CameraModel] = {
    8: CameraModel(12, 8, (10000.0, 32000.0), (5.0, 12.0), (8.0, 40.0)),
    12: CameraModel(12, 12, (28000.0, 34000.0), (6.0, 8.0), (8.0, 40.0)),
    16: CameraModel(16, 16, (30000.0, 45000.0), (1.0, 3.0), (100.0, 400.0)),
}
BIT_DEPTHS = tuple(CAMERAS)


def _exposure(intensity: np.ndarray, lo_hi: tuple[float, float], rng: np.random.Generator) -> float:
    """Background level as a fraction of full well: U(lo, hi), capped by auto-exposure."""
    bg = float(rng.uniform(*lo_hi))
    top = float(np.percentile(intensity[::4, ::4], 99.5))
    return max(min(bg, 0.95 / max(top, 1e-6)), 0.2)


def camera(
    intensity: np.ndarray,
    cfg: RenderConfig,
    rng: np.random.Generator,
    params: dict[str, Any],
    bit_depth: int = 8,
) -> np.ndarray:
    """Relative intensity float (H, W) → image (H, W): uint8 for 8 bit, else uint16."""
    if bit_depth not in CAMERAS:
        raise ValueError(f"bit_depth: must be one of {BIT_DEPTHS}, got {bit_depth}")
    cam = CAMERAS[bit_depth]
    full_well = float(rng.uniform(*cam.full_well_e))
    read = float(rng.uniform(*cam.read_noise_e))
    bg = _exposure(intensity, cfg.background_fraction, rng)
    prnu = 1.0 + rng.normal(0, rng.uniform(0.2, 1.0) * cfg.prnu, intensity.shape)
    electrons = np.clip(intensity * prnu * bg * full_well, 0, None)
    electrons = rng.poisson(electrons).astype(np.float32)
    electrons += rng.normal(0, read, intensity.shape).astype(np.float32)
    electrons = np.clip(electrons, 0, full_well)
    adc_max = 2**cam.adc_bits - 1
    gain = adc_max / full_well * rng.uniform(0.95, 1.0)
    offset = float(rng.uniform(*cam.offset_adu))
    adu = np.clip(np.round(electrons * gain + offset), 0, adc_max)
    params.update(
        bit_depth=bit_depth,
        full_well_e=full_well,
        read_noise_e=read,
        background_fraction=bg,
        adc_offset=offset,
    )
    if cam.out_bits == 8:
        scale = 2 ** (cam.adc_bits - 8)
        return np.clip(np.round(adu / scale), 0, 255).astype(np.uint8)
    return adu.astype(np.uint16)
