"""Stages are typed functions; their command lines only parse.

The function and the command line of a stage give the same run; the train flags are derived
from TrainConfig's fields and the recorded command line parses back to the same config; no
module under training/ or benchmarks/ reads the process's arguments or drives another stage
through its parser."""

from __future__ import annotations

import argparse
import json
import re
import shlex
import shutil
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import pytest
import torch

from celldepth.training.config import TrainConfig
from celldepth.training.loop import train as train_cli
from celldepth.training.loop.hooks import Hook, StepInfo
from celldepth.training.loop.runner import Runner
from celldepth.training.loop.trainer import TrainResult, train
from celldepth.training.sim import cli as sim_cli
from celldepth.training.sim.config import SimConfig, config_record, from_values
from celldepth.training.sim.stage import simulate
from tests.training.tiny_scenes import write_dataset

ROOT = Path(__file__).resolve().parents[2]

torch.set_num_threads(1)


def _sources(*folders: str) -> list[Path]:
    return sorted(p for d in folders for p in (ROOT / d).rglob("*.py"))


def test_no_module_reads_sys_argv() -> None:
    """Only argparse reads the process's arguments (``parse_args(None)``)."""
    found = [
        f"{p.relative_to(ROOT)}:{i}"
        for p in _sources("training", "benchmarks")
        for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
        if "sys.argv" in line
    ]
    assert found == []


def test_no_stage_drives_another_through_its_parser() -> None:
    """Stages call each other's functions: only the dispatcher builds a stage's parser, and
    nothing patches the process's state to run one."""
    calls = re.compile(r"\b\w+\.add_arguments\(|\b\w+\.run\(\s*(args\b|\w+\.parse_args)")
    found = [
        f"{p.relative_to(ROOT)}: {m.group(0)}"
        for p in _sources("training", "benchmarks")
        if p.relative_to(ROOT).as_posix() != "training/cli.py"
        for m in calls.finditer(p.read_text(encoding="utf-8"))
    ]
    patched = [p for p in _sources("training", "benchmarks") if "mock.patch" in p.read_text()]
    assert found == [] and patched == []


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    train_cli.add_arguments(parser)
    return parser.parse_args(argv)


def test_every_train_config_field_is_a_flag_with_its_help() -> None:
    parser = argparse.ArgumentParser(
        formatter_class=lambda prog: argparse.HelpFormatter(prog, max_help_position=200, width=1000)
    )
    train_cli.add_arguments(parser)
    lines = parser.format_help().splitlines()
    for f in fields(TrainConfig):
        flag = "--" + f.name.replace("_", "-")
        (line,) = [s for s in lines if re.match(rf"\s*{flag}[ ,]", s)]
        assert f.metadata["help"] in line, f.name
    assert _parse(["--data", "d", "--out", "o"]).nspn_iterations is None  # file values survive


def test_the_recorded_train_command_parses_back_to_the_config() -> None:
    cfg = replace(
        TrainConfig(),
        nspn_iterations=3,
        refine=False,
        use_local=False,
        uncertainty=True,
        steps=40,
        lr=0.01,
        val_counts=[20, 30],
        scale_range=[0.8, 1.25],
        contact_model="tip_max",
        pixel_size_um=0.4,
    )
    line = train_cli.command_line(cfg, [Path("a"), Path("b")], Path("run"))
    words = shlex.split(line)
    assert words[:2] == ["celldepth-train", "train"]
    args = _parse(words[2:])
    assert args.data == [Path("a"), Path("b")] and args.out == Path("run")
    assert train_cli.config_from_args(args) == cfg
    legacy = _parse(["--data", "d", "--out", "o", "--no-local-aug", "--no-global-aug"])
    assert train_cli.config_from_args(legacy).use_global is False


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = write_dataset(tmp_path_factory.mktemp("tiny") / "data", count=6, seed=3)
    shutil.rmtree(root / "depth")
    return root


TINY: dict[str, Any] = {
    "arch": "unet",
    "model_width": 4,
    "batch_size": 2,
    "crop": 64,
    "samples_per_epoch": 4,
}
TINY |= {"num_workers": 0, "threads": 1, "warmup_steps": 1, "steps": 3, "eval_every": 2}


def _record(run: Path) -> dict[str, Any]:
    """What a run wrote, wall times left out."""

    def timeless(row: dict[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in row.items() if k != "elapsed_s"}

    lines = (run / "metrics.jsonl").read_text().splitlines()
    weights = {}
    for name in ("last.pt", "best.pt"):
        ckpt = torch.load(run / name, map_location="cpu", weights_only=False)
        weights[name] = ckpt["model"]
    return {
        "metrics": [timeless(json.loads(line)) for line in lines],
        "config": json.loads((run / "config.json").read_text()),
        "summary": timeless(json.loads((run / "summary.json").read_text())),
        "weights": weights,
    }


def test_train_function_and_command_line_give_the_same_run(tiny: Path, tmp_path: Path) -> None:
    flags = ["--arch", "unet", "--model-width", "4", "--batch-size", "2", "--crop", "64"]
    flags += ["--samples-per-epoch", "4", "--num-workers", "0", "--threads", "1"]
    flags += ["--warmup-steps", "1", "--steps", "3", "--eval-every", "2", "--seed", "7"]
    args = _parse(["--data", str(tiny), "--out", str(tmp_path / "cli"), *flags])
    assert train_cli.run(args) == 0
    result = train(TrainConfig(**TINY, seed=7), [tiny], tmp_path / "fn")
    cli, fn = _record(tmp_path / "cli"), _record(tmp_path / "fn")
    assert fn["metrics"] == cli["metrics"] and [r["step"] for r in fn["metrics"]] == [2, 3]
    assert fn["config"] == cli["config"] and fn["summary"] == cli["summary"]
    for name, state in cli["weights"].items():
        assert all(torch.equal(state[k], fn["weights"][name][k]) for k in state), name
    assert isinstance(result, TrainResult) and result.last == tmp_path / "fn" / "last.pt"
    assert {k: v for k, v in result.summary().items() if k != "elapsed_s"} == fn["summary"]
    assert result.training_data == fn["config"]["training_data"]


class _Spy(Hook):
    """Records what the loop tells a hook."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, Any]] = []

    def before_train(self, r: Runner) -> None:
        self.calls.append(("before", r.step))

    def after_step(self, r: Runner, step: StepInfo) -> None:
        self.calls.append(("step", (r.step, step.evaluate, step.stopped_by)))

    def after_train(self, r: Runner, stopped_by: str) -> None:
        self.calls.append(("after", stopped_by))


def test_the_loop_takes_its_config_and_hooks_only(tiny: Path, tmp_path: Path) -> None:
    spy = _Spy()
    result = train(TrainConfig(**TINY), [tiny], tmp_path / "run", hooks=[spy])
    steps = [(1, False, None), (2, True, None), (3, True, "steps")]
    assert spy.calls == [("before", 0), *(("step", s) for s in steps), ("after", "steps")]
    written = {p.name for p in (tmp_path / "run").iterdir()}
    assert written == {"config.json", "summary.json"}  # no evaluation or checkpoint hook
    assert (result.steps_done, result.best_val_mae) == (3, None)


def _sim_parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    sim_cli.add_arguments(parser)
    return parser.parse_args(argv)


def _sim_args(out: Path) -> argparse.Namespace:
    argv = ["--out", str(out), "--count", "2", "--seed", "9", "--contacts", "40"]
    argv += ["--width", "96", "--height", "64", "--bit-depth", "8", "16", "--workers", "1"]
    return _sim_parse([*argv, "--pixel-size", "0.2", "0.4", "--strategy", "uniform"])


def test_simulate_function_and_command_line_write_the_same_dataset(tmp_path: Path) -> None:
    from celldepth.training.data.fingerprint import content_sha256

    assert sim_cli.run(_sim_args(tmp_path / "cli")) == 0
    values = {"count": 2, "seed": 9, "contacts": 40, "width": 96, "height": 64}
    values |= {"bit_depth": [8, 16], "pixel_size": [0.2, 0.4], "contact_strategy": "uniform"}
    cfg = from_values(values)  # as a recipe's YAML gives them
    assert cfg == sim_cli.config_from_args(_sim_args(tmp_path / "x"))
    result = simulate(cfg, tmp_path / "fn", workers=1)
    a, b = tmp_path / "cli", result.root
    assert content_sha256(a) == content_sha256(b)
    assert (a / "scenes.jsonl").read_bytes() == (b / "scenes.jsonl").read_bytes()
    assert (a / "split.json").read_bytes() == (b / "split.json").read_bytes()
    meta = json.loads((b / "dataset.json").read_text())
    assert meta["simulate_config"] == config_record(cfg)  # as_dict(cfg) less a default image model
    assert SimConfig(**meta["simulate_config"]) == cfg
    words = shlex.split(meta["command"])
    assert words[:4] == ["celldepth-train", "simulate", "--out", str(b)]
    assert sim_cli.config_from_args(_sim_parse(words[2:])) == cfg
    with pytest.raises(FileExistsError, match="--overwrite"):
        simulate(cfg, b, workers=1)
    with pytest.raises(ValueError, match="--bit-depth"):
        simulate(replace(cfg, bit_depth=["10"]), tmp_path / "bad")
