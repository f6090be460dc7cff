"""Model cost from the ONNX graph and the machine's float32 matrix-multiply rate.

FLOPs are counted from the tensor shapes that ONNX Runtime reports in its profile of one
640×480 run with graph optimizations off (so the nodes are the exported ones): 2 per
multiply-add of Conv, ConvTranspose, DeformConv (its bilinear sampling not counted), MatMul
and Gemm. Everything else (elementwise, GatherElements, resize) is memory-bound and not
counted. The same profile at full optimization gives where inference time goes by op type.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from collections import defaultdict
from math import prod
from pathlib import Path
from typing import Any

import numpy as np

COUNTED = ("Conv", "FusedConv", "ConvTranspose", "DeformConv", "MatMul", "Gemm", "FusedMatMul")


def _shapes(entries: list[dict[str, list[int]]]) -> list[list[int]]:
    return [next(iter(e.values())) for e in entries]


def node_flops(op: str, inputs: list[list[int]], outputs: list[list[int]]) -> float:
    """FLOPs (2 per multiply-add) of one node from its input/output shapes; 0 if not counted."""
    if not inputs or not outputs:
        return 0.0
    out = outputs[0]
    if op in ("Conv", "FusedConv"):  # W: (Cout, Cin/g, kh, kw)
        return 2.0 * prod(out) * prod(inputs[1][1:])
    if op == "DeformConv":  # inputs X, W, offset[, B, mask]
        return 2.0 * prod(out) * prod(inputs[1][1:])
    if op == "ConvTranspose":  # W: (Cin, Cout/g, kh, kw); each input pixel scatters
        if len(inputs) > 1:
            return 2.0 * prod(inputs[0]) * prod(inputs[1][1:])
        # ORT may omit the weight's shape: assume kernel == stride (the model's 2×2/2
        # upsampling), where every output pixel sums exactly Cin products
        return 2.0 * prod(out) * inputs[0][1]
    if op in ("MatMul", "FusedMatMul", "Gemm"):
        return 2.0 * prod(out) * inputs[0][-1]
    return 0.0


def profile_events(model: Path, feeds: dict[str, np.ndarray], optimized: bool) -> list[Any]:
    """Node events of ORT's profile of one run (after one warm-up run), single-threaded."""
    from celldepth.runtime.session import open_session

    with tempfile.TemporaryDirectory() as tmp:
        level = "all" if optimized else "disabled"
        session = open_session(model, 1, level=level, profile_prefix=Path(tmp) / "prof")
        session.run(None, feeds)
        session.run(None, feeds)
        path = session.end_profiling()
        events = json.loads(Path(path).read_text())
    nodes = [e for e in events if e.get("cat") == "Node" and "op_name" in e.get("args", {})]
    # keep the last run only: node names repeat once per run
    half = len(nodes) // 2
    return nodes[half:]


def count_flops(model: Path, feeds: dict[str, np.ndarray]) -> dict[str, Any]:
    """GFLOPs of one forward with ``feeds`` (by op type) from the unoptimized graph."""
    by_op: dict[str, float] = defaultdict(float)
    for e in profile_events(model, feeds, optimized=False):
        a = e["args"]
        op = a["op_name"]
        f = node_flops(op, _shapes(a.get("input_type_shape", [])), _shapes(a["output_type_shape"]))
        if f:
            by_op[op] += f
    total = sum(by_op.values())
    return {
        "gflops": round(total / 1e9, 4),
        "by_op_gflops": {k: round(v / 1e9, 4) for k, v in sorted(by_op.items())},
        "counted_ops": list(COUNTED),
        "method": "ORT profile shapes, optimizations off, 2 FLOPs per multiply-add",
    }


def time_by_op(model: Path, feeds: dict[str, np.ndarray], top: int = 8) -> list[dict[str, Any]]:
    """Share of single-thread ORT kernel time per op type at full optimization (a profile)."""
    by_op: dict[str, float] = defaultdict(float)
    for e in profile_events(model, feeds, optimized=True):
        by_op[e["args"]["op_name"]] += float(e.get("dur", 0))  # µs
    total = sum(by_op.values()) or 1.0
    rows = sorted(by_op.items(), key=lambda kv: -kv[1])[:top]
    return [{"op": op, "ms": round(us / 1000, 2), "share": round(us / total, 3)} for op, us in rows]


_MATMUL = """
import time, numpy as np
n = {n}
a = np.random.default_rng(0).random((n, n), dtype=np.float32)
b = np.random.default_rng(1).random((n, n), dtype=np.float32)
a @ b
best = 1e9
for _ in range({reps}):
    t = time.perf_counter(); a @ b; best = min(best, time.perf_counter() - t)
print(2 * n ** 3 / best / 1e9)
"""


def matmul_gflops(threads: int, n: int = 1024, reps: int = 10) -> float:
    """Best-of-``reps`` numpy float32 n×n matmul rate (GFLOP/s) in a subprocess whose BLAS
    uses ``threads`` threads."""
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = str(threads)
    code = _MATMUL.format(n=n, reps=reps)
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    return round(float(out.stdout.strip()), 1)


def flop_floor(gflops: float, rate_gflops: float, measured_ms: float) -> dict[str, float]:
    """The model's time at the matmul rate (ms) and how far the measured median is above it."""
    floor_ms = 1000.0 * gflops / rate_gflops if rate_gflops > 0 else float("nan")
    return {
        "floor_ms": round(floor_ms, 2),
        "measured_ms": round(measured_ms, 2),
        "ratio_to_floor": round(measured_ms / floor_ms, 2) if floor_ms > 0 else float("nan"),
        "achieved_gflops_per_s": round(gflops / (measured_ms / 1000.0), 1),
    }
