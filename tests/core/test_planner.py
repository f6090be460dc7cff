"""Tests for celldepth.core.planner (synthetic fixtures only)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from celldepth.core.ellipses import cell_ellipses
from celldepth.core.errors import InvalidInput
from celldepth.core.planner import STRATEGIES, Target, min_spacing_px, plan, region_index
from celldepth.core.planner_regions import (
    MIN_KEYPOINTS,
    allocate,
    dissimilarity,
    group_regions,
    largest_remainder,
    orb_input,
    region_features,
)
from celldepth.core.segment import foreground_mask, segment_cells
from tests.core.scenes import Scene, make_scene

PX = 0.293  # µm per pixel of a 20× objective
RIG = {"tip_diameter_um": 0.5, "pixel_size_um": PX}  # the paper's tip on it: 6 px spacing


def _min_distance(targets: list[Target]) -> float:
    pts = np.array([(t.x, t.y) for t in targets], float)
    dist, _ = cKDTree(pts).query(pts, 2)
    return float(dist[:, 1].min())


def test_min_spacing_is_two_footprints() -> None:
    assert min_spacing_px(**RIG) == 6
    assert min_spacing_px(tip_diameter_um=0.5, pixel_size_um=0.1465) == 10


@pytest.mark.parametrize("count", [1, 16, 300, 1000])
def test_uniform_exact_count_inside_and_spaced(count: int) -> None:
    image = np.zeros((480, 640), np.uint8)
    targets = plan(image, count, "uniform", seed=1, **RIG)
    assert len(targets) == count
    assert all(0 <= t.x < 640 and 0 <= t.y < 480 for t in targets)
    assert all(0 <= t.region < 16 for t in targets)
    if count > 1:
        assert _min_distance(targets) >= min_spacing_px(**RIG)


def test_uniform_deterministic_and_seed_dependent() -> None:
    image = np.zeros((120, 200), np.uint8)
    assert plan(image, 50, "uniform", seed=4, **RIG) == plan(image, 50, "uniform", seed=4, **RIG)
    assert plan(image, 50, "uniform", seed=4, **RIG) != plan(image, 50, "uniform", seed=5, **RIG)


def test_uniform_returns_as_many_as_fit() -> None:
    image = np.zeros((60, 60), np.uint8)
    targets = plan(image, 20000, "uniform", seed=0, **RIG)
    assert len(targets) == (60 // 6) ** 2
    assert _min_distance(targets) >= 6


def test_unknown_strategy_names_field() -> None:
    with pytest.raises(InvalidInput) as err:
        plan(np.zeros((64, 64), np.uint8), 10, "spiral", **RIG)
    assert err.value.errors[0].field == "strategy"
    assert all(s in err.value.errors[0].reason for s in STRATEGIES)


def test_bad_image_names_field() -> None:
    image = np.zeros((32, 32), np.float32)
    image[3, 3] = np.nan
    for bad in (image, np.zeros((4, 4, 4, 4)), np.zeros((0, 5))):
        with pytest.raises(InvalidInput) as err:
            plan(bad, 10, "uniform", **RIG)
        assert err.value.errors[0].field == "image"


@pytest.mark.parametrize("count", [0, -3, 20001])
def test_bad_count_names_field(count: int) -> None:
    with pytest.raises(InvalidInput) as err:
        plan(np.zeros((64, 64), np.uint8), count, "uniform", **RIG)
    assert err.value.errors[0].field == "count"


@pytest.fixture(scope="module")
def scene() -> Scene:
    return make_scene((240, 320), n_cells=4, seed=3, radius=(24, 36), gap=20)


@pytest.mark.parametrize("count", [16, 120, 400])
def test_regions_exact_count_spacing_and_mix(scene: Scene, count: int) -> None:
    targets = plan(scene.image, count, "regions", seed=2, **RIG)
    assert len(targets) == count
    assert len({(t.x, t.y) for t in targets}) == count
    assert _min_distance(targets) >= min_spacing_px(**RIG)
    h, w = scene.image.shape
    assert all(0 <= t.x < w and 0 <= t.y < h for t in targets)
    fg = foreground_mask(scene.image, pixel_size_um=PX)
    on_cells = np.mean([fg[t.y, t.x] for t in targets])
    on_true_cells = np.mean([scene.labels[t.y, t.x] > 0 for t in targets])
    # 20 % substrate anchors, the rest on the segmented cells while they have room
    # (at 400 the cells are full at the spacing rule and the rest spills anywhere)
    assert (0.75 if count < 400 else 0.5) <= on_cells <= 0.85
    # farthest-point sampling hugs the rims of the (slightly wide) segmented cells
    assert on_true_cells >= 0.2 and 1 - on_true_cells >= 0.15
    regions = {t.region for t in targets}
    assert regions <= set(range(16))
    expected = [region_index(np.array([t.x]), np.array([t.y]), (h, w))[0] for t in targets]
    assert [t.region for t in targets] == expected


def test_regions_deterministic_and_seeded(scene: Scene) -> None:
    a = plan(scene.image, 60, "regions", seed=7, **RIG)
    assert a == plan(scene.image, 60, "regions", seed=7, **RIG)
    assert a != plan(scene.image, 60, "regions", seed=8, **RIG)


def test_regions_on_bare_dish_spreads_everywhere() -> None:
    rng = np.random.default_rng(0)
    image = np.clip(rng.normal(120, 3, (160, 200)), 0, 255).astype(np.uint8)
    targets = plan(image, 64, "regions", seed=0, **RIG)
    assert len(targets) == 64
    assert {t.region for t in targets} == set(range(16))  # all substrate anchors, spread out


def test_regions_dense_count_falls_back_to_grid() -> None:
    image = np.zeros((96, 96), np.uint8)
    targets = plan(image, 20000, "regions", seed=0, **RIG)
    assert len(targets) == (96 // 6) ** 2
    assert _min_distance(targets) >= 6


def test_group_regions_merges_look_alikes_only() -> None:
    dis = np.ones((16, 16))
    dis[:8, :8] = 0.1
    dis[8:, 8:] = 0.12
    np.fill_diagonal(dis, 0)
    groups = group_regions(dis)
    assert len(set(groups[:8])) == 1 and len(set(groups[8:])) == 1
    assert groups[0] != groups[8]
    assert len(set(group_regions(np.where(np.eye(16) > 0, 0.0, 0.9)))) == 16


def test_similar_textures_match_better_than_bare_vs_textured() -> None:
    rng = np.random.default_rng(1)
    grain = cv2.GaussianBlur(rng.normal(0, 1, (240, 320)).astype(np.float32), (0, 0), 1.5)
    image = 120 + rng.normal(0, 2, (240, 320)).astype(np.float32)
    image[:, :160] += 40 * grain[:, :160]  # left half textured, right half bare
    u8 = orb_input(np.clip(image, 0, 255), PX)
    descs, counts = region_features(u8)
    left = [r for r in range(16) if r % 4 < 2]
    right = [r for r in range(16) if r % 4 >= 2]
    assert min(counts[left]) >= MIN_KEYPOINTS and max(counts[right]) < MIN_KEYPOINTS
    dis = dissimilarity(descs, counts)
    assert dis[left[0], left[1]] < 0.3 and dis[left[0], right[0]] == 1.0
    assert dis[right[0], right[1]] == 0.0
    groups = group_regions(dis)
    assert len({groups[r] for r in right}) == 1 and groups[right[0]] not in groups[left]


def test_allocate_shares_budget_across_look_alikes() -> None:
    counts = np.full(16, 50)
    area = np.full(16, 1000)
    one_group = allocate(160, np.zeros(16, np.int64), counts, area)
    apart = allocate(160, np.arange(16), counts, area)
    assert one_group[0].sum() + one_group[1].sum() == 160 == apart[0].sum() + apart[1].sum()
    assert (one_group[0] == 2).all()  # 25 % floor: 160 * 0.25 / 16 = 2.5 → 2 per region
    # half look-alike (one group) vs half distinct: the distinct half gets more per region
    groups = np.concatenate([np.zeros(8, np.int64), np.arange(1, 9)])
    _, shares = allocate(160, groups, counts, area)
    assert shares[0] < shares[1:].sum()
    assert largest_remainder(10, np.array([1.0, 1.0, 1.0])).tolist() == [4, 3, 3]


def test_ellipse5_five_points_per_cell(scene: Scene) -> None:
    labels = segment_cells(scene.image, pixel_size_um=PX)
    ellipses = cell_ellipses(labels)
    n = len(ellipses)
    assert n == len(scene.cells)
    targets = plan(scene.image, 5 * n, "ellipse5", seed=0, **RIG)
    assert len(targets) == 5 * n
    for ell in ellipses:
        mine = [(t.x, t.y) for t in targets if t.region == ell.label]
        assert len(mine) == 5
        expected = np.round(ell.five_points())
        np.testing.assert_allclose(np.array(mine), expected, atol=0.51)


def test_ellipse5_fewer_takes_largest_more_fills_substrate(scene: Scene) -> None:
    labels = segment_cells(scene.image, pixel_size_um=PX)
    few = plan(scene.image, 7, "ellipse5", seed=0, **RIG)
    assert [t.region for t in few] == [1] * 5 + [2] * 2  # labels are largest first
    many = plan(scene.image, 80, "ellipse5", seed=0, **RIG)
    assert len(many) == 80 and _min_distance(many) >= min_spacing_px(**RIG)
    extra = [t for t in many if t.region == 0]
    assert len(extra) == 80 - 5 * int(labels.max())
    assert all(labels[t.y, t.x] == 0 for t in extra)


def test_ellipse5_dense_count_fills_with_grid(scene: Scene) -> None:
    targets = plan(scene.image, 20000, "ellipse5", seed=0, **RIG)
    h, w = scene.image.shape
    assert len(targets) > 0.8 * (h // 6) * (w // 6)
    assert _min_distance(targets) >= min_spacing_px(**RIG)
    assert [t.region for t in targets[:5]] == [1] * 5
