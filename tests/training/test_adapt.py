"""`celldepth-train adapt`: fine-tune on captured rig data, guarded by held-out contacts."""

from __future__ import annotations

import argparse
import json
import shutil
from dataclasses import asdict
from pathlib import Path

import pytest
import torch

from celldepth.core.dataset import DatasetMeta, write_meta
from celldepth.core.hashing import sha256_file
from celldepth.training.adapt import cli as adapt
from celldepth.training.adapt import score
from celldepth.training.data.fingerprint import content_sha256
from celldepth.training.export import onnx as export
from celldepth.training.modeling.model import ModelConfig, build_model
from tests.training.tiny_scenes import write_dataset

torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def small_parity(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(export, "PARITY_SIZES", ((64, 64),))


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny untrained network exported as base.onnx + base.pt."""
    torch.manual_seed(0)
    cfg = ModelConfig(width=8, nspn_iterations=2)
    folder = tmp_path_factory.mktemp("base")
    train_cfg = {"model_width": 8, "nspn_iterations": 2, "crop": 64, "batch_size": 4}
    ckpt = {"model": build_model(cfg).state_dict(), "model_config": asdict(cfg)}
    torch.save({**ckpt, "train_config": {**train_cfg, "lr": 5e-3, "count_min": 20}}, folder / "b")
    parser = argparse.ArgumentParser()
    export.add_arguments(parser)
    args = parser.parse_args([str(folder / "b"), "--out", str(folder / "base.onnx"), "--no-bench"])
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(export, "PARITY_SIZES", ((64, 64),))
        assert export.run(args) == 0
    return folder / "base.pt"


@pytest.fixture()
def capture(tmp_path: Path) -> Path:
    """A capture-like root: the samples in ROOT itself, no depth/, no split.json."""
    root = write_dataset(tmp_path / "capture", count=12, seed=5)
    shutil.rmtree(root / "depth")
    return root


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    adapt.add_arguments(parser)
    return parser.parse_args(list(argv))


def test_adapting_improves_and_writes_model_and_card(
    base: Path, capture: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    argv = ["--data", str(capture), "--out", str(out), "--base", str(base), "--steps", "60"]
    flags = ["--seed", "1", "--eval-every", "30", "--counts", "30", "--val-fraction", "0.25"]
    assert adapt.run(_args(*argv, *flags)) == 0
    model = out / "celldepth-adapted.onnx"
    assert model.is_file() and model.with_suffix(".pt").is_file()
    card = json.loads(model.with_suffix(".json").read_text())
    prov = card["adaptation"]
    assert card["sha256"] == sha256_file(model)
    assert prov["base_sha256"] == sha256_file(base.with_suffix(".onnx"))
    assert prov["base_weights_sha256"] == sha256_file(base)
    assert prov["data"][0]["content_sha256"] == content_sha256(capture)[0]
    assert prov["steps"] == 60 and prov["seed"] == 1 and "--steps 60" in prov["command"]
    mae = prov["heldout_mae_um"]
    assert mae["adapted"] < 0.98 * mae["base"]
    split = json.loads((capture / "split.json").read_text())
    assert split["seed"] == 1 and len(split["val"]) == 3
    assert not list((out / "run").glob("*.pt"))  # no optimizer-state checkpoints left


@pytest.mark.parametrize("flags", [["--steps", "0"], ["--steps", "4", "--margin", "0.99"]])
def test_guard_refuses_without_writing_a_model(
    base: Path, capture: Path, tmp_path: Path, flags: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    argv = ["--data", str(capture), "--out", str(out), "--base", str(base), "--counts", "20"]
    assert adapt.run(_args(*argv, *flags)) == adapt.REFUSED
    assert not list(out.rglob("*.onnx")) and not list(out.rglob("*.pt"))
    text = capsys.readouterr()
    assert "REFUSED" in text.err and "base: held-out-contact MAE" in text.out


def test_partial_sample_and_sub_dataset_of_a_capture_tree(
    base: Path, capture: Path, tmp_path: Path
) -> None:
    sha = content_sha256(capture)[0]
    (capture / "images" / ".s900.png.abc123.tmp").write_bytes(b"\x89PNG half")  # mid-rename
    (capture / "contacts" / "s900.csv").write_text("x,y,height_um\n1,2,3\n")  # image not yet in
    sub = write_dataset(capture / "px0.5um", count=3, seed=6)  # another pixel size: its own folder
    write_meta(sub, DatasetMeta(pixel_size_um=0.5))
    args = ["--data", str(capture), "--out", str(tmp_path / "o"), "--base", str(base)]
    assert adapt.run(_args(*args, "--steps", "0")) == 2  # two pixel sizes: asks to pick
    assert adapt.run(_args(*args, "--steps", "0", "--pixel-size-um", "0.293")) == adapt.REFUSED
    split = json.loads((capture / "split.json").read_text())
    assert "s900" not in split["train"] + split["val"]
    assert len(split["train"] + split["val"]) == 12
    assert content_sha256(capture)[0] == sha  # the partial sample is not in the data hash


def test_missing_base_is_a_clear_error(
    capture: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setattr(score, "BUNDLED_BASE", tmp_path / "celldepth-default.pt")
    assert adapt.run(_args("--data", str(capture), "--out", str(tmp_path / "o"))) == 2
    err = capsys.readouterr().err
    assert "--base" in err and "ships no weights file" in err
    assert adapt.run(_args("--data", str(capture), "--out", "o", "--base", "nope.pt")) == 2
    assert "--base: nope.pt: no such file" in capsys.readouterr().err
