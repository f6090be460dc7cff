"""A training step against this machine's FLOP floor: FLOPs, time, where the time goes.

``python benchmarks/train_step.py [--threads 1 2] [--steps 10] [--warmup 3] [--impl both]
[--model-config FILE] [--seed 0] [--out benchmarks/results/train_step.json]``

The step is :func:`celldepth.training.loop.trainer.train_step` (forward, the weak-supervision
loss, backward, gradient clipping, AdamW) of the network and loss of
training/configs/recipe.yaml (width 24, batch 8 crops of 256 px, NSPN 6 steps, σ head,
``tip_max`` contacts), or of the network of ``--model-config`` (a JSON model_config, as a
checkpoint stores it), on one seeded synthetic batch (benchmarks/train_step_setup.py).

- FLOPs: ``torch.utils.flop_counter.FlopCounterMode`` over the forward with its loss, and over
  the whole step (backward = step − forward); 2 per multiply-add. It counts matmuls and
  convolutions only: the deformable convs' and NSPN's bilinear sampling, grid_sample and the
  elementwise ops are not counted, and their multiply-adds are estimated apart
  (``uncounted_estimate``).
- Floor: float32 ``torch.mm`` of two 2048² matrices, median rate over repeated runs at each
  thread count (and a 3×3 conv2d's forward + backward rate for reference); floor time = step
  FLOPs / that rate.
- Time: ``--impl new`` (the code as it is), ``old`` (the reference implementations the fast
  paths replaced: train_step_setup.reference_paths and default_layout) or ``both``, the same
  weights; with both the variants take turns step by step, so a shared machine's load drift
  hits both alike. Median wall and process-CPU seconds per step after ``--warmup`` steps; also
  the step with point contacts (the loss without ``tip_max``), to price that loss op.
- Where (benchmarks/train_step_where.py): torch.profiler's top ops by self time, the aten ops
  by their own CPU time, and each part of the network (its top-level modules, every deformable
  conv and SPP block) alone, forward + backward on the inputs it gets in the step.
"""

from __future__ import annotations

import argparse
import json
import shlex
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # run as a script from a checkout
    sys.path.insert(0, str(ROOT))

from benchmarks.train_step_setup import (  # noqa: E402
    BenchRunner,
    bench_config,
    default_layout,
    reference_paths,
    synthetic_batch,
)
from benchmarks.train_step_where import cpu_ops, part_times, top_ops  # noqa: E402
from celldepth.bench.common import machine, stats  # noqa: E402
from celldepth.bench.server import take_turns  # noqa: E402
from celldepth.training.fields import options_argv  # noqa: E402
from celldepth.training.loop.trainer import train_step  # noqa: E402
from celldepth.training.modeling.deform import DeformConv2d  # noqa: E402
from celldepth.training.modeling.nspn import NEIGHBOURS, NSPN  # noqa: E402

Batch = dict[str, torch.Tensor]
MM_N = 2048


def step_fn(r: BenchRunner, batch: Batch, old: bool) -> Callable[[], None]:
    """One optimizer step of ``r`` on ``batch`` (on the reference paths when ``old``)."""

    def run() -> None:
        if old:
            with reference_paths():
                train_step(r, batch)
        else:
            train_step(r, batch)

    return run


def sgemm_gflops(threads: int, seconds: float = 3.0) -> dict[str, float]:
    """float32 torch.mm of two MM_N² matrices at ``threads`` threads, repeats of about 0.2 s
    for ``seconds``: median and best rate per wall second, and the median per CPU second of
    this process (all its threads), GFLOP/s."""
    torch.set_num_threads(threads)
    gen = torch.Generator().manual_seed(0)
    a, b = torch.rand(MM_N, MM_N, generator=gen), torch.rand(MM_N, MM_N, generator=gen)
    c = torch.mm(a, b)
    t0 = time.perf_counter()
    torch.mm(a, b, out=c)
    reps = max(1, round(0.2 / (time.perf_counter() - t0)))
    wall: list[float] = []
    cpu: list[float] = []
    end = time.perf_counter() + seconds
    while time.perf_counter() < end or len(wall) < 5:
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(reps):
            torch.mm(a, b, out=c)
        flop = 2 * MM_N**3 * reps / 1e9
        wall.append(flop / (time.perf_counter() - t0))
        cpu.append(flop / max(time.process_time() - c0, 1e-9))
    return {
        "median": round(statistics.median(wall), 1),
        "best": round(max(wall), 1),
        "per_cpu_s": round(statistics.median(cpu), 1),
    }


def conv_gflops(threads: int, runs: int = 10) -> float:
    """A 3×3 conv2d 24→24 channels on (8, 24, 64, 64), forward + backward: GFLOP/s (median)."""
    torch.set_num_threads(threads)
    gen = torch.Generator().manual_seed(0)
    x = torch.rand(8, 24, 64, 64, generator=gen).contiguous(memory_format=torch.channels_last)
    w = torch.rand(24, 24, 3, 3, generator=gen).contiguous(memory_format=torch.channels_last)
    x.requires_grad_(True)
    w.requires_grad_(True)

    def run() -> None:
        F.conv2d(x, w, padding=1).sum().backward()

    with FlopCounterMode(display=False) as fc:
        run()
    times = []
    for i in range(runs + 2):
        t0 = time.perf_counter()
        run()
        if i >= 2:
            times.append(time.perf_counter() - t0)
    return round(fc.get_total_flops() / statistics.median(times) / 1e9, 1)


def count_flops(r: BenchRunner, batch: Batch) -> dict[str, Any]:
    """FLOPs of the forward with its loss and of the whole step (GFLOP); the forward's by
    top-level module."""
    from celldepth.training.loop.losses import weak_supervision_loss

    with FlopCounterMode(display=False) as fwd:
        out = r.net.train()(batch["image"], batch["sparse"], batch["weight"], batch["fill"])
        weak_supervision_loss(out, batch, r.weights)
    with FlopCounterMode(display=False) as step:
        train_step(r, batch)
    top = {n for n, _ in r.net.named_children()}
    by_module = {  # the counter's module names are "<root class>.<child>[.…]"
        name.split(".", 1)[-1]: round(sum(ops.values()) / 1e9, 3)
        for name, ops in fwd.get_flop_counts().items()
        if name.split(".", 1)[-1] in top
    }
    total, forward = step.get_total_flops() / 1e9, fwd.get_total_flops() / 1e9
    return {
        "forward": round(forward, 3),
        "backward": round(total - forward, 3),
        "step": round(total, 3),
        "forward_by_module": by_module,
    }


def uncounted_estimate(r: BenchRunner, batch: Batch) -> dict[str, float]:
    """Multiply-add FLOPs FlopCounterMode misses (GFLOP per step): bilinear sampling in the
    deformable convs (4 corners + the mask per sample, forward; backward ≈ 2× forward) and the
    NSPN steps (32 corner weights + the centre per pixel and step, forward; backward ≈ 2×)."""
    shapes: dict[str, tuple[int, ...]] = {}

    def grab(name: str) -> Callable[[nn.Module, tuple[Any, ...]], None]:
        def keep(m: nn.Module, args: tuple[Any, ...]) -> None:  # a pre-hook returning None
            shapes.setdefault(name, tuple(args[1 if name == "nspn" else 0].shape))

        return keep

    hooks = [
        m.register_forward_pre_hook(grab("nspn" if isinstance(m, NSPN) else n))
        for n, m in r.net.named_modules()
        if isinstance(m, DeformConv2d | NSPN)
    ]
    with torch.no_grad():
        r.net(batch["image"], batch["sparse"], batch["weight"], batch["fill"])
    for handle in hooks:
        handle.remove()
    deform_f = nspn_f = 0.0
    for name, (b, c, rows, cols) in shapes.items():
        if name == "nspn":
            steps = r.net.nspn.iterations if isinstance(r.net.nspn, NSPN) else 0
            nspn_f = 3 * 2 * (4 * NEIGHBOURS + 1) * b * rows * cols * steps
        else:
            deform_f += 3 * 2 * 5 * b * c * 9 * rows * cols
    return {"deform_sampling": round(deform_f / 1e9, 4), "nspn_steps": round(nspn_f / 1e9, 4)}


def runners(args: argparse.Namespace) -> dict[str, BenchRunner]:
    """The variants timed: same seed, so the same initial weights."""
    cfg = bench_config(args.batch, args.crop)
    model_config = json.loads(args.model_config.read_text()) if args.model_config else None
    made: dict[str, BenchRunner] = {}
    names = ["old", "new"] if args.impl == "both" else [args.impl]
    for name in [*names, "new+point"]:
        torch.manual_seed(args.seed)
        variant = replace(cfg, contact_model="point") if name == "new+point" else cfg
        made[name] = BenchRunner(variant, model_config)
        if name == "old":
            default_layout(made[name].model)
    return made


def time_steps(
    variants: dict[str, BenchRunner], batch: Batch, threads: int, steps: int, warmup: int
) -> dict[str, dict[str, Any]]:
    """Median wall and CPU s per step of each variant at ``threads``, variants in turns."""
    torch.set_num_threads(threads)
    fns = {name: step_fn(r, batch, name == "old") for name, r in variants.items()}
    cpu_times: dict[str, list[float]] = {name: [] for name in fns}

    def timed(name: str) -> Any:
        def run() -> None:
            c0 = time.process_time()
            fns[name]()
            cpu_times[name].append(time.process_time() - c0)

        return run

    wall, _ = take_turns({n: timed(n) for n in fns}, steps, warmup)
    return {
        name: {
            "wall_s": round(statistics.median(wall[name]) / 1000, 4),
            "cpu_s": round(statistics.median(cpu_times[name][warmup:]), 4),
            "wall_ms": stats(wall[name]),
        }
        for name in fns
    }


def measure(args: argparse.Namespace) -> dict[str, Any]:
    variants = runners(args)
    main = variants["new"] if "new" in variants else variants["old"]
    batch = synthetic_batch(main.cfg, args.seed)
    torch.set_num_threads(1)
    res: dict[str, Any] = {"machine": machine(), "model_config": main.model_config}
    res["batch"] = {
        "maps": list(batch["image"].shape),
        "input_contacts": batch["input_mask"].sum(1).tolist(),
        "held_contacts": batch["held_mask"].sum(1).tolist(),
    }
    res["gflops"] = count_flops(main, batch)
    res["gflops_uncounted_estimate"] = uncounted_estimate(main, batch)
    res["sgemm_gflops"], res["conv3x3_gflops"], res["steps"] = {}, {}, {}
    for t in args.threads:
        res["sgemm_gflops"][str(t)] = sgemm_gflops(t)
        res["conv3x3_gflops"][str(t)] = conv_gflops(t)
        res["steps"][str(t)] = time_steps(variants, batch, t, args.steps, args.warmup)
    res["floor"] = floor(res)
    torch.set_num_threads(1)
    timed = [n for n in variants if n != "new+point"]
    res["top_ops_1_thread"] = {
        n: top_ops(step_fn(variants[n], batch, n == "old"), args.profile_steps) for n in timed
    }
    res["cpu_ops_1_thread"] = {
        n: cpu_ops(step_fn(variants[n], batch, n == "old"), args.profile_steps) for n in timed
    }
    res["parts_ms_1_thread"] = {
        n: part_times(variants[n], batch, n == "old", args.part_runs) for n in timed
    }
    return res


def floor(res: dict[str, Any]) -> dict[str, Any]:
    """Floor time = step GFLOP / sgemm median rate (s per step, wall) and / sgemm rate per CPU
    second (CPU s per step: on a shared machine both sides lose alike), and each variant's
    ratios to them."""
    out: dict[str, Any] = {}
    for t, rate in res["sgemm_gflops"].items():
        floor_s = res["gflops"]["step"] / rate["median"]
        floor_cpu_s = res["gflops"]["step"] / rate["per_cpu_s"]
        out[t] = {"floor_s": round(floor_s, 4), "floor_cpu_s": round(floor_cpu_s, 4)}
        for name, s in res["steps"][t].items():
            out[t][name] = {
                "wall_ratio": round(s["wall_s"] / floor_s, 2),
                "cpu_ratio": round(s["cpu_s"] / floor_cpu_s, 2),
            }
    return out


def report(res: dict[str, Any], command: str) -> str:
    """The printed summary."""
    g = res["gflops"]
    lines = [
        f"$ {command}",
        f"load average at start {res['machine']['load_average']}",
        f"step GFLOP (FlopCounterMode): forward {g['forward']}, backward {g['backward']}, "
        f"step {g['step']}; not counted, estimated: {res['gflops_uncounted_estimate']}",
        "",
        "| threads | sgemm GFLOP/s: wall median (best), per CPU s | conv3x3 f+b GFLOP/s "
        "| floor: wall s, CPU s | variant | wall s/step | CPU s/step | wall / floor "
        "| CPU / CPU floor |",
        "|---:|---:|---:|---:|---|---:|---:|---:|---:|",
    ]
    for t, variants in res["steps"].items():
        mm, fl = res["sgemm_gflops"][t], res["floor"][t]
        for name, s in variants.items():
            lines.append(
                f"| {t} | {mm['median']} ({mm['best']}), {mm['per_cpu_s']} "
                f"| {res['conv3x3_gflops'][t]} | {fl['floor_s']}, {fl['floor_cpu_s']} "
                f"| {name} | {s['wall_s']} | {s['cpu_s']} "
                f"| {fl[name]['wall_ratio']} | {fl[name]['cpu_ratio']} |"
            )
    for name, ops in res["top_ops_1_thread"].items():
        lines += ["", f"torch.profiler top ops, {name}, 1 thread (self ms/step, share):"]
        lines += [f"  {o['op']:<40} {o['ms_per_step']:9.1f} {o['share']:6.1%}" for o in ops]
    for name, ops in res["cpu_ops_1_thread"].items():
        lines += ["", f"aten ops by own CPU time, {name}, 1 thread (CPU ms/step, share):"]
        lines += [f"  {o['op']:<40} {o['cpu_ms_per_step']:9.1f} {o['share']:6.1%}" for o in ops]
    lines += [
        "",
        "parts alone, forward + backward, 1 thread (CPU ms): "
        + ", ".join(res["parts_ms_1_thread"]),
    ]
    names = list(res["parts_ms_1_thread"])
    for part in res["parts_ms_1_thread"][names[0]]:
        vals = "  ".join(
            f"{res['parts_ms_1_thread'][n].get(part, float('nan')):9.1f}" for n in names
        )
        lines.append(f"  {part:<28} {vals}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--steps", type=int, default=10, help="timed steps per variant and threads")
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--impl", choices=("both", "new", "old"), default="both")
    p.add_argument("--model-config", type=Path, help="JSON model_config of another network")
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--crop", type=int, default=256)
    p.add_argument("--profile-steps", type=int, default=2)
    p.add_argument("--part-runs", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/train_step.json"))
    args = p.parse_args(argv)
    res = measure(args)
    command = shlex.join(["python", "benchmarks/train_step.py", *options_argv(p, args)])
    res["command"] = command
    print(report(res, command))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
