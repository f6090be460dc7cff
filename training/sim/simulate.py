"""Synthetic rig: one frame from a scene family, a contrast mode and a camera.

A family (:mod:`celldepth.training.sim.families`) draws the cells on a canvas with a margin around
the
frame (cells cross the frame edge, optics see no wrap-around): true height (µm, substrate
exactly 0), labels and optical path. :mod:`celldepth.training.sim.render` images it (or, with
``image_model="heldout-optics"``, the independently written
:mod:`celldepth.training.sim.heldout_optics`, for test sets only); the result is cropped to the
frame. ``confluence`` is the cell density relative to a confluent monolayer
of the family (HeLa: ≈ 750 µm² per cell, so ``n ≈ confluence · frame area / 750 µm²``, i.e.
10–35 cells for 30–100 % at 640×480 and 0.293 µm/px); the covered area fraction is an
outcome (``params["coverage"]``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from celldepth.training.sim import camera, heldout_optics, render
from celldepth.training.sim.families import FAMILIES, Canvas, Geometry
from celldepth.training.sim.optics import CONTRASTS
from celldepth.training.sim.render_config import RenderConfig

__all__ = [
    "CONTRASTS",
    "FAMILIES",
    "IMAGE_MODELS",
    "MODALITIES",
    "Scene",
    "SceneConfig",
    "simulate_scene",
]

MODALITIES = tuple(CONTRASTS)
IMAGE_MODELS = ("sim", heldout_optics.IMAGE_MODEL)  # the renderer; the held-out model (tests only)


@dataclass
class SceneConfig:
    """What to simulate. Sizes in pixels, lengths in µm; ``confluence`` in [0.05, 1.2].

    ``modality`` is the contrast mode (:data:`MODALITIES`), ``family`` the scene family
    (:data:`FAMILIES`); ``spread_area_um2`` None = the family's own range; ``bit_depth``
    the camera's output depth (8, 12 or 16); ``image_model`` one of :data:`IMAGE_MODELS`
    (``heldout-optics`` images in its own modes, ``heldout_optics.MODES``, and ignores
    ``render`` but for the cells' Δn range).
    """

    height: int = 480
    width: int = 640
    pixel_size_um: float = 0.293
    modality: str = "brightfield"
    confluence: float = 0.7
    spread_area_um2: tuple[float, float] | None = None
    mitotic_fraction: float = 0.04
    margin_um: float = 20.0
    family: str = "hela"
    bit_depth: int = 8
    render: RenderConfig = field(default_factory=RenderConfig)
    image_model: str = "sim"

    def __post_init__(self) -> None:
        if self.modality not in MODALITIES:
            raise ValueError(f"modality: must be one of {MODALITIES}, got {self.modality!r}")
        if self.image_model not in IMAGE_MODELS:
            raise ValueError(f"image_model: one of {IMAGE_MODELS}, got {self.image_model!r}")
        if self.image_model != "sim" and self.modality not in heldout_optics.MODES:
            raise ValueError(
                f"modality: the {self.image_model} model images {heldout_optics.MODES}, "
                f"got {self.modality!r}"
            )
        if self.family not in FAMILIES:
            raise ValueError(f"family: must be one of {tuple(FAMILIES)}, got {self.family!r}")
        if self.bit_depth not in camera.BIT_DEPTHS:
            raise ValueError(f"bit_depth: must be one of {camera.BIT_DEPTHS}, got {self.bit_depth}")
        if not 0.05 <= self.confluence <= 1.2:
            raise ValueError(f"confluence: must be in [0.05, 1.2], got {self.confluence}")
        if self.height < 16 or self.width < 16 or self.pixel_size_um <= 0:
            raise ValueError("height/width must be >= 16 px and pixel_size_um > 0")


@dataclass
class Scene:
    """One simulated frame.

    ``image`` uint8 (H, W) for an 8-bit camera, uint16 for 12 and 16 bit; ``height`` float32
    (H, W) µm (0 on substrate); ``labels`` int32
    (H, W), 0 = substrate, 1..n = every cell visible in the frame (also those cut by its edge);
    ``n_cells`` counts the cells whose centre lies inside the frame (what a biologist counts);
    ``params`` what was drawn (``n_visible`` = number of labels); ``nucleus`` bool (H, W)
    marks nuclei; ``opl`` float32 (H, W) µm the optical path excess that was imaged (cells
    and debris); ``kinds`` the kind of each label 1..n.
    """

    image: np.ndarray
    height: np.ndarray
    labels: np.ndarray
    modality: str
    n_cells: int
    params: dict[str, Any] = field(default_factory=dict)
    nucleus: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))
    family: str = "hela"
    opl: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.float32))
    kinds: list[str] = field(default_factory=list)


def _relabel(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Consecutive labels 1..n (0 kept for substrate), int32; and the old label of each."""
    uniq, inv = np.unique(labels, return_inverse=True)
    if uniq[0] != 0:
        inv = inv + 1
    return inv.reshape(labels.shape).astype(np.int32), uniq[uniq > 0]


def _canvas(cfg: SceneConfig) -> Canvas:
    m = round(cfg.margin_um / cfg.pixel_size_um)
    return Canvas(
        shape=(cfg.height + 2 * m, cfg.width + 2 * m),
        frame=(cfg.height, cfg.width),
        margin=m,
        px=cfg.pixel_size_um,
        confluence=cfg.confluence,
        mitotic_fraction=cfg.mitotic_fraction,
        dn_cytoplasm=cfg.render.dn_cytoplasm,
        spread_area_um2=cfg.spread_area_um2,
    )


def _count_inside(geo: Geometry, canvas: Canvas, crop: tuple[slice, slice]) -> int:
    """Cells whose centre lies inside the frame and that are visible in it."""
    present = np.zeros(len(geo.centres) + 1, bool)
    present[np.unique(geo.labels[crop])] = True
    x0, y0, x1, y1 = canvas.frame_box()
    c = geo.centres.reshape(-1, 2)
    inside = (c[:, 0] >= x0) & (c[:, 0] < x1) & (c[:, 1] >= y0) & (c[:, 1] < y1)
    return int(np.count_nonzero(inside & present[1:]))


def _image(
    cfg: SceneConfig, geo: Geometry, crop: tuple[slice, slice], rng: np.random.Generator
) -> render.Rendered | heldout_optics.Imaged:
    """The frame of ``geo`` through ``cfg.image_model``: the renderer or the held-out model."""
    if cfg.image_model == heldout_optics.IMAGE_MODEL:
        return heldout_optics.render_scene(
            geo.opl, geo.absorb, cfg.modality, cfg.pixel_size_um, crop, rng, cfg.bit_depth
        )
    return render.render_scene(
        geo.opl, geo.absorb, cfg.modality, cfg.pixel_size_um, crop, cfg.render, rng, cfg.bit_depth
    )


def simulate_scene(cfg: SceneConfig, rng: np.random.Generator) -> Scene:
    """Simulate one frame: geometry on a padded canvas, optics and camera, crop to H × W."""
    canvas = _canvas(cfg)
    geo = FAMILIES[cfg.family](canvas, rng)
    m = canvas.margin
    crop = (slice(m, m + cfg.height), slice(m, m + cfg.width))
    out = _image(cfg, geo, crop, rng)
    lab, old = _relabel(geo.labels[crop])
    h = np.ascontiguousarray(geo.height[crop])
    params: dict[str, Any] = {
        "family": cfg.family,
        "confluence": cfg.confluence,
        **geo.params,
        "n_visible": len(old),
        "coverage": float(np.mean(lab > 0)),
        "max_height_um": float(h.max()),
        **out.params,
    }
    return Scene(
        image=out.image,
        height=h,
        labels=lab,
        modality=cfg.modality,
        n_cells=_count_inside(geo, canvas, crop),
        params=params,
        nucleus=np.ascontiguousarray(geo.nucleus[crop]),
        family=cfg.family,
        opl=out.opl,
        kinds=[geo.kinds[i - 1] for i in old],
    )
