"""The performance targets (docs/performance.md) checked against a bench result, and the
markdown table (bench.md)."""

from __future__ import annotations

from typing import Any


def get(data: dict[str, Any], *path: str) -> Any:
    for key in path:
        if not isinstance(data, dict) or key not in data:
            return None
        data = data[key]
    return data


def _target(
    name: str,
    measured: float | None,
    limit: float | None,
    unit: str,
    higher_is_better: bool = False,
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
    """Each performance target with measured value, limit, met and gap."""
    rest = get(res, "e2e", "rest_npy", "median")
    one_pass = get(res, "e2e", "rest_npy_one_pass", "median")
    cpu_ms = get(res, "e2e", "rest_npy", "server_cpu_ms_per_request")
    cores = get(res, "machine", "cores_available")
    ideal = cores / (cpu_ms / 1000.0) if cpu_ms and cores else None
    levels = get(res, "load", "levels") or {}
    saturated = max((lv["throughput_per_s"] for lv in levels.values()), default=None)
    over = levels.get("4x", {})
    rejected = get(over, "time_to_429_ms", "p99") if get(over, "time_to_429_ms", "n") else None
    return [
        _target(
            "ONNX inference 640×480, median",
            get(res, "stages", "300", "onnx_inference", "median"),
            50.0,
            "ms",
        ),
        _target("REST /v1/complete at 300 contacts (PNG in, npy out), median", rest, 100.0, "ms"),
        _target("the same with one pass (tta=none), median", one_pass, 100.0, "ms"),
        _target(
            "default answer (method=auto, self-check) median ≤ 2 × the one-pass median",
            get(res, "e2e", "rest_npy_auto", "median"),
            2 * one_pass if one_pass else None,
            "ms",
        ),
        _target("gRPC median ≤ REST median", get(res, "e2e", "grpc", "median"), rest, "ms"),
        _target(
            "global_fill at 300 contacts, median",
            get(res, "stages", "300", "global_fill", "median"),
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
            get(over, "latency_ok_ms", "p99"),
            3 * rest if rest else None,
            "ms",
        ),
        _target("service peak RSS under load", get(res, "load", "peak_rss_mb"), 1024.0, "MB"),
    ]


def fmt(value: object) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.2f}" if abs(value) < 100 else f"{value:.0f}"
    return str(value)


def stage_table(stages: dict[str, Any]) -> list[str]:
    counts = list(stages)
    lines = [
        "| stage (ms) | " + " | ".join(f"{c} contacts median / p95" for c in counts) + " |",
        "|---|" + "---:|" * len(counts),
    ]
    for name in stages[counts[0]]:
        cells = [
            f"{fmt(stages[c][name]['median'])} / {fmt(stages[c][name]['p95'])}" for c in counts
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def e2e_table(e2e: dict[str, Any]) -> list[str]:
    lines = [
        "| one client, 300 contacts | median ms | p95 ms | server CPU ms / request |",
        "|---|---:|---:|---:|",
    ]
    for name, row in e2e.items():
        lines.append(
            f"| {name} | {fmt(row['median'])} | {fmt(row['p95'])} | "
            f"{fmt(row['server_cpu_ms_per_request'])} |"
        )
    return lines


def load_table(load: dict[str, Any], extra: list[dict[str, Any]]) -> list[str]:
    lines = [
        "| level | clients | requests | req/s | p50 / p95 / p99 ms | 429 rate | time-to-429 "
        "p50 / p99 ms | errors | server CPU util | server CPU ms / 200 | client CPU ms / req "
        "| peak RSS MB | load avg |",
        "|---|---:|---:|---:|---|---:|---|---:|---:|---:|---:|---:|---|",
    ]
    rows = [(f"sweep {lv['clients']}", lv) for lv in load["sweep"]]
    rows += list(load["levels"].items())
    rows += [(f"4x, queue_size {lv['queue_size']}", lv) for lv in extra]
    for name, lv in rows:
        lat, rej = lv["latency_ok_ms"], lv["time_to_429_ms"]
        lat_s = f"{fmt(lat.get('median'))} / {fmt(lat.get('p95'))} / {fmt(lat.get('p99'))}"
        rej_s = f"{fmt(rej.get('median'))} / {fmt(rej.get('p99'))}" if rej["n"] else "–"
        lines.append(
            f"| {name} | {lv['clients']} | {lv['requests']} | {fmt(lv['throughput_per_s'])} | "
            f"{lat_s} | {fmt(lv['rate_429'])} | {rej_s} | {fmt(lv['error_rate'])} | "
            f"{fmt(lv['server_cpu_utilisation'])} | {fmt(lv['server_cpu_ms_per_ok'])} | "
            f"{fmt(lv.get('client_cpu_ms_per_request'))} | {fmt(lv['peak_rss_mb'])} | "
            f"{' '.join(str(v) for v in lv['load_average'])} |"
        )
    return lines


def targets_table(rows: list[dict[str, Any]]) -> list[str]:
    lines = ["| target | measured | limit | met | gap |", "|---|---:|---:|---|---:|"]
    for t in rows:
        met = {True: "yes", False: "**no**", None: "–"}[t["met"]]
        lines.append(
            f"| {t['target']} | {fmt(t['measured'])} {t['unit']} | {fmt(t['limit'])} | {met} "
            f"| {fmt(t.get('gap'))} |"
        )
    return lines
