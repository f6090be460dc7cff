"""The σ head at tiny scale: forward, Laplace NLL (depth detached), the config flag, export of the
second ONNX output, the Predictor's "head" source, and the calibration fits and command."""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import asdict
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from celldepth.core import contacts, uncertainty
from celldepth.runtime.predictor import Predictor, sidecar_path
from celldepth.training.config import build_config
from celldepth.training.export import onnx as export
from celldepth.training.loop.losses import LossWeights, contact_laplace_nll, weak_supervision_loss
from celldepth.training.modeling.build import build_from_checkpoint, model_config_for
from celldepth.training.modeling.model import (
    SIGMA_FLOOR_UM,
    SIGMA_INIT_UM,
    ModelConfig,
    build_model,
)
from celldepth.training.tuning import calibrate, calibrate_cli
from tests.training.tiny_scenes import write_dataset

torch.set_num_threads(1)


def test_head_outputs_sigma_above_the_floor_only_when_asked() -> None:
    torch.manual_seed(0)
    x = [torch.rand(2, 1, 64, 96) for _ in range(4)]
    plain = build_model(ModelConfig(width=8, nspn_iterations=1)).eval()
    assert "sigma" not in plain(*x) and plain.sigma_head is None
    net = build_model(ModelConfig(width=8, nspn_iterations=1, uncertainty=True)).eval()
    with torch.no_grad():
        sigma = net(*x)["sigma"]
    assert sigma.shape == (2, 1, 64, 96)
    np.testing.assert_allclose(sigma.detach().numpy(), SIGMA_INIT_UM, rtol=1e-5)
    with torch.no_grad():
        net.sigma_head.bias.fill_(-50.0)  # type: ignore[union-attr]
        floor = float(net(*x)["sigma"].min())
    assert floor == pytest.approx(SIGMA_FLOOR_UM, abs=1e-6)


def test_config_flag_builds_the_head() -> None:
    cfg = build_config({"uncertainty": True, "w_uncertainty": 0.3}, {})
    assert model_config_for(cfg)["uncertainty"] is True
    with pytest.raises(ValueError, match="uncertainty"):
        build_config({"uncertainty": True, "arch": "unet"}, {})


def _batch(k: int = 5) -> dict[str, torch.Tensor]:
    pts = torch.tensor([[[4.0, 4.0, 1.0], [10.0, 3.0, 2.0], [7.0, 9.0, 0.5]]])
    return {
        "image": torch.zeros(1, 1, 12, 16),
        "held_points": pts,
        "held_mask": torch.tensor([[True, True, False]]),
        "input_points": pts[:, :1],
        "input_mask": torch.tensor([[True]]),
    }


def test_laplace_nll_value_and_the_detached_depth() -> None:
    batch = _batch()
    depth = torch.full((1, 1, 12, 16), 1.5, requires_grad=True)
    sigma = torch.full((1, 1, 12, 16), 0.25, requires_grad=True)
    nll = contact_laplace_nll(depth, sigma, batch["held_points"], batch["held_mask"])
    # errors 0.5 and 0.5 (the third contact is masked): log(2·0.25) + 0.5/0.25
    expected = math.log(0.5) + 2.0
    assert float(nll.detach()) == pytest.approx(expected, abs=1e-6)
    only_nll = LossWeights(0.0, 0.0, 0.0, 0.0, 0.0, uncertainty=1.0)
    for detach, moves_depth in ((True, False), (False, True)):
        d = depth.detach().clone().requires_grad_(True)
        s = sigma.detach().clone().requires_grad_(True)
        weights = LossWeights(**{**asdict(only_nll), "detach_nll_depth": detach})
        total, parts = weak_supervision_loss({"depth": d, "sigma": s}, batch, weights)
        total.backward()
        assert parts["heldout_nll"] == pytest.approx(expected, abs=1e-6)
        assert s.grad is not None and float(s.grad.abs().sum()) > 0
        assert (d.grad is not None and float(d.grad.abs().sum()) > 0) is moves_depth
    _, parts = weak_supervision_loss({"depth": depth}, batch, only_nll)
    assert "heldout_nll" not in parts  # no head, no term


def test_nll_gradient_pulls_sigma_to_the_error() -> None:
    batch = _batch()
    depth = torch.full((1, 1, 12, 16), 1.5)
    log_s = torch.zeros((), requires_grad=True)
    opt = torch.optim.Adam([log_s], lr=0.05)
    for _ in range(400):
        opt.zero_grad()
        sigma = torch.exp(log_s).expand(1, 1, 12, 16)
        contact_laplace_nll(depth, sigma, batch["held_points"], batch["held_mask"]).backward()
        opt.step()
    assert float(torch.exp(log_s)) == pytest.approx(0.5, abs=0.01)  # the MLE: mean |e|


@pytest.fixture(scope="module")
def head_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A random tiny CellDepthNet with a σ head, exported with its metadata."""
    torch.manual_seed(0)
    cfg = ModelConfig(width=8, nspn_iterations=1, uncertainty=True)
    net = build_model(cfg)
    with torch.no_grad():
        net.sigma_head.weight.normal_(0.0, 0.05)  # type: ignore[union-attr]
    ckpt = {"model": net.state_dict(), "model_config": asdict(cfg), "train_config": {}}
    exportable, model_cfg = build_from_checkpoint(ckpt, "onnx")
    reference, _ = build_from_checkpoint(ckpt, "torch")
    props = export.metadata(ckpt, model_cfg, "head-test", "0.0.1", 19)
    model = export.attach_metadata(export.to_onnx_bytes(exportable), props)
    path = tmp_path_factory.mktemp("head") / "head.onnx"
    path.write_bytes(model.SerializeToString())
    session = Predictor.open(path, 1).session
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(export, "PARITY_SIZES", ((64, 64), (64, 96)))
        worst = max(d for _, d in export.parity(session, reference, 0.293, 0.5, 0))
    assert worst <= export.PARITY_TOL_UM  # both outputs match torch
    return path


def test_export_has_the_uncertainty_output_and_the_predictor_uses_it(head_model: Path) -> None:
    graph = onnx.load(str(head_model)).graph
    assert [o.name for o in graph.output] == ["depth", "uncertainty"]
    props = {p.key: json.loads(p.value) for p in onnx.load(str(head_model)).metadata_props}
    assert props["outputs"] == ["depth", "uncertainty"] and props["model_config"]["uncertainty"]
    pred = Predictor.open(head_model, 1)
    assert pred.has_head and not pred.calibration.calibrated
    rng = np.random.default_rng(0)
    image = (rng.random((40, 56)) * 255).astype(np.uint8)
    pts = np.column_stack([rng.uniform(0, 55, 20), rng.uniform(0, 39, 20), rng.uniform(0, 4, 20)])
    cset = contacts.validate(pts, image.shape)
    full = pred.predict_full(image, cset, 0.293, tta="hflip")
    assert full.source == "head" and full.uncertainty is not None
    assert full.uncertainty.shape == image.shape and float(full.uncertainty.min()) > 0
    np.testing.assert_array_equal(full.depth, pred.predict(image, cset, 0.293, tta="hflip"))


def test_fit_scale_recovers_the_scale_of_laplace_errors() -> None:
    rng = np.random.default_rng(5)
    sigma = rng.uniform(0.05, 1.0, 50_000)
    err = np.abs(rng.laplace(0.0, 2.5 * sigma))
    assert calibrate.fit_scale(err, sigma, "median") == pytest.approx(2.5, rel=0.03)
    assert calibrate.fit_scale(err, sigma, "mean") == pytest.approx(2.5, rel=0.03)
    with pytest.raises(ValueError, match="match"):
        calibrate.fit_scale(err, sigma, "mode")


def test_fit_terms_recovers_spread_and_distance_weights() -> None:
    rng = np.random.default_rng(6)
    spread = rng.uniform(0.0, 1.0, 40_000)
    dist_p = np.sqrt(rng.uniform(0.0, 30.0, 40_000))
    err = np.abs(rng.laplace(0.0, 2.0 * spread + 0.1 * dist_p))
    a, b = calibrate.fit_terms(err, spread, dist_p)
    assert a == pytest.approx(2.0, rel=0.1) and b == pytest.approx(0.1, rel=0.1)
    a0, b0 = calibrate.fit_terms(err, np.zeros_like(spread), dist_p)  # one pass: b alone
    assert a0 == 0.0 and b0 > 0.1


def test_calibrate_command_writes_a_sidecar_the_predictor_reads(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from tests.service.conftest import write_tiny_model

    data = write_dataset(tmp_path / "dev", 3, seed=9, shape=(48, 64), contacts=90)
    model = write_tiny_model(tmp_path / "tiny.onnx")
    parser = argparse.ArgumentParser()
    calibrate_cli.add_arguments(parser)
    side = sidecar_path(model)
    argv = [str(model), "--data", str(data), "--sidecar", str(side), "--counts", "20", "40"]
    assert calibrate_cli.run(parser.parse_args([*argv, "--scenes", "3", "--threads", "1"])) == 0
    body = json.loads(side.read_text())
    assert body["source"] == "ensemble-spread" and body["distribution"] == "laplace"
    assert body["fitted_on"]["scenes"] == 3 and body["fitted_on"]["counts"] == [20, 40]
    assert "celldepth-train calibrate" in body["command"]
    assert body["diagnostics"]["d4"]["coverage_50"] == pytest.approx(0.5, abs=0.02)
    pred = Predictor.open(model, 1)
    assert pred.calibration.calibrated
    assert pred.calibration.fallback("none") == uncertainty.FallbackTerms(
        0.0, body["fallback"]["terms"]["none"]["distance"]
    )
    retagged = tmp_path / "retagged.onnx"
    argv = [str(model), "--data", str(data), "--out", str(retagged), "--counts", "20"]
    assert calibrate_cli.run(parser.parse_args([*argv, "--scenes", "2", "--threads", "1"])) == 0
    before, after = onnx.load(str(model)), onnx.load(str(retagged))
    assert before.graph.SerializeToString() == after.graph.SerializeToString()
    meta = {p.key: json.loads(p.value) for p in after.metadata_props}
    assert meta["uncertainty"]["fitted_on"]["scenes"] == 2
    assert Predictor.open(retagged, 1).calibration.fitted_on["scenes"] == 2
    side.write_text(json.dumps({**body, "model_sha256": "0" * 64}))
    assert not Predictor.open(model, 1).calibration.calibrated  # another model's sidecar
    (data / "testset.json").write_text(json.dumps({"name": "frozen", "sha256": "0" * 64}))
    other = tmp_path / "other.json"
    argv = [str(model), "--data", str(data), "--sidecar", str(other), "--scenes", "1"]
    assert calibrate_cli.run(parser.parse_args(argv)) == 2 and not other.exists()
    assert "test set" in capsys.readouterr().err


def test_training_with_the_flag_logs_the_nll_and_exports_both_outputs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from celldepth.training.loop import train

    data = write_dataset(tmp_path / "train", 4, seed=4)
    config = tmp_path / "cfg.json"
    config.write_text(json.dumps({"uncertainty": True, "w_uncertainty": 0.2}))
    parser = argparse.ArgumentParser()
    train.add_arguments(parser)
    run = tmp_path / "run"
    argv = ["--data", str(data), "--out", str(run), "--config", str(config), "--epochs", "1"]
    argv += ["--model-width", "4", "--batch-size", "2", "--crop", "64", "--num-workers", "0"]
    argv += ["--samples-per-epoch", "4", "--val-fraction", "0.25"]
    assert train.run(parser.parse_args(argv)) == 0
    lines = (run / "metrics.jsonl").read_text().strip().splitlines()
    assert "heldout_nll" in json.dumps(json.loads(lines[-1]))
    ckpt = torch.load(run / "best.pt", map_location="cpu", weights_only=False)
    assert ckpt["model_config"]["uncertainty"] is True
    monkeypatch.setattr(export, "PARITY_SIZES", ((64, 64),))
    out = tmp_path / "m.onnx"
    parser = argparse.ArgumentParser()
    export.add_arguments(parser)
    assert (
        export.run(parser.parse_args([str(run / "best.pt"), "--out", str(out), "--no-bench"])) == 0
    )
    assert [o.name for o in onnx.load(str(out)).graph.output] == ["depth", "uncertainty"]
