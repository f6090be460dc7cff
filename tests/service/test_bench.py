"""`celldepth bench --quick` on the tiny test model: the JSON has every section, its numbers are
positive and reach the markdown tables; the FLOP count of the bundled model agrees with an
independent count from ONNX shape inference. Never compares timings with targets (that is the
suite's job)."""

from __future__ import annotations

import argparse
import json
from math import prod
from pathlib import Path

import numpy as np
import pytest

from celldepth.bench import cli as bench
from celldepth.bench.flops import node_flops
from celldepth.core.preprocess import INPUT_NAMES

STAGES = (
    "decode_png",
    "parse_contacts",
    "validate",
    "normalize",
    "local_spread",
    "global_fill",
    "onnx_inference",
    "encode_npy",
    "encode_json_b64",
    "engine_complete_network",
    "engine_complete_delaunay",
)


def _args(model: Path, out: Path) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    return parser.parse_args(
        ["--model", str(model), "--out", str(out), "--quick", "--threads", "1", "--workers", "1"]
    )


def test_quick_suite_writes_positive_numbers(tiny_model: Path, tmp_path: Path) -> None:
    assert bench.run(_args(tiny_model, tmp_path)) == 0
    res = json.loads((tmp_path / "bench.json").read_text())
    assert res["machine"]["cores_available"] >= 1 and res["machine"]["cpu_model"]
    assert len(res["machine"]["load_average"]) == 3
    assert set(res["stages"]) == {"50", "300", "1000"}
    for rows in res["stages"].values():
        for name in STAGES:
            assert rows[name]["n"] == 3 and rows[name]["median"] > 0, name
            assert rows[name]["p95"] >= rows[name]["median"], name
    # the tiny model is elementwise only: no counted op, 0 FLOPs
    assert res["flops"]["gflops"] == 0.0 and res["flops"]["by_op_gflops"] == {}
    assert all(v > 0 for v in res["matmul_gflops"].values())
    for name in ("rest_npy", "rest_json", "rest_npy_delaunay", "grpc", "grpc_delaunay"):
        assert res["e2e"][name]["median"] > 0 and res["e2e"][name]["n"] == 3, name
    load = res["load"]
    assert load["saturating_clients"] >= 1
    assert set(load["levels"]) == {"1x", "2x", "4x", "4x_no_backoff"}
    for level in load["levels"].values():
        assert level["requests"] > 0 and level["error_rate"] == 0
        assert level["throughput_per_s"] > 0
    assert load["peak_rss_mb"] >= res["server"]["idle_rss_mb"] > 0
    statuses = [p["status"] for p in res["memory"]["probes"]]
    assert statuses == [200, 413]
    assert {t["target"] for t in res["targets"]} and all("met" in t for t in res["targets"])
    md = (tmp_path / "bench.md").read_text().splitlines()
    for name in STAGES:  # one table row per stage, with the measured median / p95 per count
        cells = [
            f"{_num(r[name]['median'])} / {_num(r[name]['p95'])}" for r in res["stages"].values()
        ]
        assert f"| {name} | " + " | ".join(cells) + " |" in md, name
    for name, row in res["e2e"].items():
        assert any(line.startswith(f"| {name} | {_num(row['median'])} | ") for line in md), name
    assert any(line.startswith("| target |") for line in md)
    assert any(f"{res['flops']['gflops']:.2f} GFLOPs per 640×480" in line for line in md)
    assert (tmp_path / "performance.md").read_text().startswith("## Performance")


def _num(value: float) -> str:
    """A number as the bench tables print it (2 decimals below 100, else none)."""
    return f"{value:.2f}" if abs(value) < 100 else f"{value:.0f}"


def shape_inference_gflops(model: Path, size: tuple[int, int]) -> dict[str, float]:
    """GFLOPs by op of Conv / ConvTranspose / DeformConv (2 per multiply-add) from the graph
    alone: weight shapes from the initializers, output shapes from onnx shape inference with
    the inputs fixed at (1, 1, H, W). Independent of ONNX Runtime and of the bench code."""
    onnx = pytest.importorskip("onnx")
    m = onnx.load(str(model))
    for value in m.graph.input:
        for dim, n in zip(value.type.tensor_type.shape.dim, (1, 1, *size), strict=True):
            dim.ClearField("dim_param")
            dim.dim_value = n
    inferred = onnx.shape_inference.infer_shapes(m, data_prop=True)
    shapes = {
        v.name: [d.dim_value for d in v.type.tensor_type.shape.dim]
        for v in [*inferred.graph.value_info, *inferred.graph.output]
    }
    weights = {t.name: list(t.dims) for t in m.graph.initializer}
    out: dict[str, float] = {}
    for node in inferred.graph.node:
        if node.op_type in ("Conv", "ConvTranspose", "DeformConv"):
            w = weights[node.input[1]]
            scattered = node.op_type == "ConvTranspose"  # each input pixel scatters a kernel
            pixels = prod(shapes[node.input[0] if scattered else node.output[0]])
            out[node.op_type] = out.get(node.op_type, 0.0) + 2.0 * pixels * prod(w[1:]) / 1e9
    return out


def test_bundled_model_flops_match_an_independent_count() -> None:
    from celldepth.bench.flops import count_flops
    from celldepth.settings import BUNDLED_MODEL

    rng = np.random.default_rng(0)
    feeds = {k: rng.random((1, 1, 480, 640), dtype=np.float32) for k in INPUT_NAMES}
    measured = count_flops(BUNDLED_MODEL, feeds)
    expected = shape_inference_gflops(BUNDLED_MODEL, (480, 640))
    assert set(measured["by_op_gflops"]) == set(expected) == {"Conv", "ConvTranspose", "DeformConv"}
    for op, value in expected.items():
        assert measured["by_op_gflops"][op] == pytest.approx(value, rel=1e-3, abs=1e-4), op
    # the bundled width-24 network: ~3 GFLOPs per 640×480 frame (benchmarks/results/bench.md)
    assert 2.5 < measured["gflops"] < 3.5


def test_conv_flops_count_multiply_adds() -> None:
    # 3×3 conv, 4 -> 8 channels, 10×10 output: 8·10·10 outputs × 4·3·3 MACs × 2
    assert node_flops("Conv", [[1, 4, 10, 10], [8, 4, 3, 3]], [[1, 8, 10, 10]]) == 57600
    # 2×2 stride-2 transposed conv, 8 -> 4 channels, 5×5 -> 10×10
    flops = node_flops("ConvTranspose", [[1, 8, 5, 5], [8, 4, 2, 2]], [[1, 4, 10, 10]])
    assert flops == 2 * 8 * 25 * 16 == node_flops("ConvTranspose", [[1, 8, 5, 5]], [[1, 4, 10, 10]])
    assert node_flops("MatMul", [[2, 3, 5], [5, 7]], [[2, 3, 7]]) == 2 * 2 * 3 * 7 * 5
    assert node_flops("Relu", [[1, 4, 10, 10]], [[1, 4, 10, 10]]) == 0
    assert np.isfinite(node_flops("DeformConv", [[1, 4, 6, 6], [4, 4, 3, 3]], [[1, 4, 6, 6]]))


def test_targets_compare_measured_with_limits() -> None:
    from celldepth.bench.report import targets

    level = {"throughput_per_s": 18.0, "latency_ok_ms": {"p99": 200.0}}
    res = {
        "machine": {"cores_available": 2},
        "stages": {"300": {"onnx_inference": {"median": 60.0}, "global_fill": {"median": 3.0}}},
        "e2e": {"rest_npy": {"median": 80.0, "server_cpu_ms_per_request": 100.0}},
        "load": {
            "levels": {"1x": level, "4x": {**level, "time_to_429_ms": {"n": 5, "p99": 20.0}}},
            "peak_rss_mb": 400.0,
        },
    }
    rows = {t["target"].split(",")[0].split(" ≥")[0]: t for t in targets(res)}
    assert rows["ONNX inference 640×480"]["met"] is False
    assert rows["ONNX inference 640×480"]["gap"] == 10.0
    assert rows["global_fill at 300 contacts"]["met"] is True
    assert rows["gRPC median ≤ REST median"]["met"] is None  # no gRPC figure
    # 2 cores / 0.1 CPU-s = 20 req/s ideal; 0.9 × 20 = 18 ≤ 18 measured
    assert rows["saturated throughput"]["met"] is True
    assert rows["4× overload: admitted p99 ≤ 3 × unloaded median"]["met"] is True  # 200 ≤ 240
