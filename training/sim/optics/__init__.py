"""Contrast modes of the synthetic rig: name → (draw, form).

``draw(cfg, rng) -> dict`` draws a scene's parameters (JSON-ready); ``form(opl, absorb, px,
cfg, params, dz) -> relative intensity`` images the optical path excess (µm, float32 (H, W))
and absorbance at focus error ``dz`` µm (for bright field: the signed defocus). ``params``
also holds ``na``, the objective's numerical aperture. The renderer calls ``form`` at two
focus values and blends them to model focus drift across the frame.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from celldepth.training.sim.optics import brightfield, dic, hoffman, phase
from celldepth.training.sim.render_config import RenderConfig


class ContrastMode(NamedTuple):
    """A contrast mode's two functions (see the module docstring)."""

    draw: Callable[[RenderConfig, np.random.Generator], dict[str, Any]]
    form: Callable[..., np.ndarray]


CONTRASTS: dict[str, ContrastMode] = {
    "brightfield": ContrastMode(brightfield.draw, brightfield.form),
    "phase": ContrastMode(phase.draw, phase.form),
    "hoffman": ContrastMode(hoffman.draw, hoffman.form),
    "dic": ContrastMode(dic.draw, dic.form),
}
