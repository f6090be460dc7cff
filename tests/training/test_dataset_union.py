"""Several dataset folders read as one for training."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from celldepth.core.dataset import Dataset
from celldepth.core.errors import DatasetError
from celldepth.training.data.union import DatasetUnion, open_datasets
from tests.training.tiny_scenes import write_dataset


@pytest.fixture(scope="module")
def two(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("union")
    return write_dataset(base / "a", count=2, seed=1), write_dataset(base / "b", count=3, seed=2)


def test_one_folder_is_the_plain_dataset(two: tuple[Path, Path]) -> None:
    ds = open_datasets([two[0]])
    assert isinstance(ds, Dataset) and ds.names == Dataset(two[0]).names


def test_names_are_labelled_and_reads_reach_the_right_folder(two: tuple[Path, Path]) -> None:
    a, b = Dataset(two[0]), Dataset(two[1])
    union = open_datasets([str(p) for p in two])
    assert isinstance(union, DatasetUnion)
    assert len(union) == 5
    assert union.names == sorted([f"a:{n}" for n in a.names] + [f"b:{n}" for n in b.names])
    name = b.names[1]
    np.testing.assert_array_equal(union.image(f"b:{name}"), b.image(name))
    np.testing.assert_array_equal(union.contacts(f"b:{name}").points, b.contacts(name).points)
    depth = union.depth(f"a:{a.names[0]}")
    assert depth is not None and depth.shape == a.image(a.names[0]).shape[:2]
    assert union.meta.pixel_size_um == pytest.approx(0.293)
    with pytest.raises(KeyError, match="LABEL:NAME"):
        union.image(name)
    with pytest.raises(KeyError, match="LABEL:NAME"):
        union.image(f"c:{name}")


def test_same_folder_names_get_positions(tmp_path: Path, two: tuple[Path, Path]) -> None:
    shutil.copytree(two[0], tmp_path / "x" / "a")
    union = DatasetUnion([two[0], tmp_path / "x" / "a"])
    assert {n.split(":")[0] for n in union.names} == {"0", "1"}


def test_pixel_sizes_must_agree(tmp_path: Path, two: tuple[Path, Path]) -> None:
    other = shutil.copytree(two[1], tmp_path / "c")
    meta = json.loads((other / "dataset.json").read_text())
    meta["pixel_size_um"] = 0.1465
    (other / "dataset.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match=r"pixel_size_um 0\.293.*0\.1465"):
        DatasetUnion([two[0], other])


def test_needs_a_folder() -> None:
    with pytest.raises(ValueError, match="at least one"):
        open_datasets([])


def test_training_reads_two_folders(two: tuple[Path, Path], tmp_path: Path) -> None:
    import argparse

    from celldepth.training.loop import train

    parser = argparse.ArgumentParser()
    train.add_arguments(parser)
    run = tmp_path / "run"
    args = parser.parse_args(
        [
            *("--data", str(two[0]), str(two[1]), "--out", str(run), "--arch", "unet"),
            *("--model-width", "4", "--batch-size", "2", "--crop", "64", "--epochs", "1"),
            *("--samples-per-epoch", "2", "--num-workers", "0", "--val-fraction", "0.4"),
        ]
    )
    assert train.run(args) == 0
    record = json.loads((run / "config.json").read_text())
    assert record["data"] == [str(two[0]), str(two[1])]
    assert len(record["val_names"]) == 2
    assert all(n.split(":")[0] in {"a", "b"} for n in record["val_names"])
    from celldepth.training.data import split_file

    stored = [f"{p.name}:{n}" for p in two for n in split_file.read_split(p)["val"]]
    assert record["val_names"] == sorted(stored)  # each folder's own split.json
    assert [d["path"] for d in record["training_data"]] == [str(p) for p in two]
    assert len({d["content_sha256"] for d in record["training_data"]}) == 2
