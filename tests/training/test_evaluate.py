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

from celldepth.core import rescale
from celldepth.training.eval import evaluate, evaluate_cli, manifest
from celldepth.training.eval.report import RATIO_KEYS, REFERENCES
from celldepth.training.modeling.unet import UNetConfig, build_unet
from tests.training.tiny_scenes import write_dataset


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


def _evaluate_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    evaluate_cli.add_arguments(parser)
    return parser.parse_args(argv)


def test_two_scene_evaluation_has_every_row(tmp_path: Path) -> None:
    data = write_dataset(tmp_path / "data", count=2, seed=11, shape=(60, 70), contacts=100)
    sha = manifest.freeze(data, "tiny-sim0", "test")["sha256"]
    model = _tiny_onnx(tmp_path / "m.onnx", 0)
    ablation = _tiny_onnx(tmp_path / "a.onnx", 1)
    out = tmp_path / "report"
    argv = ["--model", str(model), "--data", str(data), "--counts", "20", "50"]
    argv += ["--ablation", f"no-refine={ablation}", "--data-ood", f"copy={data}"]
    argv += ["--out", str(out), "--threads", "1", "--ledger", str(tmp_path / "ledger.jsonl")]
    assert evaluate_cli.run(_evaluate_args([*argv, "--bootstrap", "300"])) == 0
    report = json.loads((out / "evaluation.json").read_text())
    methods = {"network", "no-refine", "nearest", "bilinear", "delaunay", "ellipse", "edge-aware"}
    rows = report["datasets"]["main"]["rows"]
    assert {(r["count"], r["method"]) for r in rows} == {(c, m) for c in (20, 50) for m in methods}
    for r in rows:
        assert r["images"] == 2
        for key in ("mae", "rmse", "heldout_mae", "heldout_rmse", "mae_vs_delaunay"):
            assert r[key] is not None and np.isfinite(r[key]), (r["method"], key)
        assert r["rmse"] >= r["mae"] - 1e-9
        for key in ("mae", "heldout_mae", *RATIO_KEYS):
            lo, hi = r["ci"][key]
            assert lo <= r[key] + 1e-9 and r[key] <= hi + 1e-9, (r["method"], key)
    for ref, suffix in REFERENCES.items():
        own = [r for r in rows if r["method"] == ref]
        assert own and all(r[f"mae_vs_{suffix}"] == pytest.approx(1.0) for r in own)
        assert all(r[f"heldout_vs_{suffix}"] == pytest.approx(1.0) for r in own)
    kept = {r["method"] for r in report["ablation_rows"]}
    assert kept == {"network", "no-refine", "delaunay", "edge-aware"}
    assert {r["method"] for r in report["datasets"]["copy"]["rows"]} == methods - {"no-refine"}
    assert report["datasets"]["main"]["testset"] == {
        "name": "tiny-sim0",
        "sha256": sha,
        "frozen": True,
        "generator": None,
    }
    md = (out / "evaluation.md").read_text()
    assert "Table II" in md and "| 50 | ellipse |" in md
    assert f"`tiny-sim0` (frozen), content sha256 `{sha}`" in md
    net50 = next(r for r in rows if r["method"] == "network" and r["count"] == 50)
    lo, hi = net50["ci"]["mae"]
    assert f"| 50 | network | {net50['mae']:.3f} [{lo:.3f}, {hi:.3f}] |" in md
    assert net50["sigma_mean"] > 0 and 0 <= net50["coverage_heldout_0.9"] <= 1  # served σ
    assert "main: uncertainty calibration" in md and (out / "reliability.png").exists()
    png = out / "evaluation.png"
    assert png.exists() and png.stat().st_size < 1_000_000
    lines = (tmp_path / "ledger.jsonl").read_text().splitlines()
    scored = [json.loads(line) for line in lines]
    assert {(e["model"], e["set"]) for e in scored} == {
        ("m.onnx", "tiny-sim0"),
        ("a.onnx", "tiny-sim0"),
    }


def test_a_model_is_scored_on_a_test_set_once_unless_a_reason_is_given(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = write_dataset(tmp_path / "data", count=1, seed=3, shape=(48, 48), contacts=40)
    manifest.freeze(data, "tiny-sim0", "test")
    model = _tiny_onnx(tmp_path / "m.onnx", 0)
    book = tmp_path / "ledger.jsonl"
    argv = ["--model", str(model), "--data", str(data), "--counts", "20", "--methods", "delaunay"]
    argv += ["--threads", "1", "--ledger", str(book), "--bootstrap", "50", "--no-uncertainty"]
    assert evaluate_cli.run(_evaluate_args([*argv, "--out", str(tmp_path / "r1")])) == 0
    assert evaluate_cli.run(_evaluate_args([*argv, "--out", str(tmp_path / "r2")])) == 2
    assert "already scored on test set 'tiny-sim0'" in capsys.readouterr().err
    assert not (tmp_path / "r2" / "evaluation.json").exists()  # refused before scoring
    why = ["--rescore-reason", "figure for the docs"]
    assert evaluate_cli.run(_evaluate_args([*argv, "--out", str(tmp_path / "r3"), *why])) == 0
    entries = [json.loads(line) for line in book.read_text().splitlines()]
    assert [e["rescore_reason"] for e in entries] == [None, "figure for the docs"]
    assert all(e["model_sha256"] == entries[0]["model_sha256"] for e in entries)


def test_changed_or_unfrozen_sets_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = write_dataset(tmp_path / "data", count=1, seed=3, shape=(48, 48), contacts=40)
    model = _tiny_onnx(tmp_path / "m.onnx", 0)
    book = tmp_path / "ledger.jsonl"
    argv = ["--model", str(model), "--data", str(data), "--counts", "20", "--methods", "delaunay"]
    argv += ["--threads", "1", "--ledger", str(book), "--bootstrap", "50"]
    assert evaluate_cli.run(_evaluate_args([*argv, "--out", str(tmp_path / "r0")])) == 2
    assert "not a frozen test set" in capsys.readouterr().err
    loose = _evaluate_args([*argv, "--out", str(tmp_path / "r1"), "--allow-unfrozen"])
    assert evaluate_cli.run(loose) == 0
    report = json.loads((tmp_path / "r1" / "evaluation.json").read_text())
    assert report["datasets"]["main"]["testset"]["name"] == "unfrozen:data"
    assert not book.exists()  # an unfrozen folder is no test-set score
    carded = _evaluate_args([*argv, "--out", str(tmp_path / "r1"), "--allow-unfrozen", "--card"])
    assert evaluate_cli.run(carded) == 2 and not model.with_suffix(".md").exists()
    assert "--card: every set must be a frozen test set" in capsys.readouterr().err
    manifest.freeze(data, "tiny-sim0", "test")
    depth = data / "depth" / "s000.tif"
    depth.write_bytes(depth.read_bytes()[:-4] + b"\0\0\0\1")  # the truth changed
    assert evaluate_cli.run(_evaluate_args([*argv, "--out", str(tmp_path / "r2")])) == 2
    assert "no longer matches its manifest" in capsys.readouterr().err
    assert evaluate_cli.run(loose) == 2  # --allow-unfrozen never covers a changed frozen set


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
    from celldepth.runtime.predictor import Predictor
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

    from celldepth.core.dataset import DatasetMeta, write_meta, write_sample
    from celldepth.engine import CompleteRequest, Engine
    from celldepth.runtime.predictor import Predictor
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
        served = engine.complete(CompleteRequest(png, csv, 0.2, method), engine.model).depth
        np.testing.assert_array_equal(example["preds"][method], served)
    engine.shutdown(5)


def test_interval_coverage_is_nominal_for_calibrated_errors_only() -> None:
    from celldepth.training.eval.uncertainty import coverage, half_width_factor

    rng = np.random.default_rng(0)
    assert half_width_factor(0.5, "laplace") == pytest.approx(np.log(2.0))
    assert half_width_factor(0.9, "gaussian") == pytest.approx(1.6448536, abs=1e-6)
    sigma = rng.uniform(0.1, 2.0, 200_000)
    samples = {"laplace": rng.laplace(0.0, sigma), "gaussian": rng.normal(0.0, sigma)}
    for dist, err in samples.items():
        got = coverage(err, sigma, (0.5, 0.9), dist)
        assert got == pytest.approx({"0.5": 0.5, "0.9": 0.9}, abs=0.005), dist
        over = coverage(err, sigma / 2, (0.5, 0.9), dist)  # over-confident: too narrow
        assert over["0.5"] < 0.3 and over["0.9"] < 0.7
    with pytest.raises(ValueError, match="distribution"):
        half_width_factor(0.5, "cauchy")


class _ConstantSigma:
    """A synthetic predictor: the Delaunay fill with a constant σ (µm) everywhere."""

    def __init__(self, sigma: float) -> None:
        self.sigma = sigma

    def predict_full(self, image: np.ndarray, cset: Any, px: float, **_: Any) -> Any:
        from types import SimpleNamespace

        from celldepth.core import baselines

        depth = baselines.fill("delaunay", cset.points, image.shape[:2], image, pixel_size_um=px)
        return SimpleNamespace(depth=depth, uncertainty=np.full(image.shape[:2], self.sigma))


def test_evaluation_reports_the_coverage_of_predicted_intervals(tmp_path: Path) -> None:
    from celldepth.core import baselines, contacts
    from celldepth.core.dataset import Dataset
    from celldepth.core.metrics import sample_bilinear
    from celldepth.training.data.split import choose_inputs
    from celldepth.training.eval import plots, report

    data = write_dataset(tmp_path / "data", count=3, seed=4, shape=(48, 56), contacts=60)
    res = evaluate.evaluate_dataset({"net": _ConstantSigma(0.4)}, str(data), [25], [], 0, None)
    (row,) = report.summarize(res["scores"], 100, 0)
    ds = Dataset(data)
    pix, held = [], []
    for i, name in enumerate(ds.names):  # the same splits, coverage recomputed by hand
        pts = ds.contacts(name).points
        given, rest = choose_inputs(pts, 25, np.random.default_rng([0, i, 25]))
        image, gt = ds.image(name), ds.depth(name)
        cset = contacts.validate(given, image.shape[:2])
        d = baselines.fill("delaunay", cset.points, image.shape[:2], image, pixel_size_um=0.293)
        pix.append(np.mean(np.abs(d - gt) <= 0.4 * np.log(2.0)))
        held.append(
            np.mean(np.abs(sample_bilinear(d, rest[:, :2]) - rest[:, 2]) <= 0.4 * np.log(10))
        )
    assert row["coverage_pixels_0.5"] == pytest.approx(np.mean(pix))
    assert row["coverage_heldout_0.9"] == pytest.approx(np.mean(held))
    assert row["sigma_mean"] == pytest.approx(0.4)
    table = report.coverage_md([row], "laplace")
    assert "| 25 | net | 0.400 |" in table and f"{np.mean(pix):.2f}" in table
    assert plots.plot_reliability({"main": {"rows": [row]}}, tmp_path / "rel.png")
    assert (tmp_path / "rel.png").stat().st_size > 1000
    assert not plots.plot_reliability(
        {"main": {"rows": [{**row, "sigma_mean": None}]}}, tmp_path / "x.png"
    )


def test_progress_bars_show_on_a_terminal_only_and_never_when_quiet(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import io
    import sys

    from celldepth.training.eval.progress import bar

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    for stream, quiet, shown in (
        (Terminal(), False, True),
        (Terminal(), True, False),
        (io.StringIO(), False, False),
    ):
        monkeypatch.setattr(sys, "stderr", stream)
        assert list(bar(range(3), "scenes", quiet)) == [0, 1, 2]
        assert ("scenes:" in stream.getvalue()) is shown, (type(stream).__name__, quiet)


@pytest.mark.parametrize(
    "extra",
    [[], ["--methods", "delaunay"], ["--no-uncertainty", "--max-scenes", "3"], ["--methods"]],
)
def test_the_recorded_command_parses_back_to_the_same_arguments(extra: list[str]) -> None:
    """The command in the report and the ledger reproduces the run: every option that changes
    what is scored (baselines, σ, scene limit) is in it."""
    from celldepth.training.eval.config import argv_of

    parser = argparse.ArgumentParser()
    evaluate_cli.add_arguments(parser)
    args = parser.parse_args(["--model", "m.onnx", "--data", "d", "--out", "r", *extra])
    again = parser.parse_args(argv_of(evaluate_cli.config_from_args(args)))
    for key in ("methods", "no_uncertainty", "max_scenes", "counts", "seed", "data_ood"):
        assert getattr(again, key) == getattr(args, key), key


def test_classical_fills_get_the_dataset_pixel_size(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The ellipse baseline segments cells at the dataset's scale (dataset.json), not 0.293."""
    from celldepth.core import baselines
    from celldepth.core.dataset import DatasetMeta, write_meta

    data = write_dataset(tmp_path / "data", count=1, seed=2, shape=(48, 56), contacts=40)
    write_meta(data, DatasetMeta(pixel_size_um=0.6, tip_diameter_um=0.5))
    real, seen = baselines.fill, []

    def spy(*args: Any, pixel_size_um: float, **kw: Any) -> np.ndarray:
        seen.append(pixel_size_um)
        return real(*args, pixel_size_um=pixel_size_um, **kw)

    monkeypatch.setattr(baselines, "fill", spy)
    methods = ["ellipse", "delaunay"]
    evaluate.evaluate_dataset({}, str(data), [20], methods, 0, None, want_sigma=False)
    assert seen == [0.6, 0.6]
