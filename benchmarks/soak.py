"""Soak: a real ``celldepth serve`` held at its admitted capacity for a long time.

``--clients`` callers (default: the server's queue size, so every request is admitted and none
waits for a slot), half on REST and half on gRPC, each sending its next request as soon as the
last one is answered, for ``--minutes``. Each request is drawn (seeded) from a mix: valid
completions (network one pass, delaunay), valid plans, and invalid requests that must be
refused with a 4xx (INVALID_ARGUMENT on gRPC): contacts outside the frame, a negative pixel
size, a truncated PNG, a 5000-digit ``count`` (REST form), a huge ``count`` (gRPC). The
server's RSS is read from /proc every ``--rss-every-s`` seconds.

Reported per ``--window-min`` window: requests, answers by class (2xx, 4xx, 429, 5xx, transport
errors), p50/p99 latency (ms) of the valid requests per transport, and RSS (MB, median and
max); overall the 5xx count and the RSS growth after warm-up: median RSS of the last window
against that of the first window after the warm-up window, in per cent. Writes OUT.json and
OUT.md; exits 1 when a 5xx was answered or RSS grew by more than ``--max-growth-pct``.

    python benchmarks/soak.py --minutes 30 --out benchmarks/results/soak
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import httpx
import numpy as np

from celldepth.bench.common import Frame, machine, stats, synthetic_frame
from celldepth.bench.server import ServerProcess
from celldepth.client import DepthClient
from celldepth.client.exceptions import CellDepthClientError, TransportError

MODEL = Path(__file__).resolve().parents[1] / "service" / "models" / "celldepth-default.onnx"
# kind -> weight of the mix; "bad-*" must be refused with a 4xx
MIX: dict[str, float] = {
    "complete-network": 0.45,
    "complete-delaunay": 0.15,
    "plan": 0.10,
    "bad-contacts": 0.08,
    "bad-pixel-size": 0.07,
    "bad-image": 0.07,
    "bad-count": 0.08,
}


@dataclass(frozen=True)
class Answer:
    """One request: seconds since the start, transport, kind, HTTP-equivalent status, ms."""

    t_s: float
    transport: str
    kind: str
    status: int
    ms: float


def _call(client: DepthClient, raw: httpx.Client | None, kind: str, frame: Frame) -> int:
    """Send one request of ``kind``; its HTTP status (gRPC codes as the SDK maps them)."""
    points = frame.points
    if kind == "complete-network":
        client.complete(frame.png, points, method="network", tta="none")
    elif kind == "complete-delaunay":
        client.complete(frame.png, points, method="delaunay")
    elif kind == "plan":
        client.plan(frame.png, count=300, strategy="regions")
    elif kind == "bad-contacts":
        client.complete(frame.png, points + np.array([10_000.0, 0.0, 0.0]), method="delaunay")
    elif kind == "bad-pixel-size":
        client.complete(frame.png, points, pixel_size_um=-1.0, method="delaunay")
    elif kind == "bad-image":
        client.complete(frame.png[: len(frame.png) // 3], points, method="delaunay")
    elif kind == "bad-count" and raw is not None:  # REST form: a 5000-digit integer
        files = {"image": ("f.png", frame.png, "image/png")}
        return raw.post("/v1/plan", files=files, data={"count": "9" * 5000}).status_code
    elif kind == "bad-count":
        client.plan(frame.png, count=2**31 - 1, strategy="regions")
    return 200


def _caller(
    server: ServerProcess,
    transport: Literal["rest", "grpc"],
    seed: int,
    frames: list[Frame],
    t0: float,
    stop: threading.Event,
    out: list[Answer],
) -> None:
    rng = np.random.default_rng(seed)
    kinds, weights = list(MIX), np.array(list(MIX.values()))
    url = server.url if transport == "rest" else server.grpc_target
    client = DepthClient(url, transport=transport, retries=0, timeout=120.0)
    raw = httpx.Client(base_url=server.url, timeout=120.0) if transport == "rest" else None
    try:
        while not stop.is_set():
            kind = kinds[int(rng.choice(len(kinds), p=weights / weights.sum()))]
            frame = frames[int(rng.integers(len(frames)))]
            start = time.perf_counter()
            try:
                status = _call(client, raw, kind, frame)
            except TransportError:
                status = -1
            except CellDepthClientError as exc:
                status = exc.status
            except httpx.HTTPError:
                status = -1
            ms = (time.perf_counter() - start) * 1000.0
            out.append(Answer(time.monotonic() - t0, transport, kind, status, ms))
    finally:
        client.close()
        if raw is not None:
            raw.close()


def _classes(answers: list[Answer]) -> dict[str, int]:
    def count(pred: Callable[[Answer], bool]) -> int:
        return sum(1 for a in answers if pred(a))

    return {
        "requests": len(answers),
        "2xx": count(lambda a: 200 <= a.status < 300),
        "4xx": count(lambda a: 400 <= a.status < 500 and a.status != 429),
        "429": count(lambda a: a.status == 429),
        "5xx": count(lambda a: a.status >= 500),
        "transport_errors": count(lambda a: a.status < 0),
        "valid_refused": count(lambda a: not a.kind.startswith("bad") and a.status >= 400),
        "invalid_accepted": count(lambda a: a.kind.startswith("bad") and a.status < 400),
    }


def _window(answers: list[Answer], rss: list[tuple[float, float]]) -> dict[str, Any]:
    row: dict[str, Any] = _classes(answers)
    for transport in ("rest", "grpc"):
        ok = [a.ms for a in answers if a.transport == transport and 200 <= a.status < 300]
        s = stats(ok) if ok else {}
        row[f"{transport}_p50_ms"] = s.get("median")
        row[f"{transport}_p99_ms"] = s.get("p99")
    values = [mb for _, mb in rss]
    row["rss_median_mb"] = float(np.median(values)) if values else None
    row["rss_max_mb"] = max(values) if values else None
    return row


def soak(args: argparse.Namespace) -> dict[str, Any]:
    """Run the soak; the report (dict, JSON-ready)."""
    frames = [synthetic_frame(300, seed=args.seed + i) for i in range(4)]
    answers: list[Answer] = []
    rss: list[tuple[float, float]] = []
    stop = threading.Event()
    with ServerProcess(MODEL, args.workers, args.threads, args.queue_size, 4_000_000) as server:
        clients = args.clients or args.queue_size
        t0 = time.monotonic()
        transports: tuple[Literal["rest"], Literal["grpc"]] = ("rest", "grpc")
        threads = [
            threading.Thread(
                target=_caller,
                args=(server, transports[i % 2], args.seed * 1000 + i, frames, t0, stop, answers),
                daemon=True,
            )
            for i in range(clients)
        ]
        for th in threads:
            th.start()
        end = t0 + args.minutes * 60.0
        while time.monotonic() < end and not stop.wait(
            min(args.rss_every_s, end - time.monotonic())
        ):
            rss.append((time.monotonic() - t0, server.rss_mb()))
        stop.set()
        for th in threads:
            th.join(180.0)
        alive = server.proc is not None and server.proc.poll() is None
    width = args.window_min * 60.0
    n_windows = max(1, int(np.ceil(args.minutes * 60.0 / width)))
    windows = []
    for w in range(n_windows):
        lo, hi = w * width, (w + 1) * width
        row = _window([a for a in answers if lo <= a.t_s < hi], [r for r in rss if lo <= r[0] < hi])
        windows.append(
            {"window": w, "from_min": lo / 60.0, "to_min": min(hi, end - t0) / 60.0, **row}
        )
    base = windows[1]["rss_median_mb"] if len(windows) > 2 else windows[0]["rss_median_mb"]
    last = windows[-1]["rss_median_mb"]
    growth = None if not base or last is None else 100.0 * (last - base) / base
    total = _classes(answers)
    return {
        "benchmark": "soak",
        "command": args.command,
        "machine": machine(),
        "settings": {
            "minutes": args.minutes,
            "window_min": args.window_min,
            "clients": clients,
            "workers": args.workers,
            "threads": args.threads,
            "queue_size": args.queue_size,
            "seed": args.seed,
            "mix": MIX,
        },
        "total": total,
        "rss_growth_pct": growth,
        "server_alive_at_end": alive,
        "windows": windows,
        "passed": total["5xx"] == 0
        and total["invalid_accepted"] == 0
        and alive
        and (growth is None or growth <= args.max_growth_pct),
    }


def markdown(res: dict[str, Any]) -> str:
    s, t = res["settings"], res["total"]
    growth = res["rss_growth_pct"]
    lines = [
        "# Soak",
        "",
        f"`{res['command']}`",
        "",
        f"{s['minutes']} min, {s['clients']} callers (REST and gRPC alternate) against "
        f"workers={s['workers']} threads={s['threads']} queue_size={s['queue_size']}; "
        f"{res['machine'].get('cpu_model', '')}.",
        "",
        f"- requests {t['requests']}: 2xx {t['2xx']}, 4xx {t['4xx']}, 429 {t['429']}, "
        f"**5xx {t['5xx']}**, transport errors {t['transport_errors']}; valid refused "
        f"{t['valid_refused']}, invalid accepted {t['invalid_accepted']}",
        "- RSS growth after warm-up: "
        + ("n/a" if growth is None else f"**{growth:+.1f} %**")
        + f"; server alive at the end: {res['server_alive_at_end']}; passed: {res['passed']}",
        "",
        "| window (min) | requests | 5xx | 429 | REST p50 / p99 ms | gRPC p50 / p99 ms "
        "| RSS median / max MB |",
        "|---|---|---|---|---|---|---|",
    ]

    def ms(v: float | None) -> str:
        return "–" if v is None else f"{v:.0f}"

    for w in res["windows"]:
        lines.append(
            f"| {w['from_min']:g}–{w['to_min']:.3g} | {w['requests']} | {w['5xx']} | {w['429']} "
            f"| {ms(w['rest_p50_ms'])} / {ms(w['rest_p99_ms'])} "
            f"| {ms(w['grpc_p50_ms'])} / {ms(w['grpc_p99_ms'])} "
            f"| {ms(w['rss_median_mb'])} / {ms(w['rss_max_mb'])} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=30.0)
    p.add_argument("--window-min", type=float, default=5.0)
    p.add_argument("--clients", type=int, default=0, help="callers (0: the queue size)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--queue-size", type=int, default=4)
    p.add_argument("--rss-every-s", type=float, default=5.0)
    p.add_argument("--max-growth-pct", type=float, default=5.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True, help="writes OUT.json and OUT.md")
    args = p.parse_args(argv)
    args.command = "python benchmarks/soak.py " + " ".join(
        f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if k != "command"
    )
    res = soak(args)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(res, indent=2) + "\n")
    args.out.with_suffix(".md").write_text(markdown(res))
    print(markdown(res))
    return 0 if res["passed"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
