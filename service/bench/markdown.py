"""bench.md and the README's Performance section, made from a bench result (bench.json)."""

from __future__ import annotations

from typing import Any

from celldepth.bench.report import e2e_table, fmt, get, load_table, stage_table, targets_table


def _header(res: dict[str, Any]) -> list[str]:
    m, cfg = res["machine"], res["config"]
    return [
        "# celldepth benchmark",
        "",
        f"Machine: {m['cpu_model']}, {m['cores_available']} cores available "
        f"({m['cores_machine']} on the machine), {m['memory_gb']} GB, flags "
        f"{', '.join(m['cpu_flags']) or 'none'}; onnxruntime {m['onnxruntime']}, "
        f"numpy {m['numpy']}. Started {m['started_utc']}, load average "
        f"{' '.join(map(str, m['load_average']))} (1/5/15 min) at start, "
        f"{' '.join(map(str, res.get('load_average_end', [])))} at the end.",
        f"Model: {res['model']['name']} {res['model']['version']} "
        f"({res['model']['sha256'][:12]}, test-time ensemble {res['model'].get('tta', 'none')}), "
        f"{cfg['threads']} ORT threads, "
        f"{cfg['workers']} workers; {cfg['runs']} runs per stage after warm-up.",
    ]


def _cost_lines(res: dict[str, Any]) -> list[str]:
    f, fl = res["flops"], res.get("flop_floor", {})
    out = [
        "",
        "## Model cost",
        "",
        f"- {f['gflops']:.2f} GFLOPs per 640×480 inference ({f['method']}): "
        + ", ".join(f"{k} {v:.2f}" for k, v in f["by_op_gflops"].items())
        + f"; the model card states {fmt(res['model'].get('card_gflops'))}",
        "- float32 numpy matmul (1024², best of runs), GFLOP/s by BLAS threads: "
        + ", ".join(f"{k} → {v}" for k, v in res["matmul_gflops"].items())
        + " (the floor uses the best)",
        f"- FLOP floor {fmt(fl.get('floor_ms'))} ms; measured "
        f"{fmt(fl.get('measured_ms'))} ms = {fmt(fl.get('ratio_to_floor'))}× the floor "
        f"({fmt(fl.get('achieved_gflops_per_s'))} GFLOP/s achieved)",
        "- ORT kernel time by op (1 thread, profile): "
        + ", ".join(f"{r['op']} {r['share']:.0%}" for r in res.get("ort_time_by_op", [])),
    ]
    for row in res.get("global_fill") or []:
        out.append(
            f"- global_fill {row['contacts']} {row['positions']} contacts: "
            f"{fmt(row['global_fill_ms'])} ms vs scipy LinearNDInterpolator "
            f"{fmt(row['linearnd_ms'])} ms (bench_global_fill.py)"
        )
    if res.get("torch_vs_ort"):
        t = res["torch_vs_ort"]
        out.append(
            f"- PyTorch eager {fmt(t.get('torch_median_ms'))} ms vs ORT "
            f"{fmt(t.get('ort_median_ms'))} ms ({t.get('threads')} threads, same network and "
            f"inputs): ORT is {fmt(t.get('speedup'))}× faster"
        )
    return out


def _lever_lines(levers: dict[str, Any]) -> list[str]:
    out = [
        "",
        "## ORT levers (inference at 640×480)",
        "",
        "| threads | optimization | spinning | median ms | p95 ms | CPU ms |",
        "|---:|---|---|---:|---:|---:|",
    ]
    for r in levers["ort_options"]:
        out.append(
            f"| {r['threads']} | {r['level']} | {r['spinning']} | {fmt(r['median'])} | "
            f"{fmt(r['p95'])} | {fmt(r['cpu_median'])} |"
        )
    out += ["", "| threads | spinning | concurrent callers | inferences/s | ms per inference |"]
    out.append("|---:|---|---:|---:|---:|")
    for r in levers["concurrent_callers"]:
        out.append(
            f"| {r['threads']} | {r['spinning']} | {r['callers']} | {fmt(r['per_s'])} | "
            f"{fmt(r['ms_per_run'])} |"
        )
    return out


def _memory_lines(res: dict[str, Any]) -> list[str]:
    out = ["", "## Memory", ""]
    out.append(f"- idle RSS after warm-up: {fmt(get(res, 'server', 'idle_rss_mb'))} MB")
    out.append(f"- peak RSS under load: {fmt(get(res, 'load', 'peak_rss_mb'))} MB")
    for p in res.get("memory", {}).get("probes", []):
        out.append(
            f"- {p['width']}×{p['height']} image: HTTP {p['status']} in {fmt(p['ms'])} ms, "
            f"peak RSS since start {fmt(p['peak_rss_mb'])} MB, RSS after "
            f"{fmt(p.get('rss_after_mb'))} MB"
        )
    return out


def markdown(res: dict[str, Any]) -> str:
    """bench.md: machine, targets, stages, cost, levers, one-client latency, load, memory."""
    out = [*_header(res), "", "## Targets", "", *targets_table(res["targets"])]
    if "stages" in res:
        out += ["", "## Stages at 640×480 (in process)", "", *stage_table(res["stages"])]
    if "flops" in res:
        out += _cost_lines(res)
    if "levers" in res:
        out += _lever_lines(res["levers"])
    if "e2e" in res:
        out += ["", "## End to end, one client (loopback)", "", *e2e_table(res["e2e"])]
    if "load" in res:
        load = res["load"]
        out += [
            "",
            f"## Load (REST, npy answers; server queue_size {res['config']['queue_size']}; "
            f"saturating concurrency {load['saturating_clients']}, sweep found "
            f"{load.get('saturating_clients_measured')})",
            "",
            *load_table(load, res.get("overload_other_queues") or []),
        ]
    if "server" in res or "memory" in res:
        out += _memory_lines(res)
    return "\n".join(out) + "\n"


def readme_section(res: dict[str, Any]) -> str:
    """The README's Performance section: machine, targets, the 300-contact path, load, memory."""
    m, cfg = res["machine"], res["config"]
    st = res.get("stages", {}).get("300", {})
    path = ", ".join(
        f"{name} {fmt(st[name]['median'])}"
        for name in ("decode_png", "validate", "normalize", "local_spread", "global_fill")
        if name in st
    )
    out = [
        "## Performance",
        "",
        f"Measured by `make bench` (`celldepth bench`) on {m['cpu_model']}, "
        f"{m['cores_available']} cores, load average {' '.join(map(str, m['load_average']))} "
        f"at start and {' '.join(map(str, res.get('load_average_end', [])))} at the end "
        "(the machine is shared; bench.json has it per section); "
        f"model {res['model']['name']} {res['model']['version']} "
        f"(test-time ensemble {res['model'].get('tta', 'none')}), {cfg['threads']} ORT threads, "
        f"{cfg['workers']} workers. Full tables: "
        "`benchmarks/results/bench.md`; run `celldepth bench --model M.onnx` on your own rig PC.",
        "",
        *targets_table(res["targets"]),
    ]
    if st:
        out += [
            "",
            f"At 640×480 with 300 contacts (median ms): {path}; ONNX inference "
            f"{fmt(st['onnx_inference']['median'])}; whole engine "
            f"{fmt(st['engine_complete_network']['median'])} (network) / "
            f"{fmt(st['engine_complete_delaunay']['median'])} (delaunay).",
        ]
    if "flops" in res and "flop_floor" in res:
        fl = res["flop_floor"]
        out.append(
            f"The model costs {res['flops']['gflops']:.2f} GFLOPs per frame; at this machine's "
            f"float32 matmul rate that is a floor of {fmt(fl['floor_ms'])} ms, and inference "
            f"runs at {fmt(fl['ratio_to_floor'])}× the floor."
        )
    if "load" in res:
        out.append(_load_note(res))
    if "e2e" in res:
        out += ["", *e2e_table(res["e2e"])]
    return "\n".join(out) + "\n"


def _load_note(res: dict[str, Any]) -> str:
    """One sentence on the load test's admission limit and what other limits gave at 4×."""
    others = "; ".join(
        f"queue_size {lv['queue_size']}: admitted p99 {fmt(lv['latency_ok_ms'].get('p99'))} ms"
        for lv in res.get("overload_other_queues") or []
    )
    return (
        f"Load test: closed-loop REST clients that wait Retry-After after a 429, against a "
        f"server with queue_size {res['config']['queue_size']} (= workers); at 4× with other "
        f"admission limits ({others}). The overload target needs queue_size ≈ workers."
    )
