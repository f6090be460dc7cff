"""`celldepth serve`: settings from env and flags; one process, both transports; SIGTERM drains."""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import grpc
import httpx
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc

from service.serve import add_arguments, settings_from
from service.settings import Settings, available_cores
from tests.service.conftest import CONTACTS, make_image, png


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return parser.parse_args(argv)


def test_env_then_flags(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CELLDEPTH_HTTP_PORT", "9000")
    monkeypatch.setenv("CELLDEPTH_GRPC_HOST", "0.0.0.0")
    monkeypatch.setenv("CELLDEPTH_API_TOKEN", "env-token")
    s = settings_from(parse(["--http-port", "9100", "--capture-dir", "captured"]))
    assert (s.http_port, s.grpc_host, s.token()) == (9100, "0.0.0.0", "env-token")
    assert s.capture_dir == Path("captured") and s.grpc_max_message_bytes == 64 * 1024 * 1024


def test_defaults() -> None:
    s = Settings()
    assert (s.http_host, s.http_port, s.grpc_port) == ("127.0.0.1", 8080, 50051)
    assert s.threads == available_cores() and s.token() is None and s.capture_dir is None
    # drain well inside a 30 s kill timeout; only loopback Host names; no CDN-backed /docs
    assert s.shutdown_grace_s == 20 and s.allowed_hosts == "127.0.0.1,localhost,::1"
    assert s.allowed_origins == "" and not s.docs


def test_invalid_setting_exits_2(monkeypatch: pytest.MonkeyPatch) -> None:
    from service.serve import run

    monkeypatch.setenv("CELLDEPTH_QUEUE_SIZE", "0")
    assert run(parse([])) == 2


def test_broken_model_exits_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"junk")
    cmd = [sys.executable, "-m", "service.cli", "serve", "--model", str(bad), "--http-port", "0"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "cannot load ONNX model" in done.stderr


def _start(extra: list[str]) -> tuple[subprocess.Popen[str], str, str, list[str]]:
    cmd = [sys.executable, "-m", "service.cli", "serve", "--http-port", "0", "--grpc-port", "0"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "CELLDEPTH_MODEL": "/nonexistent.onnx"}
    proc = subprocess.Popen([*cmd, *extra], stderr=subprocess.PIPE, text=True, env=env)
    assert proc.stderr is not None
    log: list[str] = []
    while True:
        line = proc.stderr.readline()
        assert line, "server exited: " + "".join(log)
        log.append(line)
        found = re.search(r'"http_port": (\d+), "grpc_port": (\d+)', line)
        if found:
            break
    threading.Thread(target=lambda: log.extend(proc.stderr), daemon=True).start()  # type: ignore[arg-type]
    http, grpc_port = found.groups()
    url = f"http://127.0.0.1:{http}"
    deadline = time.monotonic() + 60
    while httpx.get(url + "/readyz").status_code != 200:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    return proc, url, f"127.0.0.1:{grpc_port}", log


def _hold(url: str, files: dict[str, tuple[str, bytes]]) -> tuple[socket.socket, bytes]:
    """Send the headers of a multipart POST /v1/complete with ``Expect: 100-continue`` and
    return (socket, body) once the server answers 100 Continue: the request has passed the
    admission check and the handler is waiting for its body."""
    request = httpx.Request(
        "POST",
        url + "/v1/complete",
        files=files,
        data={"method": "nearest"},
        headers={"Expect": "100-continue", "Connection": "close"},
    )
    body = request.read()
    head = "".join(f"{k}: {v}\r\n" for k, v in request.headers.items())
    sock = socket.create_connection((request.url.host, request.url.port or 80), timeout=60)
    sock.sendall(f"POST /v1/complete HTTP/1.1\r\n{head}\r\n".encode())
    interim = b""
    while b"\r\n\r\n" not in interim:
        chunk = sock.recv(4096)
        assert chunk, "server closed before asking for the body"
        interim += chunk
    assert interim.startswith(b"HTTP/1.1 100 "), interim[:200]
    return sock, body


def _finish(sock: socket.socket, body: bytes) -> int:
    """Send the held request's body; the final status code (the server closes afterwards)."""
    with sock:
        sock.sendall(body)
        answer = b""
        while chunk := sock.recv(65536):
            answer += chunk
    return int(answer.split(b" ", 2)[1]) if answer.startswith(b"HTTP/1.1 ") else -1


def test_sigterm_finishes_admitted_requests_then_exits_0() -> None:
    """Three requests inside the handler at SIGTERM (event: 100 Continue) are all answered 200
    before the process exits 0."""
    proc, url, target, log = _start(["--workers", "1", "--threads", "1", "--queue-size", "4"])
    try:
        with grpc.insecure_channel(target) as channel:
            check = health_pb2.HealthCheckRequest(service="celldepth.v1.DepthCompletion")
            status = health_pb2_grpc.HealthStub(channel).Check(check, timeout=5).status
            assert status == health_pb2.HealthCheckResponse.SERVING
        image = png(make_image(1024, 1024))
        contacts = json.dumps(
            [{**c, "x": c["x"] * 16, "y": c["y"] * 16} for c in CONTACTS]
        ).encode()
        files = {"image": ("a.png", image), "contacts": ("c.json", contacts)}
        held = [_hold(url, files) for _ in range(3)]
        proc.send_signal(signal.SIGTERM)
        codes = [_finish(sock, body) for sock, body in held]
        assert proc.wait(60) == 0
    finally:
        proc.kill()
    assert codes == [200, 200, 200]
    assert any('"all_requests_finished": true' in line for line in log), "".join(log[-5:])
