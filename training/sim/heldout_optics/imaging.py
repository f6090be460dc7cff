"""One frame of the held-out image model: specimen → Abbe image → Köhler field → camera."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from celldepth.training.sim.heldout_optics import kohler, params, scmos, specimen
from celldepth.training.sim.heldout_optics.abbe import intensity
from celldepth.training.sim.heldout_optics.kohler import kohler_field
from celldepth.training.sim.heldout_optics.params import IMAGE_MODEL, Optics, draw_optics
from celldepth.training.sim.heldout_optics.scmos import expose
from celldepth.training.sim.heldout_optics.specimen import particles, transmission


@dataclass
class Imaged:
    """A frame: ``image`` uint8/uint16 (h, w), ``opl`` float32 (h, w) µm that was imaged
    (cells and particles), ``params`` what was drawn (JSON-ready)."""

    image: np.ndarray
    opl: np.ndarray
    params: dict[str, Any]


def ranges() -> dict[str, Any]:
    """Every range the model draws from, JSON-ready (for a data set's dataset.json)."""
    return {
        "version": params.VERSION,
        "optics": {k: list(v) for k, v in params.RANGES.items()},
        "objective_na": {name: list(na) for _, name, na in params.OBJECTIVE_NA},
        "source_points": params.SOURCE_POINTS,
        "particles": {
            "per_20x_field": [0, specimen.MAX_PARTICLES],
            "sigma_um": list(specimen.PARTICLE_SIGMA_UM),
            "absorbance": list(specimen.PARTICLE_ABSORBANCE),
            "opl_um": list(specimen.PARTICLE_OPL_UM),
        },
        "kohler": {"falloff": list(kohler.FALLOFF), "nonuniformity": list(kohler.NONUNIFORMITY)},
        "sensors": {str(bits): asdict(s) for bits, s in scmos.SENSORS.items()},
        "exposure": {
            "background": list(scmos.BACKGROUND),
            "prnu": list(scmos.PRNU),
            "dark_e": list(scmos.DARK_E),
            "hot_fraction": list(scmos.HOT_FRACTION),
        },
    }


def relative_image(opl: np.ndarray, absorb: np.ndarray, px: float, optics: Optics) -> np.ndarray:
    """Relative intensity float32 (H, W) of OPL (µm) and absorbance (H, W): 1 on an empty
    field, before illumination and camera."""
    return intensity(transmission(opl, absorb, optics.wavelength_um), px, optics)


def render_scene(
    opl: np.ndarray,
    absorb: np.ndarray,
    mode: str,
    px: float,
    crop: tuple[slice, slice],
    rng: np.random.Generator,
    bit_depth: int = 8,
) -> Imaged:
    """The ``crop`` window of a padded canvas imaged in ``mode`` (:data:`..params.MODES`).

    ``opl``, ``absorb`` float32 (H, W) of the cells on the canvas (µm, absorbance), ``px``
    µm/px, ``bit_depth`` 8, 12 or 16; every setting drawn from ``rng``.
    """
    params: dict[str, Any] = {"image_model": IMAGE_MODEL, "contrast": mode}
    p_opl, p_abs, count = particles(opl.shape, px, rng)
    opl = (opl + p_opl).astype(np.float32)
    absorb = (absorb + p_abs).astype(np.float32)
    optics, objective = draw_optics(mode, px, rng)
    params.update(objective=objective, n_particles=count, **optics.to_params())
    rel = relative_image(opl, absorb, px, optics)[crop]
    rel = rel * kohler_field(rel.shape, rng, params)
    image = expose(rel, bit_depth, rng, params)
    return Imaged(image, np.ascontiguousarray(opl[crop]), params)
