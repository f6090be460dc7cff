"""The held-out model's names, its microscope settings (:class:`Optics`) and their ranges.

Lengths in µm, angles in rad, ratios of the objective's NA. :func:`draw_optics` draws one
scene's settings from :data:`RANGES` (see the package docstring for the sources). Any change
to the model's images for the same scene and seed needs a new :data:`VERSION` (it names the
test sets made with it: a frozen set is never remade under its old name).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

IMAGE_MODEL = "heldout-optics"  # the SimConfig.image_model value that selects this model
VERSION = "heldout-optics 1"  # joins the simulator's version in a data set's generator string
MODES = ("brightfield", "phase", "dic")  # this model's contrast modes

OBJECTIVE_NA = (  # (smallest pixel size µm/px, name, NA range): typical catalogue objectives
    (0.42, "10x", (0.25, 0.32)),
    (0.21, "20x", (0.35, 0.50)),
    (0.0, "40x", (0.55, 0.75)),
)

RANGES: dict[str, tuple[float, float]] = {
    "wavelength_um": (0.45, 0.65),
    "n_medium": (1.333, 1.337),
    "spherical_waves": (-0.25, 0.25),
    "bf_condenser_ratio": (0.1, 0.5),  # the aperture diaphragm closed down for unstained cells
    "bf_defocus_um": (0.5, 2.0),  # |Δz|, either sign (cells are nearly invisible closer)
    "focus_error_um": (-0.7, 0.7),  # phase contrast and DIC
    "ring_radius_ratio": (0.3, 0.6),
    "ring_width_ratio": (0.08, 0.2),
    "ring_amplitude": (0.2, 0.5),
    "ring_phase_rad": (-np.pi / 2 - 0.2, -np.pi / 2 + 0.2),
    "dic_condenser_ratio": (0.3, 0.9),
    "shear_resolution_ratio": (0.3, 0.9),  # shear s over the resolution λ/(2·NA)
    "bias_rad": (0.1, 0.7),
}
SOURCE_POINTS = 12


@dataclass(frozen=True)
class Optics:
    """One scene's microscope: ``mode`` (:data:`MODES`), vacuum wavelength and medium index,
    objective NA, condenser ratio σ = NA_c/NA (0: one on-axis point, coherent), defocus
    (µm, the exit field propagated by it), spherical aberration (waves, Zernike coefficient),
    phase ring (radius and width as ratios of NA, amplitude transmission, phase rad), DIC
    shear (µm), shear direction (rad) and bias β (rad), the source pattern's rotation (rad)
    and number of source points."""

    mode: str
    wavelength_um: float = 0.55
    n_medium: float = 1.335
    na: float = 0.45
    condenser_ratio: float = 0.0
    defocus_um: float = 0.0
    spherical_waves: float = 0.0
    ring_radius_ratio: float = 0.45
    ring_width_ratio: float = 0.12
    ring_amplitude: float = 0.3
    ring_phase_rad: float = -np.pi / 2
    shear_um: float = 0.3
    shear_angle_rad: float = 0.0
    bias_rad: float = 0.4
    source_rotation_rad: float = 0.0
    source_points: int = SOURCE_POINTS

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode: must be one of {MODES}, got {self.mode!r}")
        if not 0.0 < self.na < self.n_medium or not 0.0 <= self.condenser_ratio < 1.0:
            raise ValueError("na must be in (0, n_medium), condenser_ratio in [0, 1)")

    def to_params(self) -> dict[str, Any]:
        """JSON-ready record of what applies to the mode (no phase ring outside phase, …)."""
        skip = {"mode"}
        if self.mode != "phase":
            skip |= {k for k in asdict(self) if k.startswith("ring_")}
        else:
            skip.add("condenser_ratio")  # the annulus is the ring's
        if self.mode != "dic":
            skip |= {"shear_um", "shear_angle_rad", "bias_rad"}
        return {k: v for k, v in asdict(self).items() if k not in skip}


def objective(px: float, rng: np.random.Generator) -> tuple[str, float]:
    """(objective name, NA drawn from its range) for a pixel size ``px`` (µm/px)."""
    name, lo_hi = next((n, r) for lo, n, r in OBJECTIVE_NA if px >= lo)
    return name, float(rng.uniform(*lo_hi))


def _u(rng: np.random.Generator, key: str) -> float:
    return float(rng.uniform(*RANGES[key]))


def draw_optics(mode: str, px: float, rng: np.random.Generator) -> tuple[Optics, str]:
    """One scene's :class:`Optics` for contrast ``mode`` at ``px`` µm/px, and the objective's
    name; every value from :data:`RANGES`."""
    if mode not in MODES:
        raise ValueError(f"mode: must be one of {MODES}, got {mode!r}")
    name, na = objective(px, rng)
    common: dict[str, Any] = {
        "mode": mode,
        "wavelength_um": _u(rng, "wavelength_um"),
        "n_medium": _u(rng, "n_medium"),
        "na": na,
        "spherical_waves": _u(rng, "spherical_waves"),
        "source_rotation_rad": float(rng.uniform(0.0, 2 * np.pi)),
    }
    extra: dict[str, Any]
    if mode == "brightfield":
        sign = 1.0 if rng.random() < 0.5 else -1.0
        extra = {
            "condenser_ratio": _u(rng, "bf_condenser_ratio"),
            "defocus_um": sign * _u(rng, "bf_defocus_um"),
        }
    elif mode == "phase":
        extra = {
            "defocus_um": _u(rng, "focus_error_um"),
            "ring_radius_ratio": _u(rng, "ring_radius_ratio"),
            "ring_width_ratio": _u(rng, "ring_width_ratio"),
            "ring_amplitude": _u(rng, "ring_amplitude"),
            "ring_phase_rad": _u(rng, "ring_phase_rad"),
        }
    else:
        extra = {
            "defocus_um": _u(rng, "focus_error_um"),
            "condenser_ratio": _u(rng, "dic_condenser_ratio"),
            "shear_um": _u(rng, "shear_resolution_ratio") * common["wavelength_um"] / (2 * na),
            "shear_angle_rad": float(rng.uniform(0.0, 2 * np.pi)),
            "bias_rad": _u(rng, "bias_rad"),
        }
    return Optics(**common, **extra), name
