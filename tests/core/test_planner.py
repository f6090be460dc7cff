"""Tests for service.core.planner (synthetic fixtures only)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from service.core.errors import InvalidInput
from service.core.planner import STRATEGIES, Target, min_spacing_px, plan


def _min_distance(targets: list[Target]) -> float:
    pts = np.array([(t.x, t.y) for t in targets], float)
    dist, _ = cKDTree(pts).query(pts, 2)
    return float(dist[:, 1].min())


def test_min_spacing_default_is_two_footprints() -> None:
    assert min_spacing_px(0.5, 0.293) == 6
    assert min_spacing_px(0.5, 0.1465) == 10


@pytest.mark.parametrize("count", [1, 16, 300, 1000])
def test_uniform_exact_count_inside_and_spaced(count: int) -> None:
    image = np.zeros((480, 640), np.uint8)
    targets = plan(image, count, "uniform", seed=1)
    assert len(targets) == count
    assert all(0 <= t.x < 640 and 0 <= t.y < 480 for t in targets)
    assert all(0 <= t.region < 16 for t in targets)
    if count > 1:
        assert _min_distance(targets) >= min_spacing_px()


def test_uniform_deterministic_and_seed_dependent() -> None:
    image = np.zeros((120, 200), np.uint8)
    assert plan(image, 50, "uniform", seed=4) == plan(image, 50, "uniform", seed=4)
    assert plan(image, 50, "uniform", seed=4) != plan(image, 50, "uniform", seed=5)


def test_uniform_returns_as_many_as_fit() -> None:
    image = np.zeros((60, 60), np.uint8)
    targets = plan(image, 20000, "uniform", seed=0)
    assert len(targets) == (60 // 6) ** 2
    assert _min_distance(targets) >= 6


def test_unknown_strategy_names_field() -> None:
    with pytest.raises(InvalidInput) as err:
        plan(np.zeros((64, 64), np.uint8), 10, "spiral")
    assert err.value.errors[0].field == "strategy"
    assert all(s in err.value.errors[0].reason for s in STRATEGIES)


@pytest.mark.parametrize("count", [0, -3, 20001])
def test_bad_count_names_field(count: int) -> None:
    with pytest.raises(InvalidInput) as err:
        plan(np.zeros((64, 64), np.uint8), count, "uniform")
    assert err.value.errors[0].field == "count"
