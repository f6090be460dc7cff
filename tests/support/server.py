"""A real ``celldepth serve`` subprocess on free loopback ports, for the suites that test the
product as it is run (contract, hostile, browser, fault).

:class:`Launch` says how to start one: ``CELLDEPTH_*`` settings, bearer token, gRPC on or off,
what of this process's environment it inherits, the command, the readiness wait.
``Launch.start`` picks free ports, starts the server with its stdout and stderr in a log file
and waits until ``GET /readyz`` answers 200; ``Launch.serving`` does the same in a temporary
folder (its working directory and the log's) and stops the server at the end.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import NoReturn

import httpx
import pytest

HOST = "127.0.0.1"
READY_TIMEOUT_S = 90.0
LOG_TAIL_CHARS = 4000


def free_port() -> int:
    """A TCP port of 127.0.0.1 that is free now (another process may take it before use)."""
    with socket.socket() as sock:
        sock.bind((HOST, 0))
        return int(sock.getsockname()[1])


def serve_command() -> list[str]:
    """``celldepth serve`` as installed beside this Python, on PATH, or as a module."""
    script = Path(sys.executable).with_name("celldepth")
    if script.exists():
        return [str(script), "serve"]
    found = shutil.which("celldepth")
    return [found, "serve"] if found else [sys.executable, "-m", "celldepth.cli", "serve"]


def wait_ready(
    base_url: str,
    proc: subprocess.Popen[bytes] | None = None,
    timeout_s: float = READY_TIMEOUT_S,
    poll_s: float = 0.25,
) -> bool:
    """Poll ``GET /readyz`` every ``poll_s`` s: True once it answers 200; False when ``proc``
    exits first or ``timeout_s`` s pass."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            return False
        try:
            if httpx.get(f"{base_url}/readyz", timeout=2.0).status_code == 200:
                return True
        except httpx.TransportError:
            pass
        time.sleep(poll_s)
    return False


def fail_unready(
    base_url: str,
    proc: subprocess.Popen[bytes] | None = None,
    log: Path | None = None,
    timeout_s: float = READY_TIMEOUT_S,
) -> NoReturn:
    """Fail the test: the server exited or is not ready in time; the end of its log."""
    status = None if proc is None else proc.poll()
    why = f"not ready within {timeout_s:.0f} s" if status is None else f"exited ({status})"
    tail = log.read_text(errors="replace")[-LOG_TAIL_CHARS:] if log and log.exists() else ""
    pytest.fail(f"server at {base_url} {why}\n{tail}")


def stop(proc: subprocess.Popen[bytes], timeout_s: float = 20.0, strict: bool = False) -> int:
    """SIGTERM (if still running), wait ``timeout_s`` s, else SIGKILL; the exit status.
    ``strict``: re-raise the ``TimeoutExpired`` after the kill (a test of the graceful exit)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        status = proc.wait()
        if strict:
            raise
        return status


@dataclass(frozen=True)
class Served:
    """A ready server: its process, REST root (no trailing slash), ports and log file."""

    proc: subprocess.Popen[bytes]
    base_url: str
    http_port: int
    grpc_port: int  # -1: gRPC off
    log: Path

    @property
    def grpc_target(self) -> str:
        return f"{HOST}:{self.grpc_port}"


@dataclass(frozen=True)
class Launch:
    """How to start ``celldepth serve`` (see the module docstring).

    ``settings`` are environment variables for the server (``CELLDEPTH_*``, ``OMP_*``), over
    this process's environment less ``drop`` (less every ``CELLDEPTH_*`` when not
    ``inherit``). ``token`` None: no ``CELLDEPTH_API_TOKEN`` is set here. ``command`` empty:
    :func:`serve_command`. ``attempts``: starts on fresh ports when the server exits before it
    is ready (a port taken meanwhile).
    """

    settings: Mapping[str, str] = field(default_factory=dict)
    token: str | None = None
    grpc: bool = True
    drop: tuple[str, ...] = ("CELLDEPTH_CAPTURE_DIR",)  # no samples captured by tests
    inherit: bool = True
    command: tuple[str, ...] = ()
    preexec_fn: Callable[[], None] | None = None
    ready_timeout_s: float = READY_TIMEOUT_S
    poll_s: float = 0.25
    attempts: int = 1

    def env(self, http_port: int, grpc_port: int) -> dict[str, str]:
        """The server's environment for these ports (``grpc_port`` -1: gRPC off)."""
        env = {
            k: v
            for k, v in os.environ.items()
            if k not in self.drop and (self.inherit or not k.startswith("CELLDEPTH_"))
        }
        env.update(self.settings)
        env.update(CELLDEPTH_HTTP_HOST=HOST, CELLDEPTH_HTTP_PORT=str(http_port))
        if grpc_port >= 0:
            env["CELLDEPTH_GRPC_HOST"] = HOST
        env["CELLDEPTH_GRPC_PORT"] = str(grpc_port)
        if self.token is not None:
            env["CELLDEPTH_API_TOKEN"] = self.token
        return env

    def start(self, log: Path, cwd: Path | None = None) -> Served:
        """A ready server writing stdout and stderr to ``log``; fails the test if none gets
        ready (the server is stopped then)."""
        for _ in range(self.attempts):
            http_port, grpc_port = free_port(), free_port() if self.grpc else -1
            with log.open("wb") as out:
                proc = subprocess.Popen(
                    list(self.command) or serve_command(),
                    env=self.env(http_port, grpc_port),
                    stdout=out,
                    stderr=subprocess.STDOUT,
                    cwd=cwd,
                    preexec_fn=self.preexec_fn,
                )
            served = Served(proc, f"http://{HOST}:{http_port}", http_port, grpc_port, log)
            try:
                ready = wait_ready(served.base_url, proc, self.ready_timeout_s, self.poll_s)
            except BaseException:
                stop(proc)
                raise
            if ready:
                return served
            if proc.poll() is None:  # running, but not ready in time: no retry
                try:
                    fail_unready(served.base_url, proc, log, self.ready_timeout_s)
                finally:
                    stop(proc)
        fail_unready(served.base_url, proc, log, self.ready_timeout_s)

    @contextmanager
    def serving(self, prefix: str, stop_timeout_s: float = 20.0) -> Iterator[Served]:
        """A ready server in a fresh temporary folder ``prefix…`` (its working directory and
        ``server.log``), stopped (SIGTERM, SIGKILL after ``stop_timeout_s`` s) at the end."""
        with tempfile.TemporaryDirectory(prefix=prefix) as tmp:
            served = self.start(Path(tmp) / "server.log", cwd=Path(tmp))
            try:
                yield served
            finally:
                stop(served.proc, stop_timeout_s)
