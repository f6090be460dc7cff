"""Training: it learns from contacts alone, never reads depth/, checkpoints and resumes."""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import pytest
import torch

from service.core.dataset import Dataset
from tests.training.tiny_scenes import write_dataset
from training.config import TrainConfig, build_config, load_config_file
from training.data.samples import ContactSamples, SampleSpec, collate
from training.loop import train
from training.loop.losses import LossWeights, weak_supervision_loss
from training.modeling.build import build_for_training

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


CONFIGS = sorted((Path(__file__).resolve().parents[2] / "training" / "configs").glob("*.yaml"))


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

    from training.export import onnx as export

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
