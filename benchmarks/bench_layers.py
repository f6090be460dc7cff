"""Layer costs and properties behind three design choices of the network, on ONNX Runtime (CPU).

Every graph is exported (or built with onnx.helper) here and run by onnxruntime with one
intra-op thread, graph optimization "all", no spinning; torch runs with one thread too.

- nspn: 6 NSPN steps at 160×120 (the bundled model's NSPN scale for a 640×480 frame) in the
  project's formulation (celldepth.training.modeling.nspn: bilinear footprints computed once, one
  GatherElements per step) against the same steps as one ONNX DeformConv per step (all-ones
  3×3 weight, the affinities and centre weight as its mask, the same offsets), which
  recomputes the bilinear footprint every step; plus the whole NSPN module (head included).
- growth: a ±1 checkerboard through 18 steps under random guidance (the head's 25 outputs drawn
  N(0, 1)), with NLSPN's signed affinities tanh(a)/γ and with the project's (1 + tanh(a))/(2γ),
  both through the same footprint, confidence and normalization; min, max and max |value|
  after the steps.
- upsample: the decoder's ConvTranspose2d at the bundled width for a 640×480 frame, kernel 2
  stride 2 against kernel 4 stride 2 padding 1: multiply-adds and median time per level.

    python benchmarks/bench_layers.py [--runs 30] [--draws 3] [--seed 0] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import torch
from torch import Tensor, nn

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.layer_graphs import (
    OPSET,
    RAW_CH,
    STEP_INPUTS,
    Steps,
    as_feeds,
    deform_steps_graph,
    export_bytes,
    identity_nspn,
    signed_coefficients,
    step_feeds,
)
from celldepth.bench.common import loadavg, machine, time_ms
from celldepth.bench.flops import node_flops
from celldepth.runtime.session import open_session
from celldepth.training.fields import options_argv
from celldepth.training.modeling.model import channels
from celldepth.training.modeling.nspn import NEIGHBOURS, NSPN

NSPN_HW = (120, 160)  # 640×480 at nspn_scale 4
FRAME_HW = (480, 640)
RANGE_TOL = 1e-5  # float32 rounding of a convex combination of values in [-1, 1]


def _timed(model: bytes, feeds: dict[str, np.ndarray], runs: int) -> tuple[dict, np.ndarray]:
    session = open_session(model, 1)

    def run() -> list[np.ndarray]:
        return session.run(None, feeds)

    return time_ms(run, runs), run()[0]


def _ops(model: bytes, op: str) -> int:
    return sum(n.op_type == op for n in onnx.load_from_string(model).graph.node)


def bench_nspn(
    rng: np.random.Generator, runs: int, width: int, iterations: int = 6
) -> dict[str, Any]:
    """6 steps at 160×120: GatherElements (project) vs DeformConv; the whole module too."""
    h, w = NSPN_HW
    raw = torch.from_numpy(rng.standard_normal((1, RAW_CH, h, w)).astype(np.float32))
    init = torch.from_numpy(rng.uniform(0.0, 6.0, (1, 1, h, w)).astype(np.float32))
    with torch.no_grad():
        _, aff, centre = identity_nspn().coefficients(raw)
    feeds = step_feeds(raw, aff, centre, init, rng)
    args = tuple(torch.from_numpy(feeds["gather"][n]) for n in STEP_INPUTS)
    gather = export_bytes(Steps(iterations), args, STEP_INPUTS)
    deform = deform_steps_graph(h, w, iterations)
    t_gather, out_gather = _timed(gather, feeds["gather"], runs)
    t_deform, out_deform = _timed(deform, feeds["deform"], runs)
    guide = torch.randn(1, channels(width)[1], h, w)  # decoder features at 1/4
    names = ["init", "guide", "sparse", "weight"]
    module_args = (init, guide, args[1], args[2])
    module = export_bytes(NSPN(guide.shape[1], iterations), module_args, names)
    t_module, _ = _timed(module, as_feeds(names, module_args), runs)
    return {
        "height": h,
        "width": w,
        "iterations": iterations,
        "gather_elements_ms": t_gather,
        "deform_conv_ms": t_deform,
        "nspn_module_ms": t_module,
        "speedup_median": round(t_deform["median"] / t_gather["median"], 2),
        "speedup_cpu_median": round(t_deform["cpu_median"] / t_gather["cpu_median"], 2),
        "max_abs_diff_um": float(np.abs(out_gather - out_deform).max()),
        "graph_ops": {
            "GatherElements": _ops(gather, "GatherElements"),
            "DeformConv": _ops(deform, "DeformConv"),
        },
    }


def _checkerboard(h: int, w: int) -> Tensor:
    yy, xx = np.mgrid[0:h, 0:w]
    return torch.from_numpy(np.where((yy + xx) % 2 == 0, 1.0, -1.0).astype(np.float32)).view(
        1, 1, h, w
    )


def bench_growth(rng: np.random.Generator, draws: int, steps: int = 18) -> dict[str, Any]:
    """A ±1 checkerboard through ``steps`` steps (no contacts), per random guidance draw:
    min, max and max |value| with signed and with non-negative affinities."""
    h, w = NSPN_HW
    init = _checkerboard(h, w)
    zero = torch.zeros_like(init)
    args = (
        init,
        zero,
        zero,
        torch.zeros(1, 16, h, w),
        torch.zeros(1, 8, h * w),
        zero.view(1, 1, -1),
    )
    session = open_session(export_bytes(Steps(steps), args, STEP_INPUTS), 1)
    net, results = identity_nspn(), []
    for _ in range(draws):
        raw = torch.from_numpy(rng.standard_normal((1, RAW_CH, h, w)).astype(np.float32))
        draw = {}
        for name, coefficients in (("signed", signed_coefficients), ("nonneg", NSPN.coefficients)):
            with torch.no_grad():
                _, aff, centre = coefficients(net, raw)
            feeds = [init, zero, zero, raw[:, : 2 * NEIGHBOURS], aff, centre]
            d = session.run(None, as_feeds(STEP_INPUTS, feeds))[0]
            draw[name] = {"min": float(d.min()), "max": float(d.max())}
            draw[name]["max_abs"] = max(-draw[name]["min"], draw[name]["max"])
        results.append(draw)
    lo, hi = -1.0 - RANGE_TOL, 1.0 + RANGE_TOL
    return {
        "steps": steps,
        "height": h,
        "width": w,
        "initial_range": [-1.0, 1.0],
        "signed_max_abs": [r["signed"]["max_abs"] for r in results],
        "nonneg_max_abs": [r["nonneg"]["max_abs"] for r in results],
        "nonneg_within_initial_range": all(
            lo <= r["nonneg"]["min"] and r["nonneg"]["max"] <= hi for r in results
        ),
        "draws": results,
    }


def _upsample(cin: int, cout: int, hw: tuple[int, int], kernel: int, runs: int) -> dict:
    torch.manual_seed(0)
    conv = nn.ConvTranspose2d(cin, cout, kernel, 2, (kernel - 2) // 2, bias=False)
    x = torch.randn(1, cin, *hw)
    model = export_bytes(conv, (x,), ["x"])
    t, out = _timed(model, {"x": x.numpy()}, runs)
    macs = node_flops("ConvTranspose", [list(x.shape), list(conv.weight.shape)], [[1]]) / 2
    return {"kernel": kernel, "out_hw": list(out.shape[-2:]), "macs": int(macs), "ms": t}


def bench_upsample(width: int, runs: int) -> dict[str, Any]:
    """The decoder's three ConvTranspose2d (1/16→1/8, 1/8→1/4, 1/4→1/2) at 640×480."""
    c1, c2, c3, c4 = channels(width)
    levels = []
    for scale, (cin, cout) in ((16, (c4, c3)), (8, (c3, c2)), (4, (c2, c1))):
        hw = (FRAME_HW[0] // scale, FRAME_HW[1] // scale)
        k2, k4 = (_upsample(cin, cout, hw, k, runs) for k in (2, 4))
        levels.append(
            {
                "in_ch": cin,
                "out_ch": cout,
                "in_hw": list(hw),
                "k2": k2,
                "k4": k4,
                "mac_ratio": round(k4["macs"] / k2["macs"], 2),
                "time_ratio": round(k4["ms"]["median"] / k2["ms"]["median"], 2),
            }
        )
    total = {k: sum(lv[k]["ms"]["median"] for lv in levels) for k in ("k2", "k4")}
    return {
        "width": width,
        "frame_hw": list(FRAME_HW),
        "levels": levels,
        "total_median_ms": {k: round(v, 3) for k, v in total.items()},
        "total_time_ratio": round(total["k4"] / total["k2"], 2),
    }


def print_tables(res: dict[str, Any]) -> None:
    n, g, u = res["nspn"], res["growth"], res["upsample"]
    print(f"| NSPN, {n['iterations']} steps at {n['width']}×{n['height']} | median ms | CPU ms |")
    print("|---|---:|---:|")
    for label, key in (
        ("GatherElements (project)", "gather_elements_ms"),
        ("DeformConv, all-ones 3×3", "deform_conv_ms"),
        ("whole NSPN module (GatherElements)", "nspn_module_ms"),
    ):
        print(f"| {label} | {n[key]['median']:.2f} | {n[key]['cpu_median']:.2f} |")
    print(
        f"DeformConv / GatherElements: {n['speedup_median']}× (max diff {n['max_abs_diff_um']:.1e})"
    )
    print(f"\n| checkerboard ±1, {g['steps']} steps | max abs per draw |")
    print("|---|---|")
    print(f"| signed tanh/γ (NLSPN) | {', '.join(f'{v:.3g}' for v in g['signed_max_abs'])} |")
    print(f"| non-negative (project) | {', '.join(f'{v:.3g}' for v in g['nonneg_max_abs'])} |")
    print(f"non-negative within initial range: {g['nonneg_within_initial_range']}")
    print("\n| ConvTranspose2d at 640×480 | in | MACs k2 / k4 | median ms k2 / k4 | time ratio |")
    print("|---|---|---:|---:|---:|")
    for lv in u["levels"]:
        k2, k4 = lv["k2"], lv["k4"]
        print(
            f"| {lv['in_ch']}→{lv['out_ch']} | {lv['in_hw'][1]}×{lv['in_hw'][0]} | "
            f"{k2['macs'] / 1e6:.1f}M / {k4['macs'] / 1e6:.1f}M | "
            f"{k2['ms']['median']:.3f} / {k4['ms']['median']:.3f} | {lv['time_ratio']}× |"
        )
    print(f"total: {u['total_median_ms']} ms, ratio {u['total_time_ratio']}×")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=30, help="timed runs per graph")
    parser.add_argument("--draws", type=int, default=3, help="random guidance draws (growth)")
    parser.add_argument("--width", type=int, default=24, help="network width (bundled: 24)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, help="also write the results here")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    load_before = loadavg()
    given = options_argv(parser, args)  # the options that differ from the defaults
    res: dict[str, Any] = {
        "command": shlex.join(["python", "benchmarks/bench_layers.py", *given]),
        "seed": args.seed,
        "runs": args.runs,
        "settings": {
            "ort_intra_op_threads": 1,
            "ort_inter_op_threads": 1,
            "ort_graph_optimization": "all",
            "ort_spinning": False,
            "torch_threads": torch.get_num_threads(),
            "opset": OPSET,
            "torch": torch.__version__,
        },
        "machine": machine(),
        "nspn": bench_nspn(rng, args.runs, args.width),
        "growth": bench_growth(rng, args.draws),
        "upsample": bench_upsample(args.width, args.runs),
        "load_average_before": load_before,
        "load_average_after": loadavg(),
    }
    print_tables(res)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
