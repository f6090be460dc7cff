"""The renderer's ranges (celldepth.training.sim.render): one dataclass that the contrast modes, the
illumination and the camera read, kept apart from the renderer so that they can name it."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class RenderConfig:
    """Ranges the renderer draws from (µm, rad, fractions); ``defocus_sign`` +1, -1, 0 = mixed.

    ``na`` None = drawn from the objective class of the pixel size
    (:data:`celldepth.training.sim.render.OBJECTIVES`). ``focus_offset_um``: bound of the focus
    error of
    the in-focus modes (phase, Hoffman, DIC), drawn per frame (drift between frames, ±1 µm over
    minutes); ``focus_tilt_um``: focus change across the frame (tilted dish, drift during
    acquisition).
    """

    wavelength_um: float = 0.55
    n_medium: float = 1.335
    na: float | None = None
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
    focus_offset_um: float = 1.0
    focus_tilt_um: tuple[float, float] = (0.0, 1.0)
    illumination_drift: tuple[float, float] = (0.0, 0.03)
    flicker: tuple[float, float] = (0.0, 0.01)
