"""Image normalization, network inputs, padding and cropping."""

from __future__ import annotations

import numpy as np
import pytest

from celldepth.core.errors import InvalidInput
from celldepth.core.preprocess import (
    CLIP_SIGMA,
    INPUT_NAMES,
    PAD_MULTIPLE,
    crop,
    network_inputs,
    normalize_image,
    pad_inputs,
    to_gray,
)


def _texture(shape: tuple[int, int] = (96, 128), seed: int = 0) -> np.ndarray:
    """A bright-field-like image in [0, 1]: background 0.5 with blobs and noise."""
    rng = np.random.default_rng(seed)
    ys, xs = np.mgrid[0 : shape[0], 0 : shape[1]]
    img = np.full(shape, 0.5)
    for _ in range(6):
        cx, cy, r = rng.uniform(0, shape[1]), rng.uniform(0, shape[0]), rng.uniform(5, 15)
        img += rng.uniform(-0.08, 0.08) * np.exp(-((xs - cx) ** 2 + (ys - cy) ** 2) / (2 * r * r))
    return np.clip(img + rng.normal(0, 0.01, shape), 0, 1)


# --- to_gray ---------------------------------------------------------------------------


def test_to_gray_scales_integer_types() -> None:
    np.testing.assert_allclose(to_gray(np.array([[0, 255]], np.uint8)), [[0.0, 1.0]])
    np.testing.assert_allclose(to_gray(np.array([[0, 65535]], np.uint16)), [[0.0, 1.0]])
    assert to_gray(np.zeros((2, 3), np.uint8)).dtype == np.float32


def test_to_gray_colour_uses_bt601_and_ignores_alpha() -> None:
    rgb = np.array([[[255, 0, 0], [0, 255, 0], [0, 0, 255]]], np.uint8)
    np.testing.assert_allclose(to_gray(rgb), [[0.299, 0.587, 0.114]], atol=1e-6)
    rgba = np.concatenate([rgb, np.zeros((1, 3, 1), np.uint8)], axis=2)
    np.testing.assert_allclose(to_gray(rgba), to_gray(rgb))
    np.testing.assert_allclose(to_gray(rgb[..., :1]), [[1.0, 0.0, 0.0]])


def test_to_gray_floats_kept_in_unit_range_else_min_max_and_nan_filled() -> None:
    np.testing.assert_allclose(to_gray(np.array([[0.2, 0.4]])), [[0.2, 0.4]])
    np.testing.assert_allclose(to_gray(np.array([[10.0, 20.0, 30.0]])), [[0.0, 0.5, 1.0]])
    out = to_gray(np.array([[0.0, np.nan, 1.0, 0.5]]))
    np.testing.assert_allclose(out, [[0.0, 0.5, 1.0, 0.5]])


@pytest.mark.parametrize(
    ("image", "reason"),
    [
        (np.zeros((2, 3, 2)), "expected (H, W) grey or (H, W, 3|4) colour, got shape (2, 3, 2)"),
        (np.zeros((4,)), "expected (H, W) grey or (H, W, 3|4) colour, got shape (4,)"),
        (np.zeros((0, 3)), "empty image of shape (0, 3)"),
        (np.zeros((2, 2), np.complex64), "unsupported pixel type complex64"),
    ],
)
def test_to_gray_rejects_bad_images(image: np.ndarray, reason: str) -> None:
    with pytest.raises(InvalidInput) as info:
        to_gray(image)
    assert [(e.field, e.reason) for e in info.value.errors] == [("image", reason)]


# --- normalize_image -------------------------------------------------------------------


def test_normalize_is_robust_standard_score() -> None:
    out = normalize_image((_texture() * 255).astype(np.uint8))
    assert out.dtype == np.float32 and out.shape == (96, 128)
    assert abs(float(np.median(out))) < 0.05
    assert float(np.median(np.abs(out))) == pytest.approx(1 / 1.4826, rel=0.1)
    assert np.abs(out).max() <= CLIP_SIGMA


def test_normalize_is_invariant_to_bit_depth_exposure_and_colour() -> None:
    tex = _texture()
    ref = normalize_image((tex * 255).astype(np.uint8))
    as16 = normalize_image((tex * 255).astype(np.uint8).astype(np.uint16) * 16)  # 12-bit
    dim = normalize_image((tex * 0.3 * 255).round().astype(np.uint8))
    rgb = normalize_image(np.repeat((tex * 255).astype(np.uint8)[..., None], 3, axis=2))
    np.testing.assert_allclose(as16, ref, atol=1e-4)
    np.testing.assert_allclose(rgb, ref, atol=1e-3)
    assert np.corrcoef(dim.ravel(), ref.ravel())[0, 1] > 0.95


def test_normalize_removes_vignetting_and_gradient() -> None:
    tex = _texture((120, 160), seed=1)
    ys, xs = np.mgrid[0:120, 0:160]
    r2 = ((xs - 80) ** 2 + (ys - 60) ** 2) / (80**2 + 60**2)
    shaded = tex * (1 - 0.2 * r2) * (1 + 0.05 * (xs / 160 - 0.5))
    flat, vign = normalize_image(tex), normalize_image(shaded)
    assert np.abs(vign - flat).mean() < 0.1 * np.abs(flat).mean()
    corners = np.r_[vign[:20, :20].ravel(), vign[-20:, -20:].ravel()]
    assert abs(float(np.median(corners)) - float(np.median(vign[50:70, 70:90]))) < 0.3


def test_normalize_constant_and_tiny_images() -> None:
    assert not normalize_image(np.full((30, 40), 7, np.uint8)).any()
    tiny = normalize_image(np.array([[1, 2], [3, 4]], np.uint8))
    assert tiny.shape == (2, 2) and np.isfinite(tiny).all()
    assert np.isfinite(normalize_image(np.zeros((50, 60), np.uint8))).all()


# --- network inputs --------------------------------------------------------------------


def test_network_inputs_names_order_shapes() -> None:
    img = (_texture() * 255).astype(np.uint8)
    pts = np.array([[10, 10, 1.0], [100, 20, 2.0], [60, 80, 3.0]])
    out = network_inputs(img, pts, 0.5, 0.293)
    assert tuple(out) == INPUT_NAMES == ("image", "sparse", "weight", "fill")
    for arr in out.values():
        assert arr.shape == (1, 1, 96, 128) and arr.dtype == np.float32
        assert arr.flags["C_CONTIGUOUS"]
    assert np.count_nonzero(out["weight"]) == 27
    assert out["fill"].min() >= 1.0 and out["fill"].max() <= 3.0


def test_network_inputs_ablations() -> None:
    img = (_texture() * 255).astype(np.uint8)
    pts = np.array([[10, 10, 1.0], [100, 20, 2.0], [60, 80, 3.0]])
    out = network_inputs(img, pts, 0.5, 0.293, use_local=False, use_global=False)
    assert np.count_nonzero(out["weight"]) == 3 and out["weight"].max() == 1.0
    assert out["sparse"][0, 0, 20, 100] == 2.0
    assert not out["fill"].any()


# --- padding ---------------------------------------------------------------------------


def _inputs(h: int, w: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {k: rng.random((1, 1, h, w)).astype(np.float32) + 1 for k in INPUT_NAMES}


def test_pad_to_multiple_and_crop_back() -> None:
    inputs = _inputs(100, 130)
    padded, size = pad_inputs(inputs)
    assert size == (100, 130) and tuple(padded) == INPUT_NAMES
    for arr in padded.values():
        assert arr.shape == (1, 1, 128, 160)
        assert arr.shape[-1] % PAD_MULTIPLE == 0 and arr.dtype == np.float32
    for name in INPUT_NAMES:
        np.testing.assert_array_equal(crop(padded[name], size), inputs[name])
    assert not padded["sparse"][..., 100:, :].any() and not padded["weight"][..., :, 130:].any()
    np.testing.assert_array_equal(padded["fill"][0, 0, 127, :130], inputs["fill"][0, 0, 99])
    np.testing.assert_array_equal(padded["image"][0, 0, 100, :130], inputs["image"][0, 0, 98])


def test_pad_noop_tiny_and_mismatch() -> None:
    inputs = _inputs(64, 32)
    padded, _ = pad_inputs(inputs)
    assert all(padded[k] is inputs[k] for k in INPUT_NAMES)
    tiny, size = pad_inputs(_inputs(3, 5), multiple=32)
    assert size == (3, 5) and tiny["image"].shape == (1, 1, 32, 32)
    np.testing.assert_array_equal(tiny["image"][0, 0, 31, :5], tiny["image"][0, 0, 2, :5])
    bad = _inputs(10, 10)
    bad["fill"] = bad["fill"][..., :9]
    with pytest.raises(ValueError, match="does not end with"):
        pad_inputs(bad)
