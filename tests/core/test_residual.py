"""Contact-consistency correction: removes a slowly varying bias, keeps the contacts."""

from __future__ import annotations

import numpy as np
import pytest

from celldepth.core import preprocess
from celldepth.core.residual import (
    ResidualCorrection,
    correct,
    from_metadata,
    residuals,
    ring_offsets,
)


def _scene(shape: tuple[int, int] = (96, 128)) -> tuple[np.ndarray, np.ndarray]:
    """A smooth true surface (µm) and 60 exact contacts on it."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    truth = 2.0 + np.sin(xx / 30.0) + 0.5 * np.cos(yy / 25.0)
    rng = np.random.default_rng(0)
    xi, yi = rng.integers(2, w - 2, 60), rng.integers(2, h - 2, 60)
    pts = np.column_stack([xi, yi, truth[yi, xi]]).astype(np.float64)
    return truth.astype(np.float32), pts


def _inputs(pts: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    x = preprocess.network_inputs(np.zeros(shape, np.uint8), pts, 0.5, 0.293)
    return x["sparse"], x["weight"]


def test_ring_offsets_are_an_annulus() -> None:
    dy, dx = ring_offsets(3.0, 5.0)
    d = np.hypot(dy, dx)
    assert d.min() >= 3.0 and d.max() <= 5.0 and len(d) > 30
    assert (0, 0) not in set(zip(dy.tolist(), dx.tolist(), strict=True))


def test_residuals_measure_a_constant_bias_and_are_clipped() -> None:
    truth, pts = _scene()
    p = ResidualCorrection(clip_um=1.0)
    np.testing.assert_allclose(residuals(truth - 0.3, pts, p), 0.3, atol=0.08)
    assert np.all(residuals(truth - 5.0, pts, p) == 1.0)


def test_correct_removes_a_slow_bias_and_keeps_the_contacts() -> None:
    truth, pts = _scene()
    w = truth.shape[1]
    xx = np.arange(w, dtype=np.float32)[None, :]
    biased = np.maximum(truth - 0.4 * (xx / w), 0)  # 0 .. 0.4 µm too low, left to right
    sparse, weight = _inputs(pts, truth.shape)
    biased = biased + weight[0, 0] * (sparse[0, 0] - biased)  # as the NSPN re-injects
    out = correct(biased, pts, sparse, weight, ResidualCorrection(sigma_px=6.0))
    assert out.dtype == np.float32 and out.shape == truth.shape
    before = np.abs(biased - truth)[10:-10, 10:-10].mean()
    after = np.abs(out - truth)[10:-10, 10:-10].mean()
    assert after < 0.35 * before, (before, after)
    xi, yi = pts[:, 0].astype(int), pts[:, 1].astype(int)
    np.testing.assert_allclose(out[yi, xi], pts[:, 2], atol=1e-4)  # contacts re-injected
    assert out.min() >= 0.0


def test_correct_leaves_an_unbiased_map_nearly_unchanged() -> None:
    truth, pts = _scene()
    sparse, weight = _inputs(pts, truth.shape)
    out = correct(truth, pts, sparse, weight, ResidualCorrection())
    assert np.abs(out - truth).max() < 0.05


def test_no_contacts_is_a_no_op() -> None:
    truth, _ = _scene()
    empty = np.zeros((0, 3))
    sparse, weight = np.zeros_like(truth), np.zeros_like(truth)
    np.testing.assert_array_equal(
        correct(truth, empty, sparse, weight, ResidualCorrection()), truth
    )


def test_metadata_round_trip_and_errors() -> None:
    p = ResidualCorrection(2.0, 4.0, 16.0, 0.3)
    assert from_metadata({"postprocess": {"residual_correction": p.to_json()}}) == p
    assert from_metadata({"postprocess": '{"residual_correction": {"sigma_px": 4}}'}) == (
        ResidualCorrection(sigma_px=4.0)
    )
    assert from_metadata({}) is None and from_metadata({"postprocess": {}}) is None
    with pytest.raises(ValueError, match="sigma_px"):
        from_metadata({"postprocess": {"residual_correction": {"sigma_px": float("nan")}}})
    with pytest.raises(ValueError, match="ring_outer_px"):
        ResidualCorrection(ring_inner_px=5.0, ring_outer_px=3.0)
    with pytest.raises(TypeError):
        from_metadata({"postprocess": {"residual_correction": {"radius": 3}}})
    with pytest.raises(ValueError, match="JSON object"):
        from_metadata({"postprocess": [1]})


def test_coarse_grid_blur_matches_the_full_resolution_blur() -> None:
    import cv2

    from celldepth.core.augment import global_fill
    from celldepth.core.residual import smooth

    rng = np.random.default_rng(3)
    pts = np.column_stack(
        [rng.uniform(0, 639, 300), rng.uniform(0, 479, 300), rng.normal(0, 0.3, 300)]
    )
    field = global_fill(pts, (480, 640))
    for sigma in (8.0, 16.0, 32.0):
        full = cv2.GaussianBlur(field, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
        fast = smooth(field, sigma)
        assert fast.shape == field.shape and fast.dtype == np.float32
        inner = (slice(40, -40), slice(40, -40))
        assert np.abs(fast - full)[inner].max() < 0.02 * np.ptp(field), sigma
    np.testing.assert_array_equal(smooth(field, 0.0), field)


def test_below_the_minimum_density_the_map_is_left_alone() -> None:
    truth, pts = _scene()  # 60 contacts on 96x128 px = 4883 per Mpx
    sparse, weight = _inputs(pts, truth.shape)
    biased = truth - 0.3
    on = correct(biased, pts, sparse, weight, ResidualCorrection(min_density_per_mpx=4000))
    off = correct(biased, pts, sparse, weight, ResidualCorrection(min_density_per_mpx=6000))
    assert np.abs(on - truth).mean() < 0.5 * np.abs(biased - truth).mean()
    np.testing.assert_array_equal(off, biased)
