"""Depth metrics against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from celldepth.core.metrics import (
    INVERSE_FLOOR_UM,
    depth_metrics,
    heldout_metrics,
    mean_metrics,
    sample_bilinear,
)

PRED = np.array([[1.0, 2.0], [3.0, 0.2]])
GT = np.array([[1.5, 2.0], [2.0, 0.1]])


def test_depth_metrics_hand_computed() -> None:
    m = depth_metrics(PRED, GT)
    assert set(m) == {"mae", "rmse", "imae", "irmse"}
    assert m["mae"] == pytest.approx((0.5 + 0 + 1 + 0.1) / 4)
    assert m["rmse"] == pytest.approx(math.sqrt((0.25 + 1 + 0.01) / 4))
    # inverse only where gt >= 0.5: 1/1 - 1/1.5, 1/2 - 1/2, 1/3 - 1/2
    inv = [1 - 1 / 1.5, 0.0, 1 / 3 - 1 / 2]
    assert m["imae"] == pytest.approx(sum(abs(v) for v in inv) / 3)
    assert m["irmse"] == pytest.approx(math.sqrt(sum(v * v for v in inv) / 3))


def test_inverse_metrics_clamp_prediction_at_floor() -> None:
    m = depth_metrics(np.array([[0.01, -2.0]]), np.array([[1.0, 2.0]]))
    assert INVERSE_FLOOR_UM == 0.5
    assert m["imae"] == pytest.approx(((1 / 0.5 - 1) + (1 / 0.5 - 1 / 2)) / 2)


def test_depth_metrics_mask_and_invalid_ground_truth() -> None:
    gt = GT.copy()
    gt[0, 1] = np.nan
    mask = np.array([[True, True], [False, True]])
    m = depth_metrics(PRED, gt, mask)  # valid: (0,0) err 0.5 and (1,1) err 0.1
    assert m["mae"] == pytest.approx(0.3)
    assert m["rmse"] == pytest.approx(math.sqrt((0.25 + 0.01) / 2))
    assert m["imae"] == pytest.approx(1 - 1 / 1.5)  # only (0,0) has gt >= floor


def test_depth_metrics_accepts_batched_shapes_and_rejects_mismatch() -> None:
    m = depth_metrics(PRED[None, None], GT)
    assert m["mae"] == pytest.approx(0.4)
    with pytest.raises(ValueError, match="pred shape"):
        depth_metrics(PRED, GT[:1])
    with pytest.raises(ValueError, match="mask shape"):
        depth_metrics(PRED, GT, np.ones((3, 3), bool))


def test_depth_metrics_nan_when_nothing_to_score() -> None:
    m = depth_metrics(PRED, np.full((2, 2), np.nan))
    assert all(math.isnan(v) for v in m.values())
    flat = depth_metrics(PRED, np.full((2, 2), 0.1))  # substrate only: no inverse metrics
    assert flat["mae"] == pytest.approx((0.9 + 1.9 + 2.9 + 0.1) / 4)
    assert math.isnan(flat["imae"]) and math.isnan(flat["irmse"])


def test_sample_bilinear_exact_on_planes_and_clamped() -> None:
    ys, xs = np.mgrid[0:5, 0:6]
    ramp = xs + 10.0 * ys
    pts = np.array([[1.5, 2.25], [0, 0], [5, 4], [7.0, -3.0]])
    np.testing.assert_allclose(sample_bilinear(ramp, pts), [24.0, 0.0, 45.0, 5.0])


def test_heldout_metrics_hand_computed() -> None:
    ys, xs = np.mgrid[0:5, 0:6]
    ramp = (xs + 10.0 * ys).astype(np.float32)
    pts = np.array([[1.5, 2.25, 23.0], [4, 1, 14.0], [2, 2, 25.0], [np.nan, 1, 1]])
    m = heldout_metrics(ramp, pts)  # errors 1, 0, -3; NaN row skipped
    assert m == {"mae": pytest.approx(4 / 3), "rmse": pytest.approx(math.sqrt(10 / 3)), "n": 3}
    empty = heldout_metrics(ramp, np.zeros((0, 3)))
    assert empty["n"] == 0 and math.isnan(empty["mae"])


def test_mean_metrics_averages_ignoring_nan_and_sums_counts() -> None:
    rows = [
        {"mae": 1.0, "imae": math.nan, "n": 3},
        {"mae": 3.0, "imae": 0.5, "n": 4},
    ]
    assert mean_metrics(rows) == {"mae": 2.0, "imae": 0.5, "n": 7}
    assert mean_metrics([]) == {}
    both_nan = mean_metrics([{"mae": math.nan}, {"mae": math.nan}])
    assert math.isnan(both_nan["mae"])
    assert mean_metrics([{"mae": 1.0, "x": 2.0}, {"mae": 2.0}]) == {"mae": 1.5}
