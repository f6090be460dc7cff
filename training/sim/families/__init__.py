"""Scene families: name → factory ``build(canvas, rng) -> Geometry``.

Each family is an independently designed model of one kind of culture (layout, outlines,
nucleus placement, height and refractive-index model); see each module's docstring for its
sources and ranges. :mod:`celldepth.training.sim.families.base` defines the interface.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from celldepth.training.sim.families import epithelial, fibroblast, hela, neuron, rounded
from celldepth.training.sim.families.base import Canvas, Geometry

Family = Callable[[Canvas, np.random.Generator], Geometry]

FAMILIES: dict[str, Family] = {
    "hela": hela.build,
    "fibroblast": fibroblast.build,
    "epithelial": epithelial.build,
    "neuron": neuron.build,
    "rounded": rounded.build,
}

__all__ = ["FAMILIES", "Canvas", "Family", "Geometry"]
