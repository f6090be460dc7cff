"""Tuning sweeps: held-out contacts of development sets only (no dense truth, no test set);
the TTA / model-ensemble sweep and the DCN ablation at tiny scale."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from celldepth.core.dataset import Dataset
from celldepth.runtime.predictor import Predictor
from celldepth.training.eval import manifest
from celldepth.training.eval.manifest import TestSetError
from celldepth.training.modeling.model import ModelConfig, build_model
from celldepth.training.tuning import dcn_ablation, nspn_sweep, residual_sweep, tta_sweep
from tests.service.conftest import write_tiny_model
from tests.training.test_evaluate import _tiny_onnx
from tests.training.tiny_scenes import write_dataset

ROOT = Path(__file__).resolve().parents[2]


def _ckpt(seed: int = 0) -> dict[str, Any]:
    torch.manual_seed(seed)
    cfg = ModelConfig(width=8, nspn_iterations=2)
    return {"model": build_model(cfg).state_dict(), "model_config": asdict(cfg)}


def _every_sweep(data: Path, tmp: Path) -> list[Any]:
    model = Predictor.open(write_tiny_model(tmp / "tiny.onnx"), threads=1)
    return [
        nspn_sweep.sweep(_ckpt(), data, [0, 2], [20], scenes=2, quiet=True),
        residual_sweep.sweep(model, [data], None, [20], 2, residual_sweep.grid()[:2], True),
        tta_sweep.sweep({"m": model}, data, None, [20], 2, ["none", "hflip"], True),
        dcn_ablation.ablate(_ckpt(), data, [20], scenes=2, quiet=True),
    ]


def test_no_sweep_reads_dense_truth_and_all_refuse_test_sets(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    data = write_dataset(tmp_path / "dev", count=2, seed=5, contacts=80)

    def no_truth(self: Dataset, name: str) -> None:
        raise AssertionError(f"a choice path read dense truth of {name}")

    monkeypatch.setattr(Dataset, "depth", no_truth)
    monkeypatch.setattr(Dataset, "has_depth", no_truth)
    results = _every_sweep(data, tmp_path)
    assert all(r for r in results)
    manifest.freeze(data, "dev-as-test", "test")
    for who in ("nspn_sweep", "residual_sweep", "tta_sweep", "dcn_ablation"):
        with pytest.raises(TestSetError, match=f"{who}: .* frozen test set 'dev-as-test'"):
            {
                "nspn_sweep": lambda: nspn_sweep.sweep(_ckpt(), data, [0], [20], scenes=1),
                "residual_sweep": lambda: residual_sweep.sweep(
                    Predictor.open(tmp_path / "tiny.onnx"), [data], None, [20], 1, [None]
                ),
                "tta_sweep": lambda: tta_sweep.sweep({}, data, None, [20], 1, ["none"]),
                "dcn_ablation": lambda: dcn_ablation.ablate(_ckpt(), data, [20], 1),
            }[who]()


def test_dense_dev_check_is_a_diagnostic_no_choice_path_calls() -> None:
    text = (ROOT / "benchmarks" / "dense_dev_check.py").read_text()
    assert "DIAGNOSTIC" in text.split('"""')[1]
    code = [*(ROOT / "training").rglob("*"), *(ROOT / "service").rglob("*.py")]
    callers = [
        p.relative_to(ROOT).as_posix()
        for p in code
        if p.suffix in (".py", ".yaml", ".yml") and "dense_dev_check" in p.read_text()
    ]
    assert callers == []


def test_tta_sweep_scores_each_mode_and_the_model_ensemble(tmp_path: Path) -> None:
    data = write_dataset(tmp_path / "dev", count=2, seed=6, contacts=80)
    path = _tiny_onnx(tmp_path / "u.onnx", 0)
    one = {"a": Predictor.open(path, 1)}
    alone = tta_sweep.sweep(one, data, None, [30], 2, ["none", "d4"], True)
    assert set(alone) == {("a", "none", 30), ("a", "d4", 30)}
    assert alone[("a", "none", 30)] != alone[("a", "d4", 30)]  # the U-Net is not symmetric
    two = {"a": Predictor.open(path, 1), "b": Predictor.open(path, 1)}
    both = tta_sweep.sweep(two, data, None, [30], 2, ["none"], True)
    assert both[("ensemble", "none", 30)] == pytest.approx(alone[("a", "none", 30)], rel=1e-6)
    other = {**two, "b": Predictor.open(_tiny_onnx(tmp_path / "v.onnx", 1), 1)}
    mixed = tta_sweep.sweep(other, data, None, [30], 2, ["none"], True)
    assert mixed[("ensemble", "none", 30)] not in (
        mixed[("a", "none", 30)],
        mixed[("b", "none", 30)],
    )


def test_dcn_ablation_changes_nothing_for_zero_offsets_and_something_for_learned_ones(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = write_dataset(tmp_path / "dev", count=2, seed=7, contacts=80)
    ckpt = _ckpt()  # offset convs zero-initialized: the layers are plain convolutions
    scores, offset = dcn_ablation.ablate(ckpt, data, [30], scenes=2, quiet=True)
    assert offset == 0.0
    assert scores[("zero-offsets", 30)] == scores[("deformable", 30)]
    assert scores[("plain-conv", 30)] == scores[("deformable", 30)]
    net = build_model(ModelConfig(width=8, nspn_iterations=2))
    torch.manual_seed(1)
    for m in net.modules():
        if isinstance(m, dcn_ablation.DeformConv2d):
            assert m.offset_conv.bias is not None
            torch.nn.init.normal_(m.offset_conv.bias, 0.0, 1.5)  # offsets of a px or two
    learned = {**ckpt, "model": net.state_dict()}
    scores, offset = dcn_ablation.ablate(learned, data, [30], scenes=2, quiet=True)
    assert offset > 0.1
    assert len({scores[(v, 30)] for v in dcn_ablation.VARIANTS}) == 3
    layer = next(m for m in net.modules() if isinstance(m, dcn_ablation.DeformConv2d))
    x = torch.rand(1, layer.offset_conv.in_channels, 8, 8)
    with torch.no_grad():
        before = layer(x)
        with dcn_ablation.offsets(net, "zero-offsets") as n_layers:
            assert n_layers >= 2 and not torch.equal(layer(x), before)
        assert torch.equal(layer(x), before)  # hooks removed
    torch.save(learned, tmp_path / "best.pt")
    argv = [str(tmp_path / "best.pt"), "--data", str(data), "--counts", "30", "--scenes", "2"]
    assert dcn_ablation.main([*argv, "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "mean |offset|" in out and "plain-conv" in out and "× deformable" in out


def test_sweep_command_lines_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = write_dataset(tmp_path / "dev", count=1, seed=8, contacts=60)
    model = write_tiny_model(tmp_path / "tiny.onnx")
    argv = [str(model), "--data", str(data), "--counts", "20", "--scenes", "1", "--quiet"]
    assert tta_sweep.main([*argv, "--modes", "none", "FLIP4"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 3 and lines[2].split()[1] == "flip4"
    torch.save(_ckpt(), tmp_path / "best.pt")
    ck = [str(tmp_path / "best.pt"), "--data", str(data), "--counts", "20", "--scenes", "1"]
    assert nspn_sweep.main([*ck, "--iterations", "0", "2", "--quiet"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 2
    assert np.isfinite(nspn_sweep.sweep(_ckpt(), data, [1], [20], 1, quiet=True)[(20, 1)])
