"""Smoke test of `celldepth bench --quick` on the tiny test model: the JSON has every section
and its numbers are positive. Never compares timings with targets (that is the suite's job)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from service.bench import cli as bench
from service.bench.flops import node_flops
from service.bench.markdown import markdown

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
    assert res["flops"]["gflops"] >= 0  # the tiny model has no conv: 0 is right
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
    md = (tmp_path / "bench.md").read_text()
    assert md == markdown(res) and "| target |" in md
    assert (tmp_path / "performance.md").read_text().startswith("## Performance")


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
    from service.bench.report import targets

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
