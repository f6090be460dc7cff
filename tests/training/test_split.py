"""The one held-out contact splitter and the one scene splitter (celldepth.training.data.split)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from celldepth.core.dataset import Dataset
from celldepth.training.data import split
from celldepth.training.data.samples import SampleSpec, split_contacts, validation_items
from tests.training.tiny_scenes import write_dataset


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


def test_split_file_is_written_once_and_read_back(tmp_path: Path) -> None:
    from celldepth.core.errors import DatasetError
    from celldepth.training.data import split_file

    root = write_dataset(tmp_path / "d", count=10, seed=1)
    stored, created = split_file.ensure_split(root, 0.3)
    assert created and (root / "split.json").exists()
    assert (stored["seed"], stored["fraction"]) == (split_file.DEFAULT_SEED, 0.3)
    assert len(stored["val"]) == 3 and not set(stored["train"]) & set(stored["val"])
    assert sorted(stored["train"] + stored["val"]) == Dataset(root).names
    want = split.split_scenes(Dataset(root).names, 0.3, split_file.DEFAULT_SEED)[1]
    assert stored["val"] == want  # the one scene splitter
    again, created = split_file.ensure_split(root, 0.5)  # never re-split
    assert not created and again == stored
    bad = dict(stored, val=[*stored["val"], stored["train"][0]])
    (root / "split.json").write_text(json.dumps(bad))
    with pytest.raises(DatasetError, match=r"split\.json: val: scenes also in train"):
        split_file.read_split(root)


def test_extend_keeps_every_listed_scene_on_its_side(tmp_path: Path) -> None:
    from celldepth.core.errors import DatasetError
    from celldepth.training.data import split_file

    root = write_dataset(tmp_path / "d", count=8, seed=1)
    first = split_file.write_split(root, seed=4, fraction=0.25)
    (root / "images" / "s000.png").rename(tmp_path / "gone.png")  # split lists a lost scene
    with pytest.raises(DatasetError, match="not in images/"):
        split_file.check_against(first, Dataset(root).names, root)
    (tmp_path / "gone.png").rename(root / "images" / "s000.png")
    more = write_dataset(tmp_path / "more", count=8, seed=2)
    for name in ("s005", "s006", "s007"):
        for sub, ext in (("images", ".png"), ("contacts", ".csv")):
            (more / sub / f"{name}{ext}").rename(root / sub / f"n{name}{ext}")
    assert split_file.check_against(first, Dataset(root).names, root) == [
        "ns005",
        "ns006",
        "ns007",
    ]
    extended, added = split_file.extend_split(root)
    assert added == ["ns005", "ns006", "ns007"]
    assert set(first["val"]) <= set(extended["val"]) and set(first["train"]) <= set(
        extended["train"]
    )
    assert split_file.check_against(extended, Dataset(root).names, root) == []


def test_content_hash_covers_images_and_contacts_not_depth(tmp_path: Path) -> None:
    import shutil

    from celldepth.training.data.fingerprint import content_sha256

    a = write_dataset(tmp_path / "a", count=3, seed=1)
    b = tmp_path / "elsewhere" / "b"
    shutil.copytree(a, b)
    sha, files = content_sha256(a)
    assert files == 6 and content_sha256(b) == (sha, 6)  # same content, other place
    (b / "depth" / "s000.tif").write_bytes(b"not read by training")
    (b / "dataset.json").write_text("{}")
    assert content_sha256(b)[0] == sha
    csv = b / "contacts" / "s001.csv"
    csv.write_text(csv.read_text() + "0,0,0.5,cell\n")
    assert content_sha256(b)[0] != sha
    shutil.copytree(a, tmp_path / "c")
    (tmp_path / "c" / "images" / "s002.png").rename(tmp_path / "c" / "images" / "s009.png")
    assert content_sha256(tmp_path / "c")[0] != sha  # names count too


def test_split_command_writes_keeps_and_redraws(tmp_path: Path) -> None:
    from celldepth.training.cli import main
    from celldepth.training.data import split_file

    root = write_dataset(tmp_path / "d", count=10, seed=1)
    assert main(["split", str(root), "--seed", "3", "--fraction", "0.2"]) == 0
    first = split_file.read_split(root)
    assert (first["seed"], len(first["val"])) == (3, 2)
    assert main(["split", str(root), "--seed", "4"]) == 2  # kept: no silent re-split
    assert split_file.read_split(root) == first
    assert main(["split", str(root), "--extend"]) == 0 and split_file.read_split(root) == first
    assert main(["split", str(root), "--seed", "4", "--fraction", "0.2", "--force"]) == 0
    assert split_file.read_split(root)["seed"] == 4
    assert main(["split", str(root), "--force", "--fraction", "1.5"]) == 2
