"""Training: it learns from contacts alone, never reads depth/, checkpoints and resumes."""

from __future__ import annotations

import argparse
import itertools
import json
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest
import torch

from celldepth.core.dataset import Dataset
from celldepth.training.config import TrainConfig, build_config, load_config_file
from celldepth.training.data.samples import ContactSamples, SampleSpec, collate
from celldepth.training.loop import train, trainer
from celldepth.training.loop.hooks import Hook
from celldepth.training.loop.losses import LossWeights, weak_supervision_loss
from celldepth.training.loop.runner import Runner
from celldepth.training.modeling.build import build_for_training
from tests.training.tiny_scenes import write_dataset

torch.set_num_threads(1)


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    train.add_arguments(parser)
    return parser.parse_args(list(argv))


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = write_dataset(tmp_path_factory.mktemp("tiny") / "data", count=6, seed=3)
    shutil.rmtree(root / "depth")  # weak supervision: training must work without it
    return root


def _heldout(model: torch.nn.Module, batches: list[dict[str, torch.Tensor]]) -> float:
    with torch.no_grad():
        vals = []
        for b in batches:
            out = model(b["image"], b["sparse"], b["weight"], b["fill"])
            vals.append(weak_supervision_loss(out, b, LossWeights())[1]["heldout_l1"])
    return sum(vals) / len(vals)


@pytest.mark.parametrize("arch", ["celldepth", "unet"])
def test_few_steps_lower_heldout_loss(tiny: Path, arch: str) -> None:
    torch.manual_seed(0)
    cfg = TrainConfig(arch=arch, model_width=8, nspn_iterations=2)
    model, _ = build_for_training(cfg)
    spec = SampleSpec(crop=64, count_min=20, count_max=60)
    names = Dataset(tiny).names
    samples = ContactSamples(Dataset(tiny), names, spec, seed=0, length=16)
    fixed = ContactSamples(Dataset(tiny), names, spec, seed=99, length=8, augment=False)
    eval_batches = [collate([fixed[i] for i in range(j, j + 4)]) for j in (0, 4)]
    before = _heldout(model, eval_batches)
    opt = torch.optim.AdamW(model.parameters(), lr=5e-3)
    for step in range(40):
        samples.set_epoch(step)
        batch = collate([samples[i] for i in range(4)])
        out = model(batch["image"], batch["sparse"], batch["weight"], batch["fill"])
        loss, _ = weak_supervision_loss(out, batch, LossWeights())
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = _heldout(model, eval_batches)
    assert after < 0.95 * before, (before, after)


def test_train_cli_checkpoints_and_resumes_without_depth(
    tiny: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def forbidden(self: Dataset, name: str) -> None:
        raise AssertionError("training read dense depth")

    monkeypatch.setattr(Dataset, "depth", forbidden)
    monkeypatch.setattr(Dataset, "has_depth", forbidden)
    run = tmp_path / "run"
    common = [
        "--data",
        str(tiny),
        "--out",
        str(run),
        "--arch",
        "unet",
        "--model-width",
        "4",
        "--batch-size",
        "2",
        "--crop",
        "64",
        "--samples-per-epoch",
        "4",
        "--num-workers",
        "0",
        "--val-fraction",
        "0.34",
        "--seed",
        "5",
    ]
    assert train.run(_args(*common, "--epochs", "1")) == 0
    for name in (
        "last.pt",
        "best.pt",
        "metrics.jsonl",
        "curves.png",
        "examples.png",
        "config.json",
    ):
        assert (run / name).exists(), name
    assert train.run(_args(*common, "--epochs", "2", "--resume")) == 0
    lines = [json.loads(s) for s in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in lines] == [0, 1]
    assert set(lines[-1]["val"]) == {"50", "300"}
    ckpt = torch.load(run / "last.pt", map_location="cpu", weights_only=False)
    assert ckpt["epoch"] == 1 and ckpt["step"] == 4
    assert ckpt["train_config"]["seed"] == 5
    assert {"model", "model_config", "train_config", "metrics", "optimizer"} <= set(ckpt)


def test_config_file_then_flags(tmp_path: Path) -> None:
    path = tmp_path / "cfg.yaml"
    path.write_text("lr: 0.01\nbatch_size: 2\nrefine: false\n")
    cfg = build_config(load_config_file(path), {"lr": 0.5, "epochs": None})
    assert (cfg.lr, cfg.batch_size, cfg.refine, cfg.epochs) == (0.5, 2, False, 40)
    bad = tmp_path / "bad.json"
    bad.write_text('{"learning_rate": 1}')
    with pytest.raises(ValueError, match="learning_rate"):
        load_config_file(bad)
    with pytest.raises(ValueError, match="multiple of 32"):
        build_config({}, {"crop": 100})


CONFIGS = [  # recipe*.yaml are recipe files (tests/training/test_recipe.py)
    p
    for p in sorted((Path(__file__).resolve().parents[2] / "training" / "configs").glob("*.yaml"))
    if not p.name.startswith("recipe")
]


@pytest.mark.parametrize("path", CONFIGS, ids=[p.name for p in CONFIGS])
def test_every_shipped_config_is_a_valid_training_config(path: Path) -> None:
    cfg = build_config(load_config_file(path), {})
    assert cfg.arch in ("celldepth", "unet") and cfg.crop % 32 == 0


def test_ablation_flags_reach_the_config() -> None:
    args = _args("--data", "d", "--out", "o", "--no-local-aug", "--no-refine")
    cfg = train.config_from_args(args)
    assert (cfg.use_local, cfg.use_global, cfg.refine) == (False, True, False)


def test_no_local_aug_keeps_the_sparse_input_and_tells_the_engine() -> None:
    """Table II's row: single-pixel contacts in, and the exported model says so."""
    from dataclasses import asdict

    from celldepth.training.export import onnx as export

    cfg = train.config_from_args(_args("--data", "d", "--out", "o", "--no-local-aug"))
    _, mcfg = build_for_training(cfg)
    assert cfg.use_local is False and "use_local" not in mcfg  # the net reads sparse/weight
    props = export.metadata({"train_config": asdict(cfg)}, mcfg, "n", "1", 19)
    assert json.loads(props["use_local"]) is False
    assert json.loads(props["use_global"]) is True


def test_contact_model_choice() -> None:
    cfg = TrainConfig(pixel_size_um=0.293, tip_diameter_um=0.5)
    assert train.contact_offsets(cfg) is None
    cfg.contact_model = "tip_max"
    offsets = train.contact_offsets(cfg)
    assert offsets is not None and len(offsets) == 5
    cfg.contact_model = "disc"
    with pytest.raises(ValueError, match="contact_model"):
        train.contact_offsets(cfg)


def _tiny_run(data: Path, out: Path, *extra: str) -> argparse.Namespace:
    return _args(
        *("--data", str(data), "--out", str(out), "--arch", "unet", "--model-width", "4"),
        *("--batch-size", "2", "--crop", "64", "--samples-per-epoch", "4", "--num-workers", "0"),
        *("--threads", "1", "--warmup-steps", "1"),
        *extra,
    )


def _metrics(run: Path) -> list[dict[str, Any]]:
    return [json.loads(s) for s in (run / "metrics.jsonl").read_text().splitlines()]


def _weights(path: Path) -> dict[str, torch.Tensor]:
    state: dict[str, torch.Tensor] = torch.load(path, map_location="cpu", weights_only=False)[
        "model"
    ]
    return state


def test_step_schedule_is_reproducible_and_resumes_mid_epoch(
    tiny: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Same config, same steps and weights; an interrupted run resumed mid-epoch matches."""
    common = ("--steps", "5", "--eval-every", "3", "--seed", "2")
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    assert train.run(_tiny_run(tiny, a, *common)) == 0
    assert train.run(_tiny_run(tiny, b, *common)) == 0
    assert [r["step"] for r in _metrics(a)] == [3, 5]  # every 3 steps and the last
    assert [r["epoch"] for r in _metrics(a)] == [1, 2]  # 2 steps per epoch: mid-epoch points
    for x, y in zip(_metrics(a), _metrics(b), strict=True):
        assert (x["train"], x["val"]) == (y["train"], y["val"])
    wa, wb = _weights(a / "last.pt"), _weights(b / "last.pt")
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    summary = json.loads((a / "summary.json").read_text())
    assert summary == summary | {"steps_done": 5, "stopped_by": "steps", "reproducible": True}

    real_step = trainer.train_step

    def crash_after_four(
        r: Runner, batch: dict[str, torch.Tensor], hooks: Sequence[Hook] = ()
    ) -> dict[str, float]:
        if r.step == 4:
            raise KeyboardInterrupt
        return real_step(r, batch, hooks)

    monkeypatch.setattr(trainer, "train_step", crash_after_four)
    with pytest.raises(KeyboardInterrupt):
        train.run(_tiny_run(tiny, c, *common))
    monkeypatch.setattr(trainer, "train_step", real_step)
    assert train.run(_tiny_run(tiny, c, *common, "--resume")) == 0  # from last.pt at step 3
    wc = _weights(c / "last.pt")
    assert all(torch.equal(wa[k], wc[k]) for k in wa)
    assert _metrics(c)[-1]["val"] == _metrics(a)[-1]["val"]


def test_lr_follows_steps_not_time() -> None:
    from celldepth.training.loop.schedule import lr_factor, make_plan

    cfg = TrainConfig(steps=100, warmup_steps=10, batch_size=8, samples_per_epoch=64)
    plan = make_plan(cfg, n_train=50)
    assert (plan.total, plan.per_epoch, plan.epochs, plan.warmup) == (100, 8, 13, 10)
    lrs = [lr_factor(cfg, s, plan) for s in range(100)]
    assert lrs[0] == pytest.approx(0.1) and lrs[9] == pytest.approx(1.0)
    assert all(x >= y for x, y in itertools.pairwise(lrs[9:]))
    assert lrs[-1] == pytest.approx(0.01)
    assert make_plan(TrainConfig(epochs=3, batch_size=4), n_train=10).total == 6  # no steps
    assert make_plan(TrainConfig(steps=10, warmup_steps=100), 10).warmup == 2  # a fifth at most
    with pytest.raises(ValueError, match="steps"):
        build_config({}, {"steps": 0})


def test_time_budget_is_a_recorded_safety_cap(tiny: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    assert train.run(_tiny_run(tiny, run, "--steps", "50", "--time-budget-min", "1e-9")) == 0
    summary = json.loads((run / "summary.json").read_text())
    assert (summary["steps_done"], summary["steps_planned"]) == (1, 50)
    assert (summary["stopped_by"], summary["reproducible"]) == ("time_budget", False)
    assert _metrics(run)[-1]["stopped_by"] == "time_budget"


def test_patience_stops_a_run_that_stopped_improving(tiny: Path, tmp_path: Path) -> None:
    """With lr 0 the validation never improves after its first point: patience 2 stops the
    run two evaluation points later, recorded and reproducible; without patience it runs on."""
    common = ("--steps", "40", "--eval-every", "2", "--lr", "0", "--warmup-steps", "0")
    run = tmp_path / "patient"
    assert train.run(_tiny_run(tiny, run, *common, "--patience", "2")) == 0
    summary = json.loads((run / "summary.json").read_text())
    assert (summary["stopped_by"], summary["reproducible"]) == ("patience", True)
    assert (summary["steps_done"], summary["best_step"]) == (6, 2)
    assert [r["step"] for r in _metrics(run)] == [2, 4, 6]
    full = tmp_path / "full"
    assert train.run(_tiny_run(tiny, full, "--steps", "6", "--eval-every", "2")) == 0
    assert json.loads((full / "summary.json").read_text())["stopped_by"] == "steps"


def test_validation_scenes_come_from_the_stored_split(tiny: Path, tmp_path: Path) -> None:
    """Stages with other seeds validate on the same scenes, never trained on."""
    from celldepth.training.data import split_file
    from celldepth.training.data.fingerprint import content_sha256

    data = tmp_path / "data"
    shutil.copytree(tiny, data)
    split_file.write_split(data, seed=11, fraction=0.34)
    stored = split_file.read_split(data)
    seen: list[str] = []
    real_init = ContactSamples.__init__

    def spy(
        self: ContactSamples, dataset: object, names: list[str], *a: object, **k: object
    ) -> None:
        seen.extend(names)
        real_init(self, dataset, names, *a, **k)  # type: ignore[arg-type]

    records = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ContactSamples, "__init__", spy)
        for seed, val_fraction in (("1", "0.5"), ("7", "0.2")):
            run = tmp_path / f"stage{seed}"
            args = ("--steps", "2", "--seed", seed, "--val-fraction", val_fraction)
            assert train.run(_tiny_run(data, run, *args)) == 0
            records.append(json.loads((run / "config.json").read_text()))
    for record in records:
        assert record["val_names"] == stored["val"]
        (info,) = record["training_data"]
        assert info["content_sha256"] == content_sha256(data)[0]
        assert info["split_sha256"] == split_file.split_sha256(data)
        assert (info["split_seed"], info["n_val"]) == (11, len(stored["val"]))
    assert seen and not set(seen) & set(stored["val"])


class _Mix(torch.nn.Module):
    """A tiny non-symmetric network with the model's call signature ("depth" output)."""

    def __init__(self, kernel: int) -> None:
        super().__init__()
        self.conv = torch.nn.Conv2d(4, 1, kernel, padding=kernel // 2)

    def forward(self, *maps: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"depth": self.conv(torch.cat(maps, 1))}


def test_distillation_target_is_the_engines_symmetry_ensemble() -> None:
    import numpy as np

    from celldepth.core import symmetry
    from celldepth.training.loop import distill

    torch.manual_seed(0)
    batch = {k: torch.rand(2, 1, 16, 16) for k in distill.MAP_KEYS}
    net = _Mix(3)
    got = distill.ensemble(net, batch, "d4")
    with torch.no_grad():
        single = net(*batch.values())["depth"]
    want = np.zeros((2, 1, 16, 16), np.float32)
    for s in symmetry.MODES["d4"]:  # the numpy definitions the engine runs
        maps = [torch.from_numpy(s.forward(batch[k].numpy())) for k in distill.MAP_KEYS]
        with torch.no_grad():
            want += s.inverse(net(*maps)["depth"].numpy()) / 8
    assert float((got - torch.from_numpy(want)).abs().max()) < 1e-5
    assert float((got - single).abs().max()) > 1e-3  # the passes differ
    pointwise = _Mix(1)  # equivariant: its ensemble is its one pass
    with torch.no_grad():
        one = pointwise(*batch.values())["depth"]
    assert torch.allclose(distill.ensemble(pointwise, batch, "d4"), one, atol=1e-6)
    with pytest.raises(ValueError, match="distill_teacher"):
        build_config({}, {"distill_tta": "d4"})


def test_distill_tta_trains_with_a_frozen_teacher(tiny: Path, tmp_path: Path) -> None:
    teacher = tmp_path / "teacher"
    assert train.run(_tiny_run(tiny, teacher, "--steps", "2")) == 0
    student = tmp_path / "student"
    args = ("--steps", "2", "--distill-tta", "d4", "--distill-teacher", str(teacher / "last.pt"))
    assert train.run(_tiny_run(tiny, student, *args)) == 0
    (record,) = _metrics(student)
    assert record["train"]["distill_l1"] > 0
    assert record["train"]["loss"] > record["train"]["heldout_l1"]
    cfg = json.loads((student / "config.json").read_text())["train_config"]
    assert (cfg["distill_tta"], cfg["distill_teacher"]) == ("d4", str(teacher / "last.pt"))
    from celldepth.training.loop.distill import load_teacher

    frozen = load_teacher(str(teacher / "last.pt"), torch.device("cpu"))
    assert not frozen.training and not any(p.requires_grad for p in frozen.parameters())


def test_every_schedule_name_gives_its_own_curve_and_others_are_refused() -> None:
    """celldepth.training.config.SCHEDULES is the one list: each name has its own LR curve."""
    from dataclasses import replace

    from celldepth.training.config import SCHEDULES, TrainConfig
    from celldepth.training.loop.schedule import lr_factor, make_plan

    base = TrainConfig(steps=100)
    curves = set()
    for name in SCHEDULES:
        cfg = replace(base, schedule=name)
        plan = make_plan(cfg, n_train=64)
        curves.add(tuple(round(lr_factor(cfg, s, plan), 6) for s in range(plan.total)))
    assert len(curves) == len(SCHEDULES)
    with pytest.raises(ValueError, match="schedule must be one of"):
        bad = replace(base, schedule="linear")
        lr_factor(bad, 0, make_plan(base, n_train=64))
