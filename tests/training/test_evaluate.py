"""Evaluation: every Table I row on a two-scene dataset, Table II rows, the figure, rescaling."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import pytest
import torch

from service.core import rescale
from tests.training.tiny_scenes import write_dataset
from training.eval import evaluate
from training.modeling.unet import UNetConfig, build_unet


class _DepthOnly(torch.nn.Module):
    def __init__(self, net: torch.nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(
        self, image: torch.Tensor, sparse: torch.Tensor, weight: torch.Tensor, fill: torch.Tensor
    ) -> torch.Tensor:
        return self.net(image, sparse, weight, fill)["depth"]


def _tiny_onnx(path: Path, seed: int) -> Path:
    """A tiny random U-Net exported with the interface's input/output names and metadata."""
    torch.manual_seed(seed)
    net = build_unet(UNetConfig(width=4)).eval()
    with torch.no_grad():
        net.head.weight.normal_(0, 0.05)  # not a pure Delaunay copy
    x = tuple(torch.rand(1, 1, 64, 64) for _ in range(4))
    names = ["image", "sparse", "weight", "fill"]
    torch.onnx.export(
        _DepthOnly(net),
        x,
        str(path),
        input_names=names,
        output_names=["depth"],
        dynamic_axes={n: {2: "h", 3: "w"} for n in [*names, "depth"]},
        opset_version=17,
        dynamo=False,
    )
    model = onnx.load(str(path))
    for key, value in {
        "name": "tiny",
        "version": "0",
        "pixel_size_um": 0.293,
        "tip_diameter_um": 0.5,
    }.items():
        model.metadata_props.add(key=key, value=json.dumps(value))
    onnx.save(model, str(path))
    return path


def test_two_scene_evaluation_has_every_row(tmp_path: Path) -> None:
    data = write_dataset(tmp_path / "data", count=2, seed=11, shape=(60, 70), contacts=100)
    model = _tiny_onnx(tmp_path / "m.onnx", 0)
    ablation = _tiny_onnx(tmp_path / "a.onnx", 1)
    out = tmp_path / "report"
    parser = argparse.ArgumentParser()
    evaluate.add_arguments(parser)
    args = parser.parse_args(
        [
            "--model",
            str(model),
            "--data",
            str(data),
            "--counts",
            "20",
            "50",
            "--ablation",
            f"no-refine={ablation}",
            "--data-ood",
            f"copy={data}",
            "--out",
            str(out),
            "--threads",
            "1",
        ]
    )
    assert evaluate.run(args) == 0
    report = json.loads((out / "evaluation.json").read_text())
    methods = {"network", "no-refine", "nearest", "bilinear", "delaunay", "ellipse"}
    rows = report["datasets"]["main"]["rows"]
    assert {(r["count"], r["method"]) for r in rows} == {(c, m) for c in (20, 50) for m in methods}
    for r in rows:
        assert r["images"] == 2
        for key in ("mae", "rmse", "heldout_mae", "heldout_rmse", "mae_vs_delaunay"):
            assert r[key] is not None and np.isfinite(r[key]), (r["method"], key)
        assert r["rmse"] >= r["mae"] - 1e-9
    assert all(
        r["mae_vs_delaunay"] == pytest.approx(1.0) for r in rows if r["method"] == "delaunay"
    )
    assert {r["method"] for r in report["ablation_rows"]} == {"network", "no-refine", "delaunay"}
    assert {r["method"] for r in report["datasets"]["copy"]["rows"]} == methods - {"no-refine"}
    md = (out / "evaluation.md").read_text()
    assert "Table II" in md and "| 50 | ellipse |" in md
    png = out / "evaluation.png"
    assert png.exists() and png.stat().st_size < 1_000_000


def test_rescale_round_trip_and_points() -> None:
    image = np.tile(np.arange(40, dtype=np.uint8), (20, 1))
    points = np.array([[0.0, 0.0, 1.0], [39.0, 19.0, 2.0], [20.0, 10.0, 3.0]])
    small, pts = rescale.to_model_scale(image, points, 0.1465, 0.293)
    assert small.shape == (10, 20) and small.dtype == np.uint8
    np.testing.assert_allclose(pts[:, 2], points[:, 2])
    np.testing.assert_allclose(pts[2, :2], [9.75, 4.75])
    assert pts[:, 0].min() >= 0 and pts[:, 0].max() <= 19
    back = rescale.from_model_scale(np.ones((10, 20), np.float32), (20, 40))
    assert back.shape == (20, 40) and np.allclose(back, 1.0)
    same, _ = rescale.to_model_scale(image, points, 0.293, 0.293)
    assert same is image


def test_ablation_models_are_fed_as_they_were_trained(tmp_path: Path) -> None:
    """The Predictor reads the preprocessing flags from the metadata as the engine does."""
    from service.runtime.predictor import Predictor
    from tests.service.conftest import write_tiny_model

    metas: dict[str, dict[str, Any]] = {
        "plain": {},
        "no-local": {"use_local": False, "use_global": True},
        "no-global": {"training_config": {"use_global": False}},
    }
    flags = {}
    for name, meta in metas.items():
        card = Predictor.open(write_tiny_model(tmp_path / f"{name}.onnx", extra_meta=meta)).card
        flags[name] = (card.use_local, card.use_global)
    assert flags == {"plain": (True, True), "no-local": (False, True), "no-global": (True, False)}


def test_evaluation_scores_exactly_what_the_engine_serves(tmp_path: Path) -> None:
    """Same model, image and contacts (with duplicates, merged by validation): the map
    evaluation scores is the engine's answer, for the network and for a classical fill."""
    import cv2

    from service.core.dataset import DatasetMeta, write_meta, write_sample
    from service.engine import CompleteRequest, Engine
    from service.runtime.predictor import Predictor
    from tests.service.conftest import make_settings, write_tiny_model
    from tests.training.tiny_scenes import make_scene

    rng = np.random.default_rng(8)
    image, height = make_scene(rng, (64, 96))
    ys, xs = np.divmod(rng.choice(64 * 96, size=60, replace=False), 96)
    points = np.column_stack([xs, ys, height[ys, xs]]).astype(np.float64)
    shifted = points[:10] + np.array([0.2, -0.1, 0.5])
    points = np.vstack([points, shifted])  # 10 more at the same pixels: merged
    write_meta(tmp_path / "d", DatasetMeta(pixel_size_um=0.2))  # resampled to the model's
    write_sample(tmp_path / "d", "s", image, points, ["unknown"] * 70, depth=height)
    model = write_tiny_model(tmp_path / "m.onnx", extra_meta={"tta": "hflip"})
    res = evaluate.evaluate_dataset(
        {"network": Predictor.open(model, 1)}, str(tmp_path / "d"), [70], ["delaunay"], 0, None, 1
    )
    (example,) = res["examples"]
    assert len(example["points"]) == 60  # validated: the 10 duplicates merged
    engine = Engine(make_settings(model=model))
    engine.load()
    engine.warm_up()
    png = cv2.imencode(".png", image)[1].tobytes()
    csv = "x,y,height_um\n" + "\n".join(",".join(map(repr, p)) for p in points.tolist())
    for method in ("network", "delaunay"):
        served = engine.complete(CompleteRequest(png, csv, 0.2, method)).depth
        np.testing.assert_array_equal(example["preds"][method], served)
    engine.shutdown(5)
