"""Fault tests: a real ``celldepth serve`` subprocess on free loopback ports, stressed at the
connection level (idle sockets, slow uploads, SIGTERM mid-upload). No gRPC (port -1), no model
file (classical methods only), stderr captured to a file so its size can be checked."""

from __future__ import annotations

import resource
import socket
import subprocess
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.support.server import Launch
from tests.support.server import stop as stop_process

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
        """SIGTERM, wait (kill after timeout_s, then raise TimeoutExpired); the exit status."""
        return stop_process(self.proc, timeout_s, strict=True)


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


@pytest.fixture
def serve(tmp_path: Path) -> Iterator[Callable[..., Running]]:
    """serve(nofile=None, **env) -> a ready server; ``env`` are CELLDEPTH_* settings (name
    without prefix, e.g. ``body_deadline_s=3``). The child starts with the desktop soft limit
    of open files, or with soft and hard limit ``nofile``."""
    started: list[Running] = []

    def start(nofile: int | None = None, **settings: object) -> Running:
        env = {
            "CELLDEPTH_MODEL": str(tmp_path / "no-model.onnx"),
            "CELLDEPTH_THREADS": "1",
            "CELLDEPTH_WORKERS": "1",
            "OMP_NUM_THREADS": "1",
            **{f"CELLDEPTH_{k.upper()}": str(v) for k, v in settings.items()},
        }
        launch = Launch(
            env,
            grpc=False,
            inherit=False,
            command=(sys.executable, "-m", "celldepth.cli", "serve"),
            preexec_fn=_open_files_limit(nofile),
            ready_timeout_s=READY_TIMEOUT_S,
            poll_s=0.1,
        )
        served = launch.start(tmp_path / f"server-{len(started)}.log")
        running = Running(served.proc, served.base_url, served.http_port, served.log)
        started.append(running)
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
