"""`celldepth bench`: stage timings, model cost, one-client latency and load on this machine.

Writes ``OUT/bench.json`` and ``OUT/bench.md`` (the README's Performance section is made
from bench.md). Service-side only: no torch. ``make bench`` first runs
benchmarks/bench_torch_vs_ort.py (when torch is importable) and bench_global_fill.py, whose
JSON files in OUT are folded in when present.

    celldepth bench [--model M.onnx] [--out benchmarks/results] [--quick]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from celldepth.settings import BUNDLED_MODEL, Settings, available_cores

if TYPE_CHECKING:
    from celldepth.bench.common import Frame

SECTIONS = ("stages", "flops", "levers", "e2e", "load", "memory")


def add_arguments(p: argparse.ArgumentParser) -> None:
    defaults = Settings.model_fields
    p.add_argument("--model", type=Path, default=BUNDLED_MODEL, help="ONNX model to benchmark")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results"), help="output folder")
    p.add_argument("--quick", action="store_true", help="minimal run counts (smoke test)")
    p.add_argument("--runs", type=int, help="timed runs per stage / latency (default 30)")
    p.add_argument("--threads", type=int, default=available_cores(), help="ORT intra-op threads")
    p.add_argument(
        "--workers", type=int, default=defaults["workers"].default, help="server workers"
    )
    p.add_argument("--queue-size", type=int, help="server admission limit (default: workers)")
    p.add_argument("--load-duration-s", type=float, help="seconds per load level (default 15)")
    p.add_argument("--load-max-requests", type=int, help="requests per load level (default 3000)")
    p.add_argument("--max-pixels", type=int, default=defaults["max_pixels"].default)
    p.add_argument("--skip", nargs="*", default=[], choices=SECTIONS, help="sections to skip")


def _plan(args: argparse.Namespace) -> dict[str, Any]:
    quick = args.quick
    return {
        "runs": args.runs or (3 if quick else 30),
        "threads": args.threads,
        "workers": args.workers,
        "queue_size": args.queue_size or args.workers,
        "load_duration_s": args.load_duration_s or (0.5 if quick else 15.0),
        "load_max_requests": args.load_max_requests or (8 if quick else 3000),
        "load_max_clients": 2 if quick else 6,
        "max_pixels": args.max_pixels if not quick else min(args.max_pixels, 640 * 480),
        "quick": quick,
    }


def _timed_section(res: dict[str, Any], name: str, fn: Callable[[], object]) -> None:
    from celldepth.bench.common import loadavg

    before, t0 = loadavg(), time.perf_counter()
    print(f"bench: {name} (load {before}) ...", file=sys.stderr, flush=True)
    res[name] = fn()
    res.setdefault("sections", {})[name] = {
        "seconds": round(time.perf_counter() - t0, 1),
        "load_average_before": before,
        "load_average_after": loadavg(),
    }


def _card_gflops(meta: dict[str, Any]) -> float | None:
    """A GFLOPs figure the model card states (any key containing 'gflop', one level deep)."""
    for source in (meta, *(v for v in meta.values() if isinstance(v, dict))):
        for key, value in source.items():
            if "gflop" in key.lower() and isinstance(value, int | float):
                return value
    return None


def _in_process(res: dict[str, Any], model: Path, cfg: dict[str, Any], skip: list[str]) -> None:
    from celldepth.bench import flops as bench_flops
    from celldepth.bench import stages as bench_stages

    engine = bench_stages.make_engine(model, cfg["threads"])
    card = engine.model.card
    assert card is not None
    res["model"] = {"path": str(model), "name": card.name, "version": card.version}
    res["model"]["sha256"] = card.sha256
    res["model"]["tta"] = engine.model.tta
    res["model"]["card_gflops"] = _card_gflops(card.metadata)
    runs = cfg["runs"]
    if "stages" not in skip:
        _timed_section(res, "stages", lambda: bench_stages.stage_timings(engine, runs))
    engine.shutdown(1.0)
    if "flops" not in skip:
        feeds = bench_stages.feeds_640x480()
        _timed_section(res, "flops", lambda: bench_flops.count_flops(model, feeds))
        res["ort_time_by_op"] = bench_flops.time_by_op(model, feeds)
        res["matmul_gflops"] = {
            str(k): bench_flops.matmul_gflops(k, reps=3 if cfg["quick"] else 10)
            for k in sorted({1, cfg["threads"]})
        }
        infer = res.get("stages", {}).get("300", {}).get("onnx_inference", {}).get("median")
        rate = max(res["matmul_gflops"].values())  # contention can make 2 threads slower
        if infer:
            res["flop_floor"] = bench_flops.flop_floor(res["flops"]["gflops"], rate, infer)
    if "levers" not in skip:
        _timed_section(
            res,
            "levers",
            lambda: {
                "ort_options": bench_stages.inference_variants(model, runs),
                "concurrent_callers": bench_stages.concurrent_inference(model, max(runs, 4)),
            },
        )


def _served(res: dict[str, Any], model: Path, cfg: dict[str, Any], skip: list[str]) -> None:
    from celldepth.bench import load as bench_load
    from celldepth.bench import server as bench_server
    from celldepth.bench.common import synthetic_frame

    frame = synthetic_frame(300)
    server = bench_server.ServerProcess(
        model, cfg["workers"], cfg["threads"], cfg["queue_size"], cfg["max_pixels"]
    )
    with server:
        res["server"] = {"flags": server.flags, "idle_rss_mb": server.rss_mb()}
        if "e2e" not in skip:
            _timed_section(res, "e2e", lambda: bench_server.one_client(server, frame, cfg["runs"]))
        if "load" not in skip:
            _timed_section(
                res,
                "load",
                lambda: bench_load.load_test(
                    server,
                    frame,
                    cfg["load_duration_s"],
                    cfg["load_max_requests"],
                    cfg["load_max_clients"],
                    cfg["workers"],
                ),
            )
        if "memory" not in skip:
            _timed_section(
                res, "memory", lambda: bench_server.memory_probe(server, cfg["max_pixels"])
            )
    if "load" not in skip:
        _timed_section(
            res, "overload_other_queues", lambda: _overload_other_queues(res, model, cfg, frame)
        )


def _overload_other_queues(
    res: dict[str, Any], model: Path, cfg: dict[str, Any], frame: Frame
) -> list[dict[str, Any]]:
    """The 4× level again against servers with other admission limits: 2 × workers and the
    default queue_size (what the admission limit does to admitted latency under overload)."""
    from celldepth.bench import load as bench_load
    from celldepth.bench import server as bench_server

    clients = 4 * res["load"]["saturating_clients"]
    queues = [2 * cfg["workers"], Settings.model_fields["queue_size"].default]
    rows = []
    for queue in sorted(set(queues) - {cfg["queue_size"]}):
        server = bench_server.ServerProcess(
            model, cfg["workers"], cfg["threads"], queue, cfg["max_pixels"]
        )
        with server:
            level = bench_load.run_level(
                server, frame, clients, cfg["load_duration_s"], cfg["load_max_requests"]
            )
        rows.append({"queue_size": queue, **level})
    return rows


def _fold_in(res: dict[str, Any], out: Path) -> None:
    """Results of the torch and global_fill scripts of ``make bench``, when present."""
    for key, name in (("torch_vs_ort", "torch_vs_ort.json"), ("global_fill", "global_fill.json")):
        path = out / name
        if path.is_file():
            res[key] = json.loads(path.read_text())


def run(args: argparse.Namespace) -> int:
    from celldepth.bench.common import loadavg, machine
    from celldepth.bench.markdown import markdown, readme_section
    from celldepth.bench.report import targets

    if not args.model.is_file():
        print(
            f"celldepth bench: no model at {args.model}; pass --model "
            "(python benchmarks/random_model.py exports a random one of the same cost)",
            file=sys.stderr,
        )
        return 2
    cfg = _plan(args)
    res: dict[str, Any] = {"schema": 1, "machine": machine(), "config": cfg}
    _in_process(res, args.model, cfg, args.skip)
    _served(res, args.model, cfg, args.skip)
    _fold_in(res, args.out)
    res["targets"] = targets(res)
    res["load_average_end"] = loadavg()
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench.json").write_text(json.dumps(res, indent=1) + "\n")
    (args.out / "bench.md").write_text(markdown(res))
    (args.out / "performance.md").write_text(readme_section(res))
    print(markdown(res))
    return 0
