"""The targets of issue 4 checked against a bench result, and the markdown table (bench.md)."""

from __future__ import annotations

from typing import Any


def _get(data: dict[str, Any], *path: str) -> Any:
    for key in path:
        if not isinstance(data, dict) or key not in data:
            return None
        data = data[key]
    return data


def _target(
    name: str, measured: Any, limit: Any, unit: str, higher_is_better: bool = False
) -> dict[str, Any]:
    if measured is None or limit is None:
        return {"target": name, "measured": measured, "limit": limit, "unit": unit, "met": None}
    met = measured >= limit if higher_is_better else measured <= limit
    gap = (limit - measured) if higher_is_better else (measured - limit)
    return {
        "target": name,
        "measured": round(float(measured), 2),
        "limit": round(float(limit), 2),
        "unit": unit,
        "met": bool(met),
        "gap": round(float(max(gap, 0.0)), 2),
    }


def targets(res: dict[str, Any]) -> list[dict[str, Any]]:
    """Each target of issue 4 §2 with measured value, limit, met and gap."""
    rest = _get(res, "e2e", "rest_npy", "median")
    cpu_ms = _get(res, "e2e", "rest_npy", "server_cpu_ms_per_request")
    cores = _get(res, "machine", "cores_available")
    ideal = cores / (cpu_ms / 1000.0) if cpu_ms and cores else None
    levels = _get(res, "load", "levels") or {}
    saturated = max((lv["throughput_per_s"] for lv in levels.values()), default=None)
    over = levels.get("4x", {})
    rejected = _get(over, "time_to_429_ms", "p99") if _get(over, "time_to_429_ms", "n") else None
    return [
        _target(
            "ONNX inference 640×480, median",
            _get(res, "stages", "300", "onnx_inference", "median"),
            50.0,
            "ms",
        ),
        _target("REST /v1/complete at 300 contacts (PNG in, npy out), median", rest, 100.0, "ms"),
        _target("gRPC median ≤ REST median", _get(res, "e2e", "grpc", "median"), rest, "ms"),
        _target(
            "global_fill at 300 contacts, median",
            _get(res, "stages", "300", "global_fill", "median"),
            5.0,
            "ms",
        ),
        _target(
            "saturated throughput ≥ 0.9 × cores ÷ CPU-s per request",
            saturated,
            0.9 * ideal if ideal else None,
            "req/s",
            higher_is_better=True,
        ),
        _target("4× overload: time to 429, p99", rejected, 50.0, "ms"),
        _target(
            "4× overload: admitted p99 ≤ 3 × unloaded median",
            _get(over, "latency_ok_ms", "p99"),
            3 * rest if rest else None,
            "ms",
        ),
        _target("service peak RSS under load", _get(res, "load", "peak_rss_mb"), 1024.0, "MB"),
    ]


def _fmt(value: Any) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.2f}" if abs(value) < 100 else f"{value:.0f}"
    return str(value)


def _stage_table(stages: dict[str, Any]) -> list[str]:
    counts = list(stages)
    lines = [
        "| stage (ms) | " + " | ".join(f"{c} contacts median / p95" for c in counts) + " |",
        "|---|" + "---:|" * len(counts),
    ]
    for name in stages[counts[0]]:
        cells = [
            f"{_fmt(stages[c][name]['median'])} / {_fmt(stages[c][name]['p95'])}" for c in counts
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def _e2e_table(e2e: dict[str, Any]) -> list[str]:
    lines = [
        "| one client, 300 contacts | median ms | p95 ms | server CPU ms / request |",
        "|---|---:|---:|---:|",
    ]
    for name, row in e2e.items():
        lines.append(
            f"| {name} | {_fmt(row['median'])} | {_fmt(row['p95'])} | "
            f"{_fmt(row['server_cpu_ms_per_request'])} |"
        )
    return lines


def _load_table(load: dict[str, Any], extra: dict[str, Any] | None) -> list[str]:
    lines = [
        "| level | clients | requests | req/s | p50 / p95 / p99 ms | 429 rate | time-to-429 "
        "p50 / p99 ms | errors | server CPU util | peak RSS MB | load avg |",
        "|---|---:|---:|---:|---|---:|---|---:|---:|---:|---|",
    ]
    rows = [(f"sweep {lv['clients']}", lv) for lv in load["sweep"]]
    rows += list(load["levels"].items())
    if extra:
        rows.append((f"4x, default queue_size {extra['queue_size']}", extra))
    for name, lv in rows:
        lat, rej = lv["latency_ok_ms"], lv["time_to_429_ms"]
        lat_s = f"{_fmt(lat.get('median'))} / {_fmt(lat.get('p95'))} / {_fmt(lat.get('p99'))}"
        rej_s = f"{_fmt(rej.get('median'))} / {_fmt(rej.get('p99'))}" if rej["n"] else "–"
        lines.append(
            f"| {name} | {lv['clients']} | {lv['requests']} | {_fmt(lv['throughput_per_s'])} | "
            f"{lat_s} | {_fmt(lv['rate_429'])} | {rej_s} | {_fmt(lv['error_rate'])} | "
            f"{_fmt(lv['server_cpu_utilisation'])} | {_fmt(lv['peak_rss_mb'])} | "
            f"{' '.join(str(v) for v in lv['load_average'])} |"
        )
    return lines


def _targets_table(rows: list[dict[str, Any]]) -> list[str]:
    lines = ["| target | measured | limit | met | gap |", "|---|---:|---:|---|---:|"]
    for t in rows:
        met = {True: "yes", False: "**no**", None: "–"}[t["met"]]
        lines.append(
            f"| {t['target']} | {_fmt(t['measured'])} {t['unit']} | {_fmt(t['limit'])} | {met} "
            f"| {_fmt(t.get('gap'))} |"
        )
    return lines


def markdown(res: dict[str, Any]) -> str:
    """bench.md: machine, targets, stages, cost, one-client latency, load, memory."""
    m = res["machine"]
    out = [
        "# celldepth benchmark",
        "",
        f"Machine: {m['cpu_model']}, {m['cores_available']} cores available "
        f"({m['cores_machine']} on the machine), {m['memory_gb']} GB, flags "
        f"{', '.join(m['cpu_flags']) or 'none'}; onnxruntime {m['onnxruntime']}, "
        f"numpy {m['numpy']}. Started {m['started_utc']}, load average "
        f"{' '.join(map(str, m['load_average']))} (1/5/15 min) at start, "
        f"{' '.join(map(str, res.get('load_average_end', [])))} at the end.",
        f"Model: {res['model']['name']} {res['model']['version']} "
        f"({res['model']['sha256'][:12]}), {res['config']['threads']} ORT threads, "
        f"{res['config']['workers']} workers; {res['config']['runs']} runs per stage "
        "after warm-up.",
        "",
        "## Targets (issue 4)",
        "",
        *_targets_table(res["targets"]),
    ]
    if "stages" in res:
        out += ["", "## Stages at 640×480 (in process)", "", *_stage_table(res["stages"])]
    if "flops" in res:
        f, fl = res["flops"], res.get("flop_floor", {})
        out += [
            "",
            "## Model cost",
            "",
            f"- {f['gflops']:.2f} GFLOPs per 640×480 inference ({f['method']}): "
            + ", ".join(f"{k} {v:.2f}" for k, v in f["by_op_gflops"].items()),
            "- float32 numpy matmul (1024², best of runs), GFLOP/s by BLAS threads: "
            + ", ".join(f"{k} → {v}" for k, v in res["matmul_gflops"].items())
            + " (the floor uses the best)",
            f"- FLOP floor {_fmt(fl.get('floor_ms'))} ms; measured "
            f"{_fmt(fl.get('measured_ms'))} ms = {_fmt(fl.get('ratio_to_floor'))}× the floor "
            f"({_fmt(fl.get('achieved_gflops_per_s'))} GFLOP/s achieved)",
            "- ORT time by op (1 thread): "
            + ", ".join(f"{r['op']} {r['share']:.0%}" for r in res.get("ort_time_by_op", [])),
        ]
        for row in res.get("global_fill") or []:
            out.append(
                f"- global_fill {row['contacts']} {row['positions']} contacts: "
                f"{_fmt(row['global_fill_ms'])} ms vs scipy LinearNDInterpolator "
                f"{_fmt(row['linearnd_ms'])} ms (bench_global_fill.py)"
            )
        if res.get("torch_vs_ort"):
            t = res["torch_vs_ort"]
            out.append(
                f"- PyTorch eager {_fmt(t.get('torch_median_ms'))} ms vs ORT "
                f"{_fmt(t.get('ort_median_ms'))} ms ({t.get('threads')} threads): ORT is "
                f"{_fmt(t.get('speedup'))}× faster"
            )
    if "e2e" in res:
        out += ["", "## End to end, one client (loopback)", "", *_e2e_table(res["e2e"])]
    if "load" in res:
        out += [
            "",
            f"## Load (REST, npy answers; server queue_size {res['config']['queue_size']}; "
            f"saturating concurrency {res['load']['saturating_clients']})",
            "",
            *_load_table(res["load"], res.get("overload_default_queue")),
        ]
    if "server" in res or "memory" in res:
        out += ["", "## Memory", ""]
        out.append(f"- idle RSS after warm-up: {_fmt(_get(res, 'server', 'idle_rss_mb'))} MB")
        out.append(f"- peak RSS under load: {_fmt(_get(res, 'load', 'peak_rss_mb'))} MB")
        for p in res.get("memory", {}).get("probes", []):
            out.append(
                f"- {p['width']}×{p['height']} image: HTTP {p['status']} in {_fmt(p['ms'])} ms, "
                f"peak RSS after {_fmt(p['peak_rss_mb'])} MB"
            )
    return "\n".join(out) + "\n"


def readme_section(res: dict[str, Any]) -> str:
    """The README's Performance section: machine, targets, the 300-contact path, load, memory."""
    m, cfg = res["machine"], res["config"]
    st = res.get("stages", {}).get("300", {})
    path = ", ".join(
        f"{name} {_fmt(st[name]['median'])}"
        for name in ("decode_png", "validate", "normalize", "local_spread", "global_fill")
        if name in st
    )
    out = [
        "## Performance",
        "",
        f"Measured by `make bench` (`celldepth bench`) on {m['cpu_model']}, "
        f"{m['cores_available']} cores, load average {' '.join(map(str, m['load_average']))} "
        f"at start; model {res['model']['name']} {res['model']['version']}, "
        f"{cfg['threads']} ORT threads, {cfg['workers']} workers. Full tables: "
        "`benchmarks/results/bench.md`; run `celldepth bench --model M.onnx` on your own rig PC.",
        "",
        *_targets_table(res["targets"]),
    ]
    if st:
        out += [
            "",
            f"At 640×480 with 300 contacts (median ms): {path}; ONNX inference "
            f"{_fmt(st['onnx_inference']['median'])}; whole engine "
            f"{_fmt(st['engine_complete_network']['median'])} (network) / "
            f"{_fmt(st['engine_complete_delaunay']['median'])} (delaunay).",
        ]
    if "flops" in res and "flop_floor" in res:
        fl = res["flop_floor"]
        out.append(
            f"The model costs {res['flops']['gflops']:.2f} GFLOPs per frame; at this machine's "
            f"float32 matmul rate that is a floor of {_fmt(fl['floor_ms'])} ms, and inference "
            f"runs at {_fmt(fl['ratio_to_floor'])}× the floor."
        )
    if "e2e" in res:
        out += ["", *_e2e_table(res["e2e"])]
    return "\n".join(out) + "\n"
