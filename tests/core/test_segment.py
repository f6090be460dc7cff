"""Tests for celldepth.core.segment: texture segmentation and ellipse geometry."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from celldepth.core import ellipses, segment
from tests.core.scenes import make_scene

PX = 0.293  # µm per pixel of a 20× objective, the scale the scenes are drawn at


def _best_iou(truth: np.ndarray, labels: np.ndarray) -> float:
    hits = np.bincount(labels[truth], minlength=labels.max() + 1)
    hits[0] = 0
    best = labels == int(np.argmax(hits))
    return float((truth & best).sum() / (truth | best).sum())


@pytest.mark.parametrize("dark", [False, True])
def test_finds_each_separate_cell(dark: bool) -> None:
    scene = make_scene((240, 320), n_cells=4, seed=5, radius=(24, 36), gap=20, dark=dark)
    labels = segment.segment_cells(scene.image, pixel_size_um=PX)
    assert labels.dtype == np.int32 and labels.shape == scene.image.shape
    assert labels.max() == len(scene.cells)
    for k in range(1, len(scene.cells) + 1):
        assert _best_iou(scene.labels == k, labels) > 0.6
    areas = np.bincount(labels.ravel())[1:]
    assert (np.diff(areas) <= 0).all()  # largest first


def test_bare_dish_and_flat_image_have_no_cells() -> None:
    rng = np.random.default_rng(2)
    noise = np.clip(rng.normal(130, 4, (200, 240)), 0, 255).astype(np.uint8)
    ramp = np.tile(np.linspace(80, 180, 240), (200, 1)) + rng.normal(0, 3, (200, 240))
    ramp = np.clip(ramp, 0, 255).astype(np.uint8)  # illumination gradient
    for image in (noise, ramp, np.full((64, 64), 7, np.uint8)):
        assert not segment.segment_cells(image, pixel_size_um=PX).any()


def test_touching_cells_are_split() -> None:
    rng = np.random.default_rng(0)
    image = 140 + rng.normal(0, 2, (200, 300)).astype(np.float32)
    blob = np.zeros((200, 300), np.uint8)
    cv2.circle(blob, (100, 100), 50, 1, -1)
    cv2.circle(blob, (195, 100), 45, 1, -1)
    grain = cv2.GaussianBlur(rng.normal(0, 1, (200, 300)).astype(np.float32), (0, 0), 1.5)
    image += 40 * grain * blob
    labels = segment.segment_cells(np.clip(image, 0, 255).astype(np.uint8), pixel_size_um=PX)
    assert labels.max() == 2
    assert labels[100, 90] != labels[100, 205] and labels[100, 90] > 0 and labels[100, 205] > 0


def test_colour_and_16_bit_inputs_agree_with_grey() -> None:
    scene = make_scene((160, 200), n_cells=2, seed=1, radius=(24, 32), gap=20)
    grey = segment.segment_cells(scene.image, pixel_size_um=PX)
    rgb = segment.segment_cells(np.repeat(scene.image[..., None], 3, axis=2), pixel_size_um=PX)
    wide = segment.segment_cells(scene.image.astype(np.uint16) * 257, pixel_size_um=PX)
    np.testing.assert_array_equal(grey, rgb)
    assert (grey > 0).sum() == pytest.approx((wide > 0).sum(), rel=0.02)


def test_noise_sigma_estimates_camera_noise() -> None:
    rng = np.random.default_rng(3)
    smooth = cv2.GaussianBlur(rng.normal(0, 30, (256, 256)).astype(np.float32), (0, 0), 8)
    image = 100 + smooth + rng.normal(0, 2.5, (256, 256)).astype(np.float32)
    assert segment.noise_sigma(image) == pytest.approx(2.5, rel=0.1)


def test_fitted_ellipse_and_its_five_points() -> None:
    labels = np.zeros((200, 260), np.int32)
    mask = np.zeros((200, 260), np.uint8)
    cv2.ellipse(mask, ((130, 100), (120, 60), 30), 1, -1)  # full axes 120×60, 30°
    labels[mask > 0] = 1
    (ell,) = ellipses.cell_ellipses(labels)
    assert (ell.cx, ell.cy) == pytest.approx((130, 100), abs=1.0)
    assert sorted([ell.a, ell.b]) == pytest.approx([30, 60], abs=1.5)
    five = ell.five_points()
    assert five.shape == (5, 2)
    np.testing.assert_allclose(five[0], (ell.cx, ell.cy))
    np.testing.assert_allclose(five[1] + five[2], 2 * five[0])  # symmetric pairs
    np.testing.assert_allclose(np.hypot(*(five[1] - five[0])), ell.a / 2)
    np.testing.assert_allclose(np.hypot(*(five[3] - five[0])), ell.b / 2)
    np.testing.assert_allclose(ell.radius(five[1:, 0], five[1:, 1]), 0.5, atol=1e-5)
    on_rim = five[0] + 2 * (five[1] - five[0])
    assert ell.radius(on_rim[0], on_rim[1]) == pytest.approx(1.0, abs=1e-5)
