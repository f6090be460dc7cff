"""One scene of a synthetic dataset: its drawn configuration, contacts and files.

Scene ``i`` is drawn from ``numpy.random.default_rng([seed, i])`` alone. Settings that list
several values (families, contrast modes, bit depths, contact strategies and models) are
chosen per scene, uniformly; a list of one consumes no randomness. A pixel-size range is
drawn log-uniformly.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, TypeVar

import cv2
import numpy as np

from celldepth.core import dataset
from celldepth.training.sim import contact_plans, contacts_sim, simulate
from celldepth.training.sim.render_config import RenderConfig

T = TypeVar("T")


def choose(values: list[T], rng: np.random.Generator) -> T:
    """One of ``values``: the only one without drawing, else uniformly at random."""
    return values[0] if len(values) == 1 else values[int(rng.integers(len(values)))]


def pixel_size(lo_hi: list[float], rng: np.random.Generator) -> float:
    """µm/px: the value of a one-element list, else log-uniform in [lo, hi]."""
    lo, hi = min(lo_hi), max(lo_hi)
    return float(lo) if lo == hi else float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def scene_config(settings: dict[str, Any], rng: np.random.Generator) -> simulate.SceneConfig:
    """The SceneConfig of one scene: family, contrast, pixel size, bit depth, confluence."""
    family = choose(settings["family"], rng)
    contrast = choose(settings["contrast"], rng)
    px = pixel_size(settings["pixel_size"], rng)
    bits = int(choose(settings["bit_depth"], rng))
    sign = {"mixed": 0, "+": 1, "-": -1}[settings["defocus_sign"]]
    return simulate.SceneConfig(
        height=settings["height"],
        width=settings["width"],
        pixel_size_um=px,
        modality=contrast,
        family=family,
        bit_depth=bits,
        confluence=float(rng.uniform(*settings["confluence"])),
        mitotic_fraction=settings["mitotic_fraction"],
        render=replace(RenderConfig(), defocus_sign=sign),
        image_model=settings.get("image_model", "sim"),  # absent: the renderer
    )


def contacts(
    scene: simulate.Scene,
    cfg: simulate.SceneConfig,
    settings: dict[str, Any],
    rng: np.random.Generator,
) -> tuple[np.ndarray, list[str], str, str]:
    """(points (M, 3), kinds, strategy, model) measured on ``scene``."""
    strategy = choose(settings["contact_strategy"], rng)
    model = choose(settings["contact_model"], rng)
    targets = contact_plans.plan_contacts(
        scene.image,
        scene.labels,
        settings["contacts"],
        strategy,
        rng,
        settings["tip_diameter"],
        cfg.pixel_size_um,
    )
    points, kinds = contacts_sim.simulate_contacts(
        scene.height,
        targets,
        rng,
        cfg.pixel_size_um,
        settings["tip_diameter"],
        settings["z_step"],
        model=model,
    )
    return points, kinds, strategy, model


def _jsonable(v: object) -> object:
    if isinstance(v, float):
        return round(v, 4)
    if isinstance(v, np.generic):
        return _jsonable(v.item())
    return v


def make_sample(job: tuple[str, int, dict[str, Any]]) -> dict[str, Any]:
    """Simulate and write scene ``index``; returns its row for scenes.jsonl."""
    root, index, settings = job
    cv2.setNumThreads(1)
    rng = np.random.default_rng([settings["seed"], index])
    cfg = scene_config(settings, rng)
    scene = simulate.simulate_scene(cfg, rng)
    points, kinds, strategy, model = contacts(scene, cfg, settings, rng)
    name = f"scene_{index:04d}"
    dataset.write_sample(root, name, scene.image, points, kinds, scene.height)
    return {
        "name": name,
        "modality": scene.modality,
        "pixel_size_um": round(cfg.pixel_size_um, 5),
        "contact_strategy": strategy,
        "contact_model": model,
        "n_cells": scene.n_cells,
        "n_contacts": len(kinds),
        "n_substrate": kinds.count("substrate"),
        "max_height_um": round(float(scene.height.max()), 3),
        **{k: _jsonable(v) for k, v in scene.params.items()},
    }
