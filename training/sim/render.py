"""Synthetic rig, part 2: image formation from a family's optical path (``rig-facts.md``).

1. Debris on the substrate (1–10 µm; absorption and a little phase, no height) is added
   to the cells' optical path excess (OPL, µm) and absorbance.
2. A contrast mode of :mod:`celldepth.training.sim.optics` images them on the padded canvas through
   the objective of the pixel size's class (10× ≈ 0.6 µm/px NA 0.25–0.30, 20× ≈ 0.3 NA
   0.40–0.50, 40× ≈ 0.15 NA 0.55–0.75; *typical*). Focus: bright field at its drawn
   defocus, the other modes at a focus error of ±1 µm (drift between frames); across the
   frame the focus changes linearly by 0–1 µm (a tilted dish, drift during acquisition).
3. Illumination (:mod:`celldepth.training.sim.illumination`): vignetting, gradient, dust discs,
   low-frequency drift and row flicker.
4. Camera (:mod:`celldepth.training.sim.camera`): PRNU, shot and read noise, gain, offset, ADC,
   8/12/16-bit output.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from celldepth.training.sim.camera import camera
from celldepth.training.sim.families.optical import blobs
from celldepth.training.sim.illumination import illumination
from celldepth.training.sim.optics import CONTRASTS
from celldepth.training.sim.render_config import RenderConfig

REFERENCE_FIELD_UM2 = 640 * 480 * 0.293**2  # the rig's 20× field


OBJECTIVES = (  # (smallest pixel size µm/px, name, NA range) on such rigs (typical)
    (0.42, "10x", (0.25, 0.30)),
    (0.21, "20x", (0.40, 0.50)),
    (0.0, "40x", (0.55, 0.75)),
)


@dataclass
class Rendered:
    """A rendered frame: ``image`` uint8/uint16 (h, w), ``opl`` float32 (h, w) µm that was
    imaged (cells and debris), ``params`` what was drawn."""

    image: np.ndarray
    opl: np.ndarray
    params: dict[str, Any]


def objective(px: float, cfg: RenderConfig, rng: np.random.Generator) -> tuple[str, float]:
    """(objective name, NA) for a pixel size (µm/px): ``cfg.na`` if set, else drawn."""
    name, lo_hi = next((n, r) for lo, n, r in OBJECTIVES if px >= lo)
    return name, float(cfg.na) if cfg.na is not None else float(rng.uniform(*lo_hi))


def debris(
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
    mu_map = np.minimum(blobs(shape, centres, size, mu), 0.3)
    opl_map = np.minimum(blobs(shape, centres, size, opl), 0.3)
    return opl_map, mu_map, k


def _focus_weights(shape: tuple[int, int], crop: tuple[slice, slice], angle: float) -> np.ndarray:
    """Weight float32 (H, W) of the far focus plane: 0 → 1 across the frame along ``angle``."""
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float32)
    proj = np.float32(np.cos(angle)) * xx + np.float32(np.sin(angle)) * yy
    inner = proj[crop]
    lo, hi = float(inner.min()), float(inner.max())
    return np.clip((proj - lo) / max(hi - lo, 1e-6), 0.0, 1.0)


def form_image(
    opl: np.ndarray,
    absorb: np.ndarray,
    modality: str,
    px: float,
    crop: tuple[slice, slice],
    cfg: RenderConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Relative intensity float32 (h, w) of the frame, focus drift included; its parameters.

    The focus error varies linearly across the frame by ``tilt`` µm: the contrast mode forms
    the image at both ends (dz0 ∓ tilt/2) and the two blend linearly in between.
    """
    mode = CONTRASTS[modality]
    p = mode.draw(cfg, rng)
    p["objective"], p["na"] = objective(px, cfg, rng)
    if modality == "brightfield":
        dz0 = p["defocus_um"]
    else:
        dz0 = float(rng.uniform(-cfg.focus_offset_um, cfg.focus_offset_um))
        p["focus_um"] = dz0
    tilt = float(rng.uniform(*cfg.focus_tilt_um))
    angle = float(rng.uniform(0.0, 2 * np.pi))
    p.update(focus_tilt_um=tilt, focus_tilt_angle_rad=angle)
    near = mode.form(opl, absorb, px, cfg, p, dz0 - tilt / 2)
    if tilt <= 0.0:
        return near[crop], p
    far = mode.form(opl, absorb, px, cfg, p, dz0 + tilt / 2)
    w = _focus_weights(opl.shape, crop, angle)
    return ((1.0 - w) * near + w * far)[crop].astype(np.float32), p


def render_scene(
    opl: np.ndarray,
    absorb: np.ndarray,
    modality: str,
    px: float,
    crop: tuple[slice, slice],
    cfg: RenderConfig,
    rng: np.random.Generator,
    bit_depth: int = 8,
) -> Rendered:
    """Image of the ``crop`` window of a padded canvas and the drawn render parameters.

    ``opl``, ``absorb`` float32 (H, W) canvas (µm, absorbance) of the cells; ``modality`` a
    contrast mode of :data:`celldepth.training.sim.optics.CONTRASTS`; ``bit_depth`` 8, 12 or 16.
    """
    params: dict[str, Any] = {"contrast": modality}
    d_opl, d_abs, k = debris(opl.shape, px, cfg, rng)
    params.update(n_debris=k)
    opl = (opl + d_opl).astype(np.float32)
    absorb = (absorb + d_abs).astype(np.float32)
    rel, p = form_image(opl, absorb, modality, px, crop, cfg, rng)
    params.update(p)
    rel = rel * illumination(rel.shape, cfg, rng, params)
    image = camera(rel, cfg, rng, params, bit_depth)
    return Rendered(image, np.ascontiguousarray(opl[crop]), params)
