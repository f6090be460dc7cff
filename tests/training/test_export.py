"""`celldepth-train export`: ONNX with dynamic H, W, metadata, parity gate, failure path."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from celldepth.runtime.predictor import Predictor
from celldepth.runtime.session import open_session
from celldepth.training.export import onnx as export
from celldepth.training.export.perf import inputs_for
from celldepth.training.modeling.build import build_from_checkpoint
from celldepth.training.modeling.model import ModelConfig, build_model

torch.set_num_threads(1)


def _randomize_heads(net: torch.nn.Module, seed: int) -> None:
    """Give the zero-initialized residual heads and BN statistics non-trivial values."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in net.named_parameters():
            if "heads" in name:
                p.copy_(0.05 * torch.randn(p.shape, generator=gen))
        for name, b in net.named_buffers():
            if name.endswith("running_mean"):
                b.copy_(0.1 * torch.randn(b.shape, generator=gen))


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(0)
    cfg = ModelConfig(width=8, nspn_iterations=3)
    net = build_model(cfg)
    _randomize_heads(net, 1)
    path = tmp_path_factory.mktemp("run") / "best.pt"
    torch.save(
        {
            "model": net.state_dict(),
            "model_config": asdict(cfg),
            "train_config": {"pixel_size_um": 0.293, "tip_diameter_um": 0.5, "seed": 7},
            "epoch": 3,
            "metrics": {"val_mae": 0.25},
        },
        path,
    )
    return path


def _args(ckpt: Path, out: Path, *extra: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    export.add_arguments(parser)
    return parser.parse_args([str(ckpt), "--out", str(out), "--no-bench", *extra])


@pytest.fixture(autouse=True)
def small_parity(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(export, "PARITY_SIZES", ((64, 64), (64, 96)))


def test_export_writes_checked_model_with_metadata(checkpoint: Path, tmp_path: Path) -> None:
    out = tmp_path / "model.onnx"
    assert export.run(_args(checkpoint, out, "--iterations", "2")) == 0
    model = onnx.load(str(out))
    onnx.checker.check_model(model)
    props = {p.key: json.loads(p.value) for p in model.metadata_props}
    for key in (
        "name",
        "version",
        "training_config",
        "model_config",
        "pixel_size_um",
        "tip_diameter_um",
        "pad_multiple",
        "normalization",
        "nspn_iterations",
        "metrics",
        "created",
        "torch_version",
    ):
        assert key in props, key
    assert props["pad_multiple"] == 32
    assert props["nspn_iterations"] == 2
    assert props["metrics"] == {"val_mae": 0.25}
    assert props["normalization"]["function"] == "celldepth.core.preprocess.normalize_image"
    ops = [n.op_type for n in model.graph.node]
    assert ops.count("DeformConv") == 2 and not {"Loop", "Scan", "If"} & set(ops)
    # NSPN unrolled: one gather per step and one for the confidence (training/modeling/nspn.py)
    assert ops.count("GatherElements") == props["nspn_iterations"] + 1 == 3
    assert [i.name for i in model.graph.input] == ["image", "sparse", "weight", "fill"]
    assert [o.name for o in model.graph.output] == ["depth"]


def test_export_ships_the_residual_correction_when_asked(checkpoint: Path, tmp_path: Path) -> None:
    from celldepth.core.residual import ResidualCorrection

    plain, post = tmp_path / "plain.onnx", tmp_path / "post.onnx"
    spec = '{"ring_inner_px": 2, "ring_outer_px": 4, "sigma_px": 16, "clip_um": 0.3}'
    assert export.run(_args(checkpoint, plain, "--iterations", "1")) == 0
    assert (
        export.run(_args(checkpoint, post, "--iterations", "1", "--residual-correction", spec)) == 0
    )
    assert Predictor.open(plain).residual is None
    assert Predictor.open(post).residual == ResidualCorrection(2.0, 4.0, 16.0, 0.3)
    with pytest.raises(SystemExit):
        _args(checkpoint, post, "--residual-correction", '{"sigma_px": -1}')


def test_exported_model_has_dynamic_size_and_matches_torch(
    checkpoint: Path, tmp_path: Path
) -> None:
    out = tmp_path / "model.onnx"
    assert export.run(_args(checkpoint, out)) == 0
    session = open_session(out)
    ckpt = torch.load(checkpoint, weights_only=False)
    reference, _ = build_from_checkpoint(ckpt, "torch")
    for size in ((32, 64), (96, 64)):
        feeds = inputs_for(size, np.random.default_rng(size[0]))
        got = session.run(None, feeds)[0]
        with torch.no_grad():
            ref = reference(*(torch.from_numpy(feeds[n]) for n in export.INPUT_NAMES))["depth"]
        assert got.shape == (1, 1, *size)
        assert float(got.min()) >= 0.0
        assert float(np.abs(got - ref.numpy()).max()) <= 1e-3


def test_parity_with_random_nonzero_deformable_offsets() -> None:
    """The offset convs start at zero (an ordinary conv); trained ones are not: with random
    offsets (±~2 px, many off the edge) and masks ORT's DeformConv still matches torch.
    BatchNorm statistics are calibrated on random inputs so the deep features (and with them
    the offsets) carry through to the output as in a trained network."""
    torch.manual_seed(3)
    cfg = ModelConfig(width=8, nspn_iterations=2)
    net = build_model(cfg)
    _randomize_heads(net, 4)
    gen = torch.Generator().manual_seed(5)
    offset_convs = [n for n, _ in net.named_parameters() if ".offset_conv." in n]
    assert len(offset_convs) == 4  # weight and bias of both deformable blocks
    with torch.no_grad():
        for name, param in net.named_parameters():
            if ".offset_conv." in name:
                scale = 0.05 if name.endswith("weight") else 1.5
                param.copy_(scale * torch.randn(param.shape, generator=gen))
    for module in net.modules():
        if isinstance(module, torch.nn.BatchNorm2d):
            module.reset_running_stats()
            module.momentum = None  # running stats = the plain mean over the calibration
    with torch.no_grad():
        for _ in range(3):
            net.train()(*(torch.rand(2, 1, 64, 96, generator=gen) for _ in range(4)))
    ckpt = {"model": net.state_dict(), "model_config": asdict(cfg)}
    reference, _ = build_from_checkpoint(ckpt, "torch")
    exportable, _ = build_from_checkpoint(ckpt, "onnx")
    session = open_session(export.to_onnx_bytes(exportable), threads=1)
    plain = build_model(cfg)
    plain.load_state_dict(
        {k: (0 * v if ".offset_conv." in k else v) for k, v in ckpt["model"].items()}
    )
    for size in ((64, 96), (96, 64)):
        feeds = inputs_for(size, np.random.default_rng(size[0]))
        args = [torch.from_numpy(feeds[n]) for n in export.INPUT_NAMES]
        got = session.run(None, feeds)[0]
        with torch.no_grad():
            ref = reference(*args)["depth"].numpy()
            zero_offsets = plain.eval()(*args)["depth"].numpy()
        assert float(np.abs(ref - zero_offsets).max()) > 1e-2  # the offsets do matter
        assert float(np.abs(got - ref).max()) <= export.PARITY_TOL_UM


def test_parity_failure_deletes_output(
    checkpoint: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setattr(export, "PARITY_TOL_UM", -1.0)  # no model can pass
    out = tmp_path / "model.onnx"
    assert export.run(_args(checkpoint, out)) == 1
    assert not out.exists()
    assert "EXPORT FAILED" in capsys.readouterr().err


def test_unet_baseline_exports(tmp_path: Path) -> None:
    from celldepth.training.modeling.unet import UNetConfig, build_unet

    cfg = UNetConfig(width=4)
    path = tmp_path / "unet.pt"
    torch.save(
        {
            "model": build_unet(cfg).state_dict(),
            "arch": "unet",
            "model_config": {"arch": "unet", **asdict(cfg)},
        },
        path,
    )
    out = tmp_path / "unet.onnx"
    assert export.run(_args(path, out)) == 0
    assert out.exists()


def test_old_opset_rejected(checkpoint: Path, tmp_path: Path) -> None:
    assert export.run(_args(checkpoint, tmp_path / "m.onnx", "--opset", "17")) == 2


def test_tta_is_shipped_and_retag_changes_only_metadata(checkpoint: Path, tmp_path: Path) -> None:
    from celldepth.core import contacts, preprocess
    from celldepth.training.export import retag

    src, out = tmp_path / "src.onnx", tmp_path / "retagged.onnx"
    assert export.run(_args(checkpoint, src, "--iterations", "1", "--tta", "hflip")) == 0
    assert Predictor.open(src).tta == "hflip"
    parser = argparse.ArgumentParser()
    retag.add_arguments(parser)
    argv = [str(src), "--out", str(out), "--tta", "none", "--version", "9.9.9"]
    assert retag.run(parser.parse_args(argv)) == 0
    a, b = onnx.load(str(src)), onnx.load(str(out))
    assert a.graph.SerializeToString() == b.graph.SerializeToString()
    props = {p.key: json.loads(p.value) for p in b.metadata_props}
    assert props["tta"] == "none" and props["version"] == "9.9.9"
    assert props["retagged_from"]["version"] == "0.1.0"
    assert props["retagged_from"]["changed"] == ["tta", "version"]
    assert len(props["retagged_from"]["sha256"]) == 64
    assert retag.run(parser.parse_args([str(src), "--out", str(tmp_path / "x.onnx")])) == 2

    # the ensemble equals the mean of the one-pass model on the inputs and on their mirror
    rng = np.random.default_rng(3)
    image = (rng.random((64, 96)) * 255).astype(np.uint8)
    pts = np.column_stack([rng.uniform(0, 95, 40), rng.uniform(0, 63, 40), rng.uniform(0, 5, 40)])
    two, one = Predictor.open(src), Predictor.open(out)
    cset = contacts.validate(pts, image.shape)
    x = preprocess.network_inputs(image, cset.points, 0.5, 0.293)
    direct = one.run_once(x)[0, 0]
    flipped = one.run_once({k: np.ascontiguousarray(v[..., ::-1]) for k, v in x.items()})[0, 0]
    ensemble = two.predict_raw(image, cset, 0.293).depth
    assert float(np.abs(direct - flipped[:, ::-1]).max()) > 1e-3  # the passes do differ
    np.testing.assert_allclose(one.predict_raw(image, cset, 0.293).depth, direct, atol=1e-6)
    np.testing.assert_allclose(ensemble, (direct + flipped[:, ::-1]) / 2, atol=1e-5)
    # and the mirror pass is the model on the mirrored scene (contacts re-rasterized there)
    mirrored = cset.points.copy()
    mirrored[:, 0] = 95 - mirrored[:, 0]
    flipped_image = np.ascontiguousarray(image[:, ::-1])
    scene = one.predict_raw(flipped_image, contacts.validate(mirrored, image.shape), 0.293).depth
    np.testing.assert_allclose(scene, flipped, atol=5e-3)


def test_export_ships_weights_only_checkpoint_and_init_fine_tunes_from_it(
    checkpoint: Path, tmp_path: Path
) -> None:
    """NAME.pt beside NAME.onnx: tensors only, ≤ 5 MB, its sha256 in the metadata; the same
    weights as the ONNX graph; ``train --init NAME.pt`` starts from them."""
    import hashlib

    from celldepth.training.export import retag, weights
    from celldepth.training.loop import train
    from tests.training.tiny_scenes import write_dataset

    ckpt = torch.load(checkpoint, weights_only=False)
    ckpt["training_data"] = [{"path": "d", "content_sha256": "ab" * 32, "split_sha256": "cd"}]
    run_ckpt = tmp_path / "best.pt"
    torch.save(ckpt, run_ckpt)
    out = tmp_path / "m.onnx"
    assert export.run(_args(run_ckpt, out, "--iterations", "2")) == 0
    pt = out.with_suffix(".pt")
    assert 0 < pt.stat().st_size <= weights.MAX_BYTES
    props = {p.key: json.loads(p.value) for p in onnx.load(str(out)).metadata_props}
    assert props["weights_sha256"] == hashlib.sha256(pt.read_bytes()).hexdigest()
    assert props["training_data"] == ckpt["training_data"]
    shipped = torch.load(pt, map_location="cpu", weights_only=True)
    assert set(shipped) == {"state_dict", "model_config"}
    assert all(torch.equal(shipped["state_dict"][k], v) for k, v in ckpt["model"].items())
    rebuilt, _ = build_from_checkpoint({"model": shipped["state_dict"], **shipped}, "torch")
    feeds = inputs_for((64, 64), np.random.default_rng(1))
    with torch.no_grad():
        ref = rebuilt(*(torch.from_numpy(feeds[n]) for n in export.INPUT_NAMES))["depth"]
    got = open_session(out).run(None, feeds)[0]
    assert float(np.abs(got - ref.numpy()).max()) <= export.PARITY_TOL_UM

    again = tmp_path / "again.onnx"  # deterministic: the same weights give the same file
    assert export.run(_args(run_ckpt, again, "--iterations", "2")) == 0
    assert again.with_suffix(".pt").read_bytes() == pt.read_bytes()
    parser = argparse.ArgumentParser()
    retag.add_arguments(parser)
    assert (
        retag.run(parser.parse_args([str(out), "--out", str(tmp_path / "r.onnx"), "--tta", "d4"]))
        == 0
    )
    assert (tmp_path / "r.pt").read_bytes() == pt.read_bytes()  # retag carries the weights

    data = write_dataset(tmp_path / "data", count=4, seed=2)
    parser = argparse.ArgumentParser()
    train.add_arguments(parser)
    common = ["--data", str(data), "--model-width", "8", "--crop", "64", "--batch-size", "2"]
    common += ["--samples-per-epoch", "4", "--num-workers", "0", "--steps", "2", "--threads", "1"]
    run = tmp_path / "ft"
    args = parser.parse_args([*common, "--out", str(run), "--init", str(pt), "--lr", "0"])
    assert train.run(args) == 0
    tuned = torch.load(run / "last.pt", map_location="cpu", weights_only=False)["model"]
    for k, v in shipped["state_dict"].items():  # lr 0: the weights are the shipped ones
        if "running" not in k and "num_batches" not in k:
            assert torch.equal(tuned[k], v), k
    wrong = parser.parse_args(
        [*common, "--out", str(tmp_path / "w"), "--init", str(pt), "--model-width", "4"]
    )
    with pytest.raises(ValueError, match=r"--init: .*width"):
        train.run(wrong)
