"""The folds' mosaic of network inputs (celldepth.core.fold_mosaic): on each fold's region it is
exactly that fold's own inputs (the contacts of the other folds), whether or not footprints of
two folds meet, and it hands back each fold's Delaunay fill at the contacts it holds out."""

from __future__ import annotations

import numpy as np
import pytest

from celldepth.core import folds, metrics, preprocess
from celldepth.core.fold_mosaic import mosaic_inputs, reach_px

SHAPE = (64, 96)
TIP, PX = 0.5, 0.293


def _points(n: int, seed: int, close: bool) -> np.ndarray:
    rng = np.random.default_rng(seed)
    flat = rng.choice(SHAPE[0] * SHAPE[1], size=n, replace=False)
    xy = np.stack([flat % SHAPE[1], flat // SHAPE[1]], axis=1).astype(np.float64)
    if close:  # a pair two pixels apart: their footprints may cross into each other's region
        xy[1] = np.clip(xy[0] + [2.0, 0.0], 0, [SHAPE[1] - 1, SHAPE[0] - 1])
    else:  # a grid: no two contacts within twice a footprint's reach
        gx, gy = np.meshgrid(np.arange(4, SHAPE[1], 12), np.arange(4, SHAPE[0], 12))
        xy = np.stack([gx.ravel(), gy.ravel()], axis=1).astype(np.float64)[:n]
    return np.column_stack([xy, rng.uniform(0.0, 5.0, len(xy))])


@pytest.mark.parametrize("close", [True, False])
def test_each_region_holds_its_folds_own_inputs(close: bool) -> None:
    pts = _points(40, 1, close)
    nearest, distance = folds.nearest_contact(pts, SHAPE)
    split = folds.split(pts, distance, 5, 3)
    if close:  # the pair in two folds
        fold = split.fold.copy()
        fold[1] = (fold[0] + 1) % 5
        held = folds.held_distances(pts[:, :2], fold, 5)
        split = folds.Folds(fold, split.block, 5, 1, held, split.pixel_distance_px)
        assert held.min() <= 2 * reach_px(TIP, PX)  # so the general path runs
    norm = preprocess.normalize_image(np.random.default_rng(2).random(SHAPE).astype(np.float32))
    inputs, fill_at = mosaic_inputs(norm, pts, split.fold, nearest, split.held_distance_px, TIP, PX)
    region = split.fold[nearest]
    assert np.array_equal(inputs["image"][0, 0], norm)
    for f in range(5):
        kept = pts[~split.held(f)]
        own = preprocess.network_inputs(np.zeros(SHAPE), kept, TIP, PX, normalized=norm)
        for name in ("sparse", "weight", "fill"):
            np.testing.assert_array_equal(
                inputs[name][0, 0][region == f], own[name][0, 0][region == f], err_msg=name
            )
        held = split.held(f)
        want = metrics.sample_bilinear(own["fill"][0, 0], pts[held, :2])
        np.testing.assert_allclose(fill_at[held], want)
    if not close:
        assert not inputs["sparse"].any() and not inputs["weight"].any()


def test_without_a_global_input_the_fill_is_zero() -> None:
    pts = _points(30, 4, False)
    nearest, distance = folds.nearest_contact(pts, SHAPE)
    split = folds.split(pts, distance, 3, 5)
    norm = np.zeros(SHAPE, np.float32)
    inputs, fill_at = mosaic_inputs(
        norm, pts, split.fold, nearest, split.held_distance_px, TIP, PX, use_global=False
    )
    assert not inputs["fill"].any() and not fill_at.any()
    assert reach_px(TIP, PX, use_local=False) == 0.0
