"""A real ``celldepth serve`` subprocess on free loopback ports, and one-client latencies.

The server's memory (RSS) and CPU time are read from /proc, so the suite needs no psutil.
"""

from __future__ import annotations

import io
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from celldepth.bench.common import Frame, stats

NPY = "application/x-npy"
NPZ = "application/x-npz"
JSON = "application/json"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class ServerProcess:
    """``python -m celldepth.cli serve`` with the given flags; ``with`` starts and stops it."""

    def __init__(
        self, model: Path, workers: int, threads: int, queue_size: int, max_pixels: int
    ) -> None:
        self.http_port, self.grpc_port = free_port(), free_port()
        self.flags = {
            "model": str(model),
            "workers": workers,
            "threads": threads,
            "queue_size": queue_size,
            "max_pixels": max_pixels,
            "http_port": self.http_port,
            "grpc_port": self.grpc_port,
            "log_level": "warning",
        }
        self.url = f"http://127.0.0.1:{self.http_port}"
        self.grpc_target = f"127.0.0.1:{self.grpc_port}"
        self.proc: subprocess.Popen[bytes] | None = None
        self._log = tempfile.TemporaryFile()  # noqa: SIM115 - open while the server runs

    def __enter__(self) -> ServerProcess:
        cmd = [sys.executable, "-m", "celldepth.cli", "serve"]
        for key, value in self.flags.items():
            cmd += ["--" + key.replace("_", "-"), str(value)]
        self.proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT)
        self._wait_ready(120.0)
        return self

    def _wait_ready(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        assert self.proc is not None
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"celldepth serve exited {self.proc.returncode}: {self.log()}")
            try:
                if httpx.get(self.url + "/readyz", timeout=2.0).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        raise RuntimeError(f"celldepth serve not ready after {timeout_s} s: {self.log()}")

    def log(self) -> str:
        self._log.seek(0)
        return self._log.read()[-2000:].decode("utf-8", "replace")

    def __exit__(self, *exc: object) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._log.close()

    def _status(self) -> dict[str, int]:
        assert self.proc is not None
        out: dict[str, int] = {}
        with open(f"/proc/{self.proc.pid}/status", encoding="ascii") as fh:
            for line in fh:
                key, _, value = line.partition(":")
                if key in ("VmRSS", "VmHWM"):
                    out[key] = int(value.split()[0])  # kB
        return out

    def rss_mb(self) -> float:
        """Current resident set size of the server process, MB."""
        return round(self._status()["VmRSS"] / 1024, 1)

    def peak_rss_mb(self) -> float:
        """High-water mark of the resident set since the server started, MB."""
        return round(self._status()["VmHWM"] / 1024, 1)

    def cpu_s(self) -> float:
        """User + system CPU seconds of the server process (all its threads) so far."""
        assert self.proc is not None
        with open(f"/proc/{self.proc.pid}/stat", encoding="ascii") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rest_call(
    client: httpx.Client,
    frame: Frame,
    accept: str,
    method: str | None = "network",
    tta: str | None = None,
    folds: int | None = 0,
) -> httpx.Response:
    """POST /v1/complete as multipart (PNG image + JSON contacts). None sends no field (the
    server's default: method auto, tta the server's, folds 5); folds 0 (default here): no
    self-check, the one-pass answer."""
    files = {
        "image": ("frame.png", frame.png, "image/png"),
        "contacts": ("contacts.json", frame.contacts_json, JSON),
    }
    fields = {"method": method, "tta": tta, "folds": None if folds is None else str(folds)}
    data = {k: v for k, v in fields.items() if v}
    return client.post("/v1/complete", files=files, data=data, headers={"Accept": accept})


def rest_caller(
    client: httpx.Client,
    frame: Frame,
    accept: str,
    method: str | None = "network",
    tta: str | None = None,
    folds: int | None = 0,
) -> Callable[[], None]:
    """One timed client call: POST /v1/complete (arguments as :func:`rest_call`), fail on an
    error status, decode the answer (npy / npz with numpy, else JSON) as a client would."""

    def call() -> None:
        response = rest_call(client, frame, accept, method, tta, folds)
        response.raise_for_status()
        if accept in (NPY, NPZ):
            np.load(io.BytesIO(response.content))
        else:
            response.json()

    return call


def take_turns(
    variants: dict[str, Callable[[], object]],
    runs: int,
    warmup: int,
    cpu_s: Callable[[], float] | None = None,
) -> tuple[dict[str, list[float]], dict[str, float]]:
    """Run the variants call by call in turns (so a shared machine's load drift hits all alike):
    ``warmup`` untimed rounds, then ``runs`` timed ones. Returns the wall times (ms) per
    variant and, with ``cpu_s`` (a CPU-seconds clock, e.g. the server's), the CPU seconds."""
    times: dict[str, list[float]] = {name: [] for name in variants}
    cpu: dict[str, float] = dict.fromkeys(variants, 0.0)
    for i in range(warmup + runs):
        for name, fn in variants.items():
            cpu0, t0 = (cpu_s() if cpu_s else 0.0), time.perf_counter()
            fn()
            if i >= warmup:
                times[name].append((time.perf_counter() - t0) * 1000.0)
                cpu[name] += (cpu_s() if cpu_s else 0.0) - cpu0
    return times, cpu


def one_client(server: ServerProcess, frame: Frame, runs: int, warmup: int = 3) -> dict[str, Any]:
    """Sequential latency (ms, client side, answer decoded) per transport and answer type:
    method=network without the self-check (folds=0: the server's test-time ensemble, and one
    pass: tta=none), method=delaunay likewise, the default answer (``*_auto``: method=auto with
    the self-check, nothing but image and contacts sent) and method=network with the
    self-check, and the server's CPU ms per request.

    The variants take turns call by call, so drift in a shared machine's load hits all alike.
    """
    from celldepth.client.grpc_transport import GrpcTransport

    grpc = GrpcTransport(server.grpc_target, None, 60.0, 64 * 1024 * 1024)
    png, contacts = frame.png, frame.contacts_json
    with httpx.Client(base_url=server.url, timeout=60.0) as client:
        variants: dict[str, Callable[[], object]] = {
            "rest_npy": rest_caller(client, frame, NPY, "network"),
            "rest_json": rest_caller(client, frame, JSON, "network"),
            "grpc": partial(grpc.complete, png, contacts, None, "network", None, 0),
            "rest_npy_one_pass": rest_caller(client, frame, NPY, "network", "none"),
            "grpc_one_pass": partial(grpc.complete, png, contacts, None, "network", "none", 0),
            "rest_npy_delaunay": rest_caller(client, frame, NPY, "delaunay"),
            "grpc_delaunay": partial(grpc.complete, png, contacts, None, "delaunay", None, 0),
            "rest_npy_auto": rest_caller(client, frame, NPY, None, None, None),
            "grpc_auto": partial(grpc.complete, png, contacts, None, None, None, None),
            "rest_npy_network_checked": rest_caller(client, frame, NPY, "network", None, None),
        }
        times, cpu = take_turns(variants, runs, warmup, server.cpu_s)
    grpc.close()
    results: dict[str, Any] = {}
    for name in variants:
        results[name] = stats(times[name])
        results[name]["server_cpu_ms_per_request"] = round(1000 * cpu[name] / runs, 2)
    return results


def memory_probe(server: ServerProcess, max_pixels: int, seed: int = 0) -> dict[str, Any]:
    """The image size where the pixel limit starts rejecting: one default request (method=auto
    with the self-check: two network passes and the folds' maps) at the largest accepted size
    (side × side with side² ≤ max_pixels) and one a row larger."""
    from celldepth.bench.common import synthetic_frame

    side = int(np.sqrt(max_pixels))
    probes = []
    with httpx.Client(base_url=server.url, timeout=120.0) as client:
        for w, h in ((side, side), (side, side + 1)):
            frame = synthetic_frame(300, seed, (h, w))
            t0 = time.perf_counter()
            status = rest_call(client, frame, NPY, None, None, None).status_code
            probes.append(
                {
                    "width": w,
                    "height": h,
                    "pixels": w * h,
                    "status": status,
                    "ms": round((time.perf_counter() - t0) * 1000.0, 1),
                    "peak_rss_mb": server.peak_rss_mb(),
                    "rss_after_mb": server.rss_mb(),
                }
            )
    rejected = [p for p in probes if p["status"] != 200]
    return {
        "max_pixels": max_pixels,
        "probes": probes,
        "rejected_from": rejected[0]["pixels"] if rejected else None,
    }
