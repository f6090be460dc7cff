"""`celldepth-train recipe`: the whole path (simulate, split, train, export, provenance) at
smoke scale, reproducible from the seed; the held-out family stays out of training."""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import onnx
import pytest
import torch
import yaml

from celldepth.training import recipe
from celldepth.training.config import build_config
from celldepth.training.data.fingerprint import content_sha256
from celldepth.training.data.split_file import read_split

torch.set_num_threads(1)


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    recipe.add_arguments(parser)
    return parser.parse_args(list(argv))


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def smoke(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("recipe")
    for name in ("a", "b"):
        argv = ("--out", str(base / name), "--seed", "4", "--scale", "smoke", "--workers", "1")
        assert recipe.run(_args(*argv)) == 0
    return base / "a", base / "b"


def test_smoke_recipe_runs_end_to_end_with_provenance(smoke: tuple[Path, Path]) -> None:
    run = smoke[0]
    prov = json.loads((run / "provenance.json").read_text())
    model = run / "model" / "celldepth-recipe.onnx"
    assert prov["recipe"]["sha256"] == _sha(recipe.RECIPE)
    assert [s["command"].split()[1] for s in prov["steps"]] == [
        "simulate",
        "simulate",
        "train",
        "export",
    ]
    assert prov["training"]["stopped_by"] == "steps"
    assert prov["training"]["steps_done"] == prov["training"]["steps_planned"] == 3
    assert prov["model"]["onnx_sha256"] == _sha(model)
    assert prov["model"]["weights_sha256"] == _sha(model.with_suffix(".pt"))
    props = {p.key: json.loads(p.value) for p in onnx.load(str(model)).metadata_props}
    assert props["weights_sha256"] == prov["model"]["weights_sha256"]
    assert props["training_data"] == prov["training_data"]
    parts = ("brightfield", "phase-hoffman")
    for i, (part, info) in enumerate(zip(parts, prov["training_data"], strict=True)):
        root = run / "data" / part
        assert info["content_sha256"] == content_sha256(root)[0]
        split = read_split(root)
        assert split["seed"] == prov["data_seeds"][part] == recipe.derived_seed(4, i)
        assert (info["n_train"], info["n_val"]) == (len(split["train"]), len(split["val"]))


def test_same_seed_same_data_and_weights(smoke: tuple[Path, Path]) -> None:
    a, b = (json.loads((r / "provenance.json").read_text()) for r in smoke)
    assert [d["content_sha256"] for d in a["training_data"]] == [
        d["content_sha256"] for d in b["training_data"]
    ]
    assert [d["split_sha256"] for d in a["training_data"]] == [
        d["split_sha256"] for d in b["training_data"]
    ]
    assert a["model"]["weights_sha256"] == b["model"]["weights_sha256"]


def test_held_out_family_and_contrast_never_in_training_data(smoke: tuple[Path, Path]) -> None:
    held = yaml.safe_load(recipe.RECIPE.read_text())["held_out"]
    rows = [
        json.loads(line)
        for path in (smoke[0] / "data").glob("*/scenes.jsonl")
        for line in path.read_text().splitlines()
    ]
    assert len(rows) == 6
    assert not {r["family"] for r in rows} & {held["family"]}
    assert not {r["contrast"] for r in rows} & {held["contrast"]}


@pytest.mark.parametrize("bad", [["hela", "neuron"], ["mixed"]])
def test_a_part_with_the_held_out_family_is_refused(tmp_path: Path, bad: list[str]) -> None:
    data = yaml.safe_load(recipe.RECIPE.read_text())
    data["parts"][1]["flags"]["family"] = bad
    path = tmp_path / "recipe.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ValueError, match=r"parts\[phase-hoffman\]\.flags\.family"):
        recipe.load_recipe(path, "full")
    assert (
        recipe.run(_args("--out", str(tmp_path / "r"), "--seed", "1", "--recipe", str(path))) == 2
    )


def test_full_recipe_is_a_step_scheduled_valid_config() -> None:
    full = recipe.load_recipe(recipe.RECIPE, "full")
    cfg = build_config(full["train"], {})
    assert cfg.steps and cfg.eval_every and cfg.time_budget_min is None  # steps, not wall time
    assert cfg.crop % 32 == 0 and cfg.batch_size == 8
    assert sum(p["count"] for p in full["parts"]) >= 400
    seeds = {recipe.derived_seed(s, i) for s in (1, 2) for i in range(len(full["parts"]))}
    assert len(seeds) == 2 * len(full["parts"])  # distinct per seed and part


def test_finished_run_is_not_overwritten(smoke: tuple[Path, Path]) -> None:
    assert recipe.run(_args("--out", str(smoke[0]), "--seed", "4", "--scale", "smoke")) == 2


def test_provenance_records_every_steps_config(smoke: tuple[Path, Path]) -> None:
    """Each step is its stage's function over a typed config: the record holds the config
    (as a dict) and an equivalent command line that parses back to it."""
    import shlex

    from celldepth.training.config import TrainConfig
    from celldepth.training.loop import train as train_cli

    run = smoke[0]
    prov = json.loads((run / "provenance.json").read_text())
    sim, _, train, export = prov["steps"]
    assert [s["stage"] for s in prov["steps"]] == ["simulate", "simulate", "train", "export"]
    assert (sim["config"]["seed"], sim["config"]["count"]) == (prov["data_seeds"]["brightfield"], 3)
    assert (train["config"]["nspn_iterations"], train["config"]["seed"]) == (2, 4)
    stored = json.loads((run / "train" / "config.json").read_text())["train_config"]
    assert stored == {**train["config"], "tip_diameter_um": 0.5}  # resolved from the data
    assert (export["config"]["name"], export["config"]["bench"]) == ("celldepth-recipe", False)
    parser = argparse.ArgumentParser()
    train_cli.add_arguments(parser)
    args = parser.parse_args(shlex.split(train["command"])[2:])
    assert train_cli.config_from_args(args) == TrainConfig(**train["config"])
    assert not (run / "train-config.json").exists()  # no file glues the steps together
