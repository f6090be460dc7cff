"""Closed-loop load test of /v1/complete on loopback: C client threads, each sending its next
request as soon as the previous one is answered, bounded by a request count AND a duration.

A rejected client waits the server's Retry-After before its next request, as the SDK does
(``backoff=False``: at once, a flood in which every 429 costs server CPU too). Rejected
requests are not resent: their latency is the time-to-429."""

from __future__ import annotations

import threading
import time
from typing import Any

import httpx

from celldepth.bench.common import Frame, loadavg, stats
from celldepth.bench.server import NPY, ServerProcess, rest_call


def _client_loop(
    url: str,
    frame: Frame,
    stop: threading.Event,
    budget: list[int],
    lock: threading.Lock,
    out: list[tuple[int, float]],
    backoff: bool,
) -> None:
    with httpx.Client(base_url=url, timeout=60.0) as client:
        while not stop.is_set():
            with lock:
                if budget[0] <= 0:
                    return
                budget[0] -= 1
            t0 = time.perf_counter()
            wait = 0.0
            try:
                response = rest_call(client, frame, NPY)
                status = response.status_code
                if status == 429 and backoff:
                    wait = float(response.headers.get("retry-after", "1"))
            except (httpx.HTTPError, ValueError):
                status = -1
            out.append((status, (time.perf_counter() - t0) * 1000.0))
            if wait:
                stop.wait(wait)


def _sample_rss(server: ServerProcess, stop: threading.Event, peak: list[float]) -> None:
    while not stop.wait(0.1):
        try:
            peak[0] = max(peak[0], server.rss_mb())
        except OSError:
            return


def _drive(
    server: ServerProcess,
    frame: Frame,
    clients: int,
    duration_s: float,
    max_requests: int,
    backoff: bool,
) -> tuple[list[tuple[int, float]], float, float, float, float]:
    """Run the clients; (status, ms) per request, wall s, server and client CPU s, peak RSS."""
    stop, lock = threading.Event(), threading.Lock()
    budget, peak = [max_requests], [server.rss_mb()]
    results: list[tuple[int, float]] = []
    threads = [
        threading.Thread(
            target=_client_loop, args=(server.url, frame, stop, budget, lock, results, backoff)
        )
        for _ in range(clients)
    ]
    sampler = threading.Thread(target=_sample_rss, args=(server, stop, peak), daemon=True)
    cpu0, t0, client0 = server.cpu_s(), time.perf_counter(), time.process_time()
    sampler.start()
    for t in threads:
        t.start()
    deadline = t0 + duration_s
    while any(t.is_alive() for t in threads) and time.perf_counter() < deadline:
        time.sleep(0.05)
    stop.set()
    for t in threads:
        t.join(90)
    wall, client = time.perf_counter() - t0, time.process_time() - client0
    return results, wall, server.cpu_s() - cpu0, client, peak[0]


def run_level(
    server: ServerProcess,
    frame: Frame,
    clients: int,
    duration_s: float,
    max_requests: int,
    backoff: bool = True,
) -> dict[str, Any]:
    """One load level: throughput (answered 200 per second), latency percentiles of the 200s,
    error and 429 rates, time-to-429, server CPU use and peak RSS during the level."""
    results, wall, cpu, client, peak = _drive(
        server, frame, clients, duration_s, max_requests, backoff
    )
    ok = [ms for status, ms in results if status == 200]
    rejected = [ms for status, ms in results if status == 429]
    errors = [s for s, _ in results if s not in (200, 429)]
    n = max(len(results), 1)
    return {
        "clients": clients,
        "backoff": backoff,
        "requests": len(results),
        "wall_s": round(wall, 2),
        "throughput_per_s": round(len(ok) / wall, 3),
        "latency_ok_ms": stats(ok),
        "rate_429": round(len(rejected) / n, 3),
        "time_to_429_ms": stats(rejected),
        "error_rate": round(len(errors) / n, 3),
        "error_statuses": sorted(set(errors)),
        "server_cpu_s": round(cpu, 2),
        "server_cpu_ms_per_ok": round(1000 * cpu / max(len(ok), 1), 1),
        "server_cpu_utilisation": round(cpu / wall, 2),
        "client_cpu_ms_per_request": round(1000 * client / max(len(results), 1), 1),
        "peak_rss_mb": peak,
        "load_average": loadavg(),
    }


def find_saturation(
    server: ServerProcess, frame: Frame, max_clients: int, duration_s: float, max_requests: int
) -> tuple[int, list[dict[str, Any]]]:
    """Raise concurrency from 1 until throughput grows < 5 % over the best so far; return
    the smallest concurrency within 5 % of the best throughput, and every level run."""
    levels: list[dict[str, Any]] = []
    for clients in range(1, max_clients + 1):
        levels.append(run_level(server, frame, clients, duration_s, max_requests))
        best = max(level["throughput_per_s"] for level in levels)
        if clients > 1 and levels[-1]["throughput_per_s"] < 1.05 * levels[-2]["throughput_per_s"]:
            break
    best = max(level["throughput_per_s"] for level in levels)
    sat = next(lv["clients"] for lv in levels if lv["throughput_per_s"] >= 0.95 * best)
    return sat, levels


def load_test(
    server: ServerProcess,
    frame: Frame,
    duration_s: float,
    max_requests: int,
    max_clients: int = 6,
    workers: int = 1,
) -> dict[str, Any]:
    """Saturation sweep, then 1×, 2× and 4× the saturating concurrency (and 4× with clients
    that ignore Retry-After), the saturating concurrency taken as at least
    ``workers`` (fewer clients cannot keep every worker busy; on a noisy shared machine the
    sweep can stop early)."""
    sweep_s = max(duration_s / 2, 1.0)
    measured, sweep = find_saturation(server, frame, max_clients, sweep_s, max_requests)
    sat = max(measured, workers)
    levels = {
        f"{k}x": run_level(server, frame, k * sat, duration_s, max_requests) for k in (1, 2, 4)
    }
    levels["4x_no_backoff"] = run_level(
        server, frame, 4 * sat, duration_s, max_requests, backoff=False
    )
    return {
        "saturating_clients": sat,
        "saturating_clients_measured": measured,
        "sweep": sweep,
        "levels": levels,
        "duration_s": duration_s,
        "max_requests": max_requests,
        "peak_rss_mb": server.peak_rss_mb(),
    }
