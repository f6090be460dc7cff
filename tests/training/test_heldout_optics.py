"""The held-out image model: its physics, its seeding, and that it stays out of training."""

from __future__ import annotations

import copy
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from celldepth.training import recipe
from celldepth.training.eval import testsets
from celldepth.training.sim import config as sim_config
from celldepth.training.sim import heldout_optics
from celldepth.training.sim.heldout_optics.imaging import relative_image
from celldepth.training.sim.heldout_optics.params import Optics, draw_optics
from celldepth.training.sim.simulate import SceneConfig, simulate_scene
from celldepth.training.sim.stage import simulate

PX = 0.293
N = 96


def _bump(opl_um: float = 0.02, sigma_um: float = 2.0) -> np.ndarray:
    """A smooth pure-phase cell: Gaussian OPL (µm) float32 (N, N) in the middle."""
    yy, xx = np.mgrid[:N, :N]
    r2 = ((xx - N / 2) ** 2 + (yy - N / 2) ** 2) * PX * PX
    return (opl_um * np.exp(-r2 / (2 * sigma_um**2))).astype(np.float32)


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(a.ravel(), b.ravel())[0, 1])


ZERO = np.zeros((N, N), np.float32)


@pytest.mark.parametrize("seed", range(6))
def test_an_empty_field_is_flat_in_every_mode(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for mode in heldout_optics.MODES:
        optics, _ = draw_optics(mode, PX, rng)  # defocus, aberration, partial coherence
        rel = relative_image(ZERO, ZERO, PX, optics)
        assert rel.shape == (N, N) and rel.dtype == np.float32
        assert np.abs(rel - 1.0).max() < 1e-4, (mode, optics)


def test_a_phase_object_is_invisible_in_focus_but_seen_in_phase_contrast_and_dic() -> None:
    obj = _bump()
    coherent = relative_image(obj, ZERO, PX, Optics("brightfield"))
    phase = relative_image(obj, ZERO, PX, Optics("phase"))
    dic = relative_image(obj, ZERO, PX, Optics("dic", condenser_ratio=0.5))
    assert coherent.std() < 1e-4  # |t|² = 1 where the pupil passes the whole spectrum
    assert phase.std() > 0.02 and dic.std() > 0.002
    assert phase[N // 2, N // 2] < 0.8  # positive phase contrast: the cell is dark
    absorbing = relative_image(ZERO, 20 * obj, PX, Optics("brightfield"))  # A = 0.4 at the top
    assert absorbing[N // 2, N // 2] == pytest.approx(np.exp(-0.4), abs=0.01)  # |t|² = e^−A


def test_defocus_shows_a_phase_object_with_a_sign_that_flips_across_focus() -> None:
    obj = _bump(sigma_um=0.8)  # a nucleolus-sized phase object
    above = relative_image(obj, ZERO, PX, Optics("brightfield", defocus_um=1.0)) - 1.0
    below = relative_image(obj, ZERO, PX, Optics("brightfield", defocus_um=-1.0)) - 1.0
    assert above.std() > 1e-3
    assert _corr(above, below) < -0.9


def test_dic_contrast_flips_with_the_shear_direction() -> None:
    obj = _bump()
    o = Optics("dic", condenser_ratio=0.4, shear_um=0.4, shear_angle_rad=0.3)
    a = relative_image(obj, ZERO, PX, o) - 1.0
    b = relative_image(obj, ZERO, PX, replace(o, shear_angle_rad=0.3 + np.pi)) - 1.0
    assert a.std() > 1e-3 and _corr(a, b) < -0.95
    # a relief along the shear: the image follows the OPL's derivative along it
    gy, gx = np.gradient(obj.astype(np.float64))
    along = np.cos(0.3) * gx + np.sin(0.3) * gy
    assert abs(_corr(a, along)) > 0.8


def _scene(seed: int, mode: str) -> tuple[np.ndarray, dict]:
    cfg = SceneConfig(
        width=96, height=80, modality=mode, confluence=0.6, image_model=heldout_optics.IMAGE_MODEL
    )
    scene = simulate_scene(cfg, np.random.default_rng(seed))
    return scene.image, scene.params


def test_a_seed_reproduces_a_scene_and_seeds_differ() -> None:
    for mode in heldout_optics.MODES:
        img, params = _scene(3, mode)
        again, params2 = _scene(3, mode)
        other, params3 = _scene(4, mode)
        assert np.array_equal(img, again) and params == params2
        assert not np.array_equal(img, other) and params != params3
        assert params["image_model"] == heldout_optics.IMAGE_MODEL and params["contrast"] == mode
        assert img.dtype == np.uint8 and img.shape == (80, 96)


def test_the_held_out_model_images_its_own_modes_only() -> None:
    with pytest.raises(ValueError, match="images"):
        SceneConfig(modality="hoffman", image_model=heldout_optics.IMAGE_MODEL)
    cfg = sim_config.SimConfig(count=1, seed=0, image_model="heldout-optics", contrast=["mixed"])
    assert sim_config.settings(cfg)["contrast"] == list(heldout_optics.MODES)
    with pytest.raises(ValueError, match="--contrast"):
        sim_config.settings(replace(cfg, contrast=["hoffman"]))


def test_the_default_records_nothing_new() -> None:
    """A data set of the renderer is what it was before the choice existed (content hashes)."""
    cfg = sim_config.SimConfig(count=1, seed=0)
    assert "image_model" not in sim_config.settings(cfg)
    assert "image_model" not in sim_config.config_record(cfg)
    assert sim_config.image_model_meta(sim_config.settings(cfg)) == {}
    assert sim_config.generator_version() == testsets.GENERATOR_VERSION


def test_a_held_out_data_set_records_its_image_model(tmp_path: Path) -> None:
    spec = next(s for s in testsets.standard() if s.base == heldout_optics.IMAGE_MODEL)
    cfg = sim_config.SimConfig(
        count=2, seed=spec.seed, width=96, height=80, contacts=20, image_model="heldout-optics"
    )
    simulate(cfg, tmp_path / "d", workers=1)
    meta = json.loads((tmp_path / "d" / "dataset.json").read_text())
    assert meta["generator"] == spec.generator() != testsets.GENERATOR_VERSION
    assert meta["image_model"] == meta["simulate_config"]["image_model"] == "heldout-optics"
    assert "--image-model heldout-optics" in meta["command"]
    rows = (tmp_path / "d" / "scenes.jsonl").read_text().splitlines()
    assert all(json.loads(r)["image_model"] == "heldout-optics" for r in rows)


def test_the_test_set_has_its_own_name_and_seed() -> None:
    specs = testsets.standard()
    spec = next(s for s in specs if s.base == "heldout-optics")
    others = [s for s in specs if s is not spec]
    assert spec.name() == f"heldout-optics-{testsets.generator_tag(spec.generator())}"
    assert spec.name() not in {s.name() for s in others}
    assert spec.seed not in {s.seed for s in others}
    assert spec.generator() == f"{testsets.GENERATOR_VERSION} + {heldout_optics.VERSION}"
    args = spec.simulate_args("out")
    assert args[args.index("--image-model") + 1] == heldout_optics.IMAGE_MODEL
    assert testsets.by_name(specs, ["heldout-optics"]) == [spec]


def test_the_recipe_refuses_a_part_imaged_by_the_held_out_model() -> None:
    shipped = yaml.safe_load(recipe.RECIPE.read_text(encoding="utf-8"))
    recipe.check_held_out(copy.deepcopy(shipped))  # the shipped recipe passes
    bad = copy.deepcopy(shipped)
    bad["parts"][0]["flags"]["image_model"] = heldout_optics.IMAGE_MODEL
    with pytest.raises(ValueError, match="image_model"):
        recipe.check_held_out(bad)
    shared = copy.deepcopy(shipped)
    shared["simulate"]["image_model"] = "heldout-optics"
    with pytest.raises(ValueError, match=rf"parts\[{shipped['parts'][0]['name']}\]"):
        recipe.check_held_out(shared)
    explicit = copy.deepcopy(shipped)
    explicit["parts"][0]["flags"]["image_model"] = "sim"
    recipe.check_held_out(explicit)  # the default, spelled out, is allowed
