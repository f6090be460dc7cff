"""Contrast modes, objectives, focus drift and cameras: each image has its own character."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import cv2
import numpy as np
import pytest

from celldepth.training.sim import camera
from celldepth.training.sim.render import objective
from celldepth.training.sim.render_config import RenderConfig
from celldepth.training.sim.simulate import CONTRASTS, Scene, SceneConfig, simulate_scene

CLEAN = RenderConfig(max_debris=0, max_dust=0)  # no debris: the OPL is the cells'


def _scene(modality: str, seed: int, **kw: Any) -> Scene:
    cfg = SceneConfig(
        family=kw.pop("family", "hela"),
        modality=modality,
        confluence=0.5,
        width=240,
        height=180,
        pixel_size_um=0.293,
        render=kw.pop("render", CLEAN),
        **kw,
    )
    return simulate_scene(cfg, np.random.default_rng(seed))


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a - a.mean(), b - b.mean()
    return float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum()))


def _features(sc: Scene, angle: float = 0.0) -> dict[str, float]:
    """Correlations of the relative image with the OPL, its Laplacian and its derivatives
    along ``angle`` (par) and across it (perp)."""
    img = sc.image.astype(np.float64)
    rel = img / cv2.GaussianBlur(img, (0, 0), 30) - 1.0
    opl = cv2.GaussianBlur(sc.opl.astype(np.float64), (0, 0), 1.0)
    gy, gx = np.gradient(opl)
    return {
        "opl": _corr(rel, opl),
        "lap": _corr(rel, cv2.Laplacian(opl, cv2.CV_64F)),
        "par": _corr(rel, np.cos(angle) * gx + np.sin(angle) * gy),
        "perp": _corr(rel, -np.sin(angle) * gx + np.cos(angle) * gy),
    }


@pytest.mark.parametrize("seed", [0, 1])
def test_hoffman_is_a_relief_along_the_slit(seed: int) -> None:
    sc = _scene("hoffman", seed)
    f = _features(sc, sc.params["slit_angle_rad"])
    assert f["par"] > 0.6, f  # I ≈ I0 (1 + k ∂φ/∂x')
    assert abs(f["perp"]) < 0.3 and abs(f["lap"]) < 0.3, f


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dic_is_antisymmetric_along_the_shear(seed: int) -> None:
    sc = _scene("dic", seed)
    f = _features(sc, sc.params["shear_angle_rad"])
    sign = np.sign(sc.params["bias_rad"])  # the bias decides which side is bright
    assert sign * f["par"] > 0.6, f
    assert abs(f["perp"]) < 0.3 and abs(f["opl"]) < 0.3, f
    assert 0.1 <= sc.params["shear_um"] <= 0.5


@pytest.mark.parametrize("seed", [0, 1])
def test_brightfield_follows_the_laplacian_and_flips_with_focus(seed: int) -> None:
    sc = _scene("brightfield", seed)
    f = _features(sc)
    dz = sc.params["defocus_um"]
    assert -np.sign(dz) * f["lap"] > 0.5, (dz, f)  # I ≈ I0 (1 − Δz/k ∇²φ)
    assert abs(f["par"]) < 0.2 and abs(f["perp"]) < 0.2, f


def test_phase_contrast_darkens_thick_regions() -> None:
    f = _features(_scene("phase", 0))
    assert f["opl"] < -0.3 and abs(f["par"]) < 0.2, f


def test_every_contrast_mode_is_tested_here() -> None:
    assert set(CONTRASTS) == {"brightfield", "phase", "hoffman", "dic"}


@pytest.mark.parametrize(
    ("bits", "dtype", "top"), [(8, np.uint8, 255), (12, np.uint16, 4095), (16, np.uint16, 65535)]
)
def test_bit_depth_sets_dtype_and_range(bits: int, dtype: type, top: int) -> None:
    sc = _scene("phase", 3, bit_depth=bits)
    assert sc.image.dtype == dtype and sc.params["bit_depth"] == bits
    assert int(sc.image.max()) <= top
    bg = np.median(sc.image[sc.labels == 0]) if (sc.labels == 0).any() else np.median(sc.image)
    assert 0.15 * top < bg < 0.85 * top  # background at 20–80 % of full well
    if bits > 8:
        assert int(sc.image.max()) > 255


def test_camera_rejects_unknown_bit_depth() -> None:
    with pytest.raises(ValueError, match="bit_depth"):
        SceneConfig(bit_depth=10)
    with pytest.raises(ValueError, match="bit_depth"):
        camera.camera(np.ones((4, 4)), RenderConfig(), np.random.default_rng(0), {}, 14)


def test_objective_follows_pixel_size() -> None:
    rng = np.random.default_rng(0)
    assert objective(0.6, RenderConfig(), rng)[0] == "10x"
    name, na = objective(0.293, RenderConfig(), rng)
    assert name == "20x" and 0.4 <= na <= 0.5
    name, na = objective(0.15, RenderConfig(), rng)
    assert name == "40x" and 0.55 <= na <= 0.75
    assert objective(0.15, RenderConfig(na=0.45), rng)[1] == 0.45


def test_focus_tilt_changes_the_image_across_the_frame() -> None:
    flat = replace(CLEAN, focus_tilt_um=(0.0, 0.0), defocus_um=(1.0, 1.0), defocus_sign=1)
    tilted = replace(flat, focus_tilt_um=(2.0, 2.0))
    a = _scene("brightfield", 4, render=flat)
    b = _scene("brightfield", 4, render=tilted)
    np.testing.assert_array_equal(a.height, b.height)
    assert a.params["focus_tilt_um"] == 0.0 and b.params["focus_tilt_um"] == 2.0
    assert not np.array_equal(a.image, b.image)


def test_no_nan_and_finite_range_in_every_mode() -> None:
    for i, mode in enumerate(CONTRASTS):
        sc = _scene(mode, 10 + i, family="rounded", render=RenderConfig())
        assert np.isfinite(sc.opl).all()
        spread = np.percentile(sc.image, 99) - np.percentile(sc.image, 1)
        assert spread > 8, mode  # cells and debris visible in every mode
