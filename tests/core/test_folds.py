"""The self-check's fold splitter (celldepth.core.folds): every contact held out exactly once,
the same folds for the same request, whole blocks per fold, and held-out contacts at least as
far from their map's contacts as the frame's pixels are from theirs."""

from __future__ import annotations

import numpy as np
import pytest

from celldepth.core import folds

SHAPE = (120, 160)


def spread_points(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    flat = rng.choice(SHAPE[0] * SHAPE[1], size=n, replace=False)
    xy = np.stack([flat % SHAPE[1], flat // SHAPE[1]], axis=1).astype(np.float64)
    return np.column_stack([xy, rng.uniform(0, 5, n)])


def clustered_points(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Six clusters of 8 contacts within a 5 px square each; the cluster of every contact."""
    rng = np.random.default_rng(seed)
    centres = [(20, 20), (80, 25), (140, 20), (25, 95), (85, 90), (140, 100)]
    pts, cluster = [], []
    for c, (cx, cy) in enumerate(centres):
        cells = rng.choice(25, size=8, replace=False)
        for cell in cells:
            pts.append((cx + cell % 5, cy + cell // 5, rng.uniform(0, 5)))
            cluster.append(c)
    return np.asarray(pts, np.float64), np.asarray(cluster)


def split(points: np.ndarray, k: int = 5) -> folds.Folds:
    _, distance = folds.nearest_contact(points, SHAPE)
    return folds.split(points, distance, k, folds.request_seed(points, SHAPE))


@pytest.mark.parametrize("k", [2, 5, 10])
def test_every_contact_is_held_out_exactly_once(k: int) -> None:
    pts = spread_points(83, 1)
    f = split(pts, k)
    assert f.fold.shape == (83,) and set(f.fold.tolist()) == set(range(k))
    assert sum(int(f.held(i).sum()) for i in range(k)) == 83
    sizes = np.bincount(f.fold, minlength=k)
    assert sizes.max() - sizes.min() <= 1  # one-contact blocks: dealt out evenly


def test_the_same_request_gets_the_same_folds_and_another_gets_others() -> None:
    pts = spread_points(60, 2)
    a, b = split(pts), split(pts.copy())
    assert np.array_equal(a.fold, b.fold) and a.block_px == b.block_px
    moved = pts.copy()
    moved[0, 2] += 0.1  # another reading: another request
    assert folds.request_seed(moved, SHAPE) != folds.request_seed(pts, SHAPE)
    assert not np.array_equal(split(moved).fold, a.fold)


def test_spread_contacts_are_their_own_blocks_and_already_far_enough() -> None:
    pts = spread_points(200, 3)
    f = split(pts)
    assert f.block_px == 1
    assert f.held_distance_px.mean() >= f.pixel_distance_px


def test_clustered_contacts_are_held_out_cluster_by_cluster() -> None:
    pts, cluster = clustered_points(4)
    f = split(pts, k=3)
    assert f.block_px > 1
    assert f.held_distance_px.mean() >= f.pixel_distance_px
    for b in range(int(f.block.max()) + 1):  # a block leaves whole
        assert len(set(f.fold[f.block == b].tolist())) == 1
    # most of a cluster leaves together (a grid line may cut one); random folds keep a
    # neighbour of nearly every held-out contact within two pixels
    random = folds.held_distances(pts[:, :2], np.arange(len(pts)) % 3, 3)
    assert random.mean() < f.pixel_distance_px and np.mean(random <= 2.0) > 0.9
    assert np.mean(f.held_distance_px <= 2.0) < 0.3
    majority = [np.bincount(f.fold[cluster == c]).max() for c in range(6)]
    assert sum(majority) >= 0.75 * len(pts)


def test_held_distances_are_to_the_nearest_contact_of_another_fold() -> None:
    pts = spread_points(40, 5)
    f = split(pts)
    for i in range(len(pts)):
        others = pts[f.fold != f.fold[i], :2]
        assert f.held_distance_px[i] == pytest.approx(np.hypot(*(others - pts[i, :2]).T).min())


def test_contacts_on_one_pixel_share_a_fold() -> None:
    pts = spread_points(50, 6)
    twin = pts[:10].copy()
    twin[:, :2] += 0.3  # the same rounded pixel
    f = split(np.vstack([pts, twin]))
    assert np.array_equal(f.fold[:10], f.fold[50:60])


def test_nearest_contact_names_the_nearest_and_its_distance() -> None:
    pts = spread_points(30, 7)
    index, distance = folds.nearest_contact(pts, SHAPE)
    yy, xx = np.mgrid[0 : SHAPE[0] : 7, 0 : SHAPE[1] : 7]
    d = np.hypot(xx[..., None] - pts[:, 0], yy[..., None] - pts[:, 1])
    exact = d.min(axis=-1)
    np.testing.assert_allclose(distance[yy, xx], exact, rtol=0.03, atol=0.05)
    picked = np.take_along_axis(d, index[yy, xx][..., None], axis=-1)[..., 0]
    assert np.all(picked <= exact * 1.03 + 0.05)  # the nearest, up to chamfer ties


def test_too_few_distinct_pixels_for_the_folds_is_an_error() -> None:
    pts = np.array([[1.0, 1.0, 0.0], [1.2, 1.1, 1.0], [9.0, 9.0, 0.5]])
    with pytest.raises(ValueError, match="fewer than k=3"):
        split(pts, k=3)  # three contacts, two pixels
    with pytest.raises(ValueError, match="at least k"):
        split(pts, k=5)
