"""The one held-out contact splitter and the one scene splitter (training.data.split)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from service.core.dataset import Dataset
from tests.training.tiny_scenes import write_dataset
from training.data import split
from training.data.samples import SampleSpec, split_contacts, validation_items


def _points(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0, 99, n), rng.uniform(0, 79, n), rng.uniform(0, 9, n)])


def _rows(a: np.ndarray) -> list[tuple[float, ...]]:
    return sorted(map(tuple, a.tolist()))


@pytest.mark.parametrize(
    ("n", "held"),
    [(300, 90), (205, 62), (295, 88), (5, 2), (15, 4), (1, 0), (0, 0)],  # halves to even
)
def test_holdout_size_is_round_half_even(n: int, held: int) -> None:
    h, rest = split.holdout(_points(n), 0.3, np.random.default_rng(1))
    assert (len(h), len(rest)) == (held, n - held)


def test_holdout_is_a_seeded_partition() -> None:
    pts = _points(100)
    held, rest = split.holdout(pts, 0.3, np.random.default_rng([4, 2]))
    assert _rows(np.vstack([held, rest])) == _rows(pts)
    again = split.holdout(pts, 0.3, np.random.default_rng([4, 2]))
    np.testing.assert_array_equal(again[0], held)
    np.testing.assert_array_equal(again[1], rest)
    other = split.holdout(pts, 0.3, np.random.default_rng([4, 3]))
    assert _rows(other[0]) != _rows(held)
    # the order is the permutation's: held first, then the rest in that order
    order = np.random.default_rng([4, 2]).permutation(100)
    np.testing.assert_array_equal(rest, pts[order[30:]])
    with pytest.raises(ValueError, match="fraction"):
        split.holdout(pts, 1.5, np.random.default_rng(0))


def test_input_subset_keeps_at_least_three() -> None:
    rest = _points(10)
    assert len(split.input_subset(rest, 1)) == 3
    assert len(split.input_subset(rest, 7)) == 7
    assert len(split.input_subset(rest, 50)) == 10
    assert len(split.input_subset(rest[:2], 5)) == 2


def test_choose_inputs_holds_out_everything_else() -> None:
    pts = _points(40)
    given, held = split.choose_inputs(pts, 25, np.random.default_rng(7))
    assert (len(given), len(held)) == (25, 15)
    assert _rows(np.vstack([given, held])) == _rows(pts)
    order = np.random.default_rng(7).permutation(40)
    np.testing.assert_array_equal(given, pts[order[:25]])
    all_in, none = split.choose_inputs(pts, 100, np.random.default_rng(7))
    assert len(all_in) == 40 and len(none) == 0


def test_training_samples_and_validation_items_use_the_splitter(tmp_path: Path) -> None:
    pts = _points(120)
    given, held = split_contacts(pts, 0.3, (20, 20), np.random.default_rng(9))
    rng = np.random.default_rng(9)
    want_held, rest = split.holdout(pts, 0.3, rng)
    np.testing.assert_array_equal(held, want_held)
    np.testing.assert_array_equal(given, rest[: int(rng.integers(20, 21))])

    data = Dataset(write_dataset(tmp_path / "d", count=2, seed=2))
    items = validation_items(data, data.names, [30], SampleSpec(), seed=5)
    for j, (name, item) in enumerate(zip(data.names, items, strict=True)):
        points = np.asarray(data.contacts(name).points, np.float64)
        want_held, rest = split.holdout(points, 0.3, np.random.default_rng([5, 7919, j]))
        np.testing.assert_array_equal(item["held_points"], want_held)
        np.testing.assert_array_equal(item["input_points"], rest[:30])


def test_split_scenes_is_seeded_and_order_free() -> None:
    names = [f"s{i:02d}" for i in range(20)]
    train, val = split.split_scenes(names, 0.25, seed=3)
    assert len(val) == 5 and val == sorted(val) and not set(train) & set(val)
    assert train == [n for n in names if n not in val]  # train keeps the input order
    shuffled = list(reversed(names))
    assert sorted(split.split_scenes(shuffled, 0.25, seed=3)[0]) == sorted(train)
    assert split.split_scenes(shuffled, 0.25, seed=3)[1] == val
    assert split.split_scenes(names, 0.25, seed=4)[1] != val
    assert len(split.split_scenes(names[:3], 0.01, seed=0)[1]) == 1  # at least one
    assert split.split_scenes(names[:3], 0.9, seed=0)[0] != []  # at least one to train on
    assert split.split_scenes(names, 0.0, seed=0) == (names, [])


def test_heldout_scenes_seeds_scene_j_with_j(tmp_path: Path) -> None:
    data = Dataset(write_dataset(tmp_path / "d", count=3, seed=4))
    got = list(split.heldout_scenes(data, list(reversed(data.names)), 2))
    assert len(got) == 2
    for j, (name, (image, held, rest)) in enumerate(
        zip(list(reversed(data.names)), got, strict=False)
    ):
        points = np.asarray(data.contacts(name).points, np.float64)
        want_held, want_rest = split.holdout(points, 0.3, np.random.default_rng(j))
        np.testing.assert_array_equal(image, data.image(name))
        np.testing.assert_array_equal(held, want_held)
        np.testing.assert_array_equal(rest, want_rest)
    assert len(list(split.heldout_scenes(data, None, 2))) == 2  # default: the last 2 scenes
