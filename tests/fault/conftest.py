"""Fault tests: a real ``celldepth serve`` subprocess on free loopback ports, stressed at the
connection level (idle sockets, slow uploads, SIGTERM mid-upload). No gRPC (port -1), no model
file (classical methods only), stderr captured to a file so its size can be checked."""

from __future__ import annotations

import os
import resource
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

READY_TIMEOUT_S = 60.0
# A typical desktop soft limit on open files; the server process starts with it (see serve()).
DESKTOP_NOFILE = 1024


@dataclass
class Running:
    """One live server: its process, REST root, port and the file its stderr goes to."""

    proc: subprocess.Popen[bytes]
    url: str
    port: int
    log: Path

    def log_text(self) -> str:
        return self.log.read_text(errors="replace")

    def stop(self, timeout_s: float = 30.0) -> int:
        """SIGTERM, wait (kill after timeout_s); the exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def raise_nofile(wanted: int) -> int:
    """Raise this process's soft RLIMIT_NOFILE towards ``wanted`` (up to the hard limit); the
    soft limit now in force."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    target = wanted if hard == resource.RLIM_INFINITY else min(wanted, hard)
    if target > soft:
        resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
    return resource.getrlimit(resource.RLIMIT_NOFILE)[0]


def _open_files_limit(nofile: int | None) -> Callable[[], None]:
    """A preexec_fn: soft limit of open files DESKTOP_NOFILE, or soft = hard = ``nofile``."""

    def apply() -> None:  # pragma: no cover - runs in the child before exec
        soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
        limits = (nofile, nofile) if nofile else (min(soft, DESKTOP_NOFILE), hard)
        resource.setrlimit(resource.RLIMIT_NOFILE, limits)

    return apply


def _wait_ready(url: str, proc: subprocess.Popen[bytes], log: Path) -> None:
    deadline = time.monotonic() + READY_TIMEOUT_S
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            if httpx.get(url + "/readyz", timeout=2.0).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.1)
    pytest.fail(f"server not ready (exit {proc.poll()}):\n{log.read_text()[-3000:]}")


@pytest.fixture
def serve(tmp_path: Path) -> Iterator[Callable[..., Running]]:
    """serve(nofile=None, **env) -> a ready server; ``env`` are CELLDEPTH_* settings (name
    without prefix, e.g. ``body_deadline_s=3``). The child starts with the desktop soft limit
    of open files, or with soft and hard limit ``nofile``."""
    started: list[Running] = []

    def start(nofile: int | None = None, **settings: object) -> Running:
        port = free_port()
        env = {
            **{k: v for k, v in os.environ.items() if not k.startswith("CELLDEPTH_")},
            "CELLDEPTH_HTTP_HOST": "127.0.0.1",
            "CELLDEPTH_HTTP_PORT": str(port),
            "CELLDEPTH_GRPC_PORT": "-1",
            "CELLDEPTH_MODEL": str(tmp_path / "no-model.onnx"),
            "CELLDEPTH_THREADS": "1",
            "CELLDEPTH_WORKERS": "1",
            "OMP_NUM_THREADS": "1",
            **{f"CELLDEPTH_{k.upper()}": str(v) for k, v in settings.items()},
        }
        log = tmp_path / f"server-{len(started)}.log"
        with log.open("wb") as out:
            proc = subprocess.Popen(
                [sys.executable, "-m", "service.cli", "serve"],
                env=env,
                stdout=out,
                stderr=subprocess.STDOUT,
                preexec_fn=_open_files_limit(nofile),
            )
        running = Running(proc, f"http://127.0.0.1:{port}", port, log)
        started.append(running)
        _wait_ready(running.url, proc, log)
        return running

    yield start
    for running in started:
        if running.proc.poll() is None:
            running.proc.kill()
            running.proc.wait()


def post_head(port: int, length: int, extra: str = "") -> bytes:
    """Request line and headers of a JSON POST /v1/complete declaring ``length`` body bytes."""
    return (
        f"POST /v1/complete HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n{extra}"
        f"Content-Type: application/json\r\nContent-Length: {length}\r\n\r\n"
    ).encode()


def read_response(sock: socket.socket) -> bytes:
    """Everything the server sends until it closes or the socket's timeout runs out."""
    answer = b""
    try:
        while chunk := sock.recv(65536):
            answer += chunk
    except (TimeoutError, ConnectionResetError):
        pass
    return answer
