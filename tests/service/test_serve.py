"""`celldepth serve`: settings from env and flags; one process, both transports; SIGTERM drains;
warm-up logged; live model swap (admin route, SIGHUP) in a real server process."""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import grpc
import httpx
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc

from celldepth.serve import add_arguments, settings_from
from celldepth.settings import BUNDLED_MODEL, Settings, available_cores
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
    from celldepth.serve import run

    monkeypatch.setenv("CELLDEPTH_QUEUE_SIZE", "0")
    assert run(parse([])) == 2


def test_broken_model_exits_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"junk")
    cmd = [sys.executable, "-m", "celldepth.cli", "serve", "--model", str(bad), "--http-port", "0"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "cannot load ONNX model" in done.stderr


def _start(
    extra: list[str], env_extra: dict[str, str] | None = None
) -> tuple[subprocess.Popen[str], str, str, list[str]]:
    cmd = [sys.executable, "-m", "celldepth.cli", "serve", "--http-port", "0", "--grpc-port", "0"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "CELLDEPTH_MODEL": "/nonexistent.onnx"}
    env.update(env_extra or {})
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


TOKEN = "s3cret"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def _retag(source: Path, out: Path, version: str, tta: str) -> Path:
    """`celldepth-train retag`: the same weights under another version and ensemble."""
    pytest.importorskip("onnx")
    cmd = [sys.executable, "-m", "celldepth.training.cli", "retag", str(source), "--out", str(out)]
    done = subprocess.run(
        [*cmd, "--version", version, "--tta", tta], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    return out


def _log_line(log: list[str], msg: str, since: int = 0) -> tuple[int, dict[str, Any]]:
    """(index, record) of the first JSON log line from ``since`` on whose msg starts with
    ``msg``, waiting for it up to 30 s."""
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        for i, line in enumerate(list(log)[since:], since):
            if line.startswith("{") and json.loads(line)["msg"].startswith(msg):
                return i, dict(json.loads(line))
        time.sleep(0.05)
    raise AssertionError(f"no {msg!r} log line in: " + "".join(log[-10:]))


def _load(url: str, target: str, n: int, out: list[tuple[str, str, str]]) -> None:
    """n REST and n gRPC completions: (version named beside the body, body version, tta)."""
    from celldepth.api.grpc.build import load

    pb2, pb2_grpc = load()
    files: dict[str, tuple[str, bytes | str]] = {
        "image": ("i.png", png(make_image())),
        "contacts": ("c.json", json.dumps(CONTACTS)),
    }
    headers = {**AUTH, "Accept": "application/json"}
    contacts = [pb2.Contact(x=c["x"], y=c["y"], height_um=c["height_um"]) for c in CONTACTS]
    req = pb2.CompleteRequest(image=png(make_image()), contacts=contacts)
    with grpc.insecure_channel(target) as channel, httpx.Client(timeout=60) as client:
        stub = pb2_grpc.DepthCompletionStub(channel)
        for _ in range(n):
            resp = client.post(url + "/v1/complete", files=files, headers=headers)
            assert resp.status_code == 200, resp.text
            body = resp.json()
            out.append((resp.headers["x-model-version"], body["model"]["version"], body["tta"]))
            answer, call = stub.Complete.with_call(
                req, timeout=60, metadata=(("authorization", f"Bearer {TOKEN}"),)
            )
            meta = dict(call.initial_metadata())
            out.append((meta["x-model-version"], answer.model.version, answer.tta))


def _version(url: str) -> str:
    return str(httpx.get(url + "/v1/model", headers=AUTH).json()["version"])


def test_warm_up_log_admin_swap_and_sighup_reload(tmp_path: Path) -> None:
    """A real server logs its warm-up; swaps under load lose no request and every answer is
    consistent (version beside the body = body's; each version's own default ensemble); SIGHUP
    reloads the --model file; a broken file leaves the old model serving, logged at error."""
    served = tmp_path / "served.onnx"
    shutil.copyfile(BUNDLED_MODEL, served)
    first = _retag(served, tmp_path / "first.onnx", "8.0.0-test", "d4")
    shutil.copyfile(first, served)
    second = _retag(served, tmp_path / "second.onnx", "9.0.0-test", "none")
    tta = {"8.0.0-test": "d4", "9.0.0-test": "none", "9.1.0-test": "hflip"}
    flags = ["--model", str(served), "--threads", "1", "--workers", "2", "--queue-size", "8"]
    proc, url, target, log = _start(flags, {"CELLDEPTH_API_TOKEN": TOKEN})
    try:
        (at_warm, warming), (at_ready, ready) = (
            _log_line(log, "warming up"),
            _log_line(log, "ready"),
        )
        assert (warming["model"], warming["version"]) == ("celldepth-default", "8.0.0-test")
        assert at_warm < at_ready and isinstance(ready["warmup_ms"], float)
        assert ready["warmup_ms"] > 0
        assert httpx.post(url + "/v1/admin/model", json={"path": str(second)}).status_code == 401

        answers: list[tuple[str, str, str]] = []
        loader = threading.Thread(target=_load, args=(url, target, 10, answers))
        loader.start()
        for path in (second, served, second):
            resp = httpx.post(url + "/v1/admin/model", json={"path": str(path)}, headers=AUTH)
            assert resp.status_code == 200, resp.text
        loader.join(120)
        assert len(answers) == 20 and all(head == body for head, body, _ in answers), answers
        assert all(tta[version] == used for _, version, used in answers), answers
        assert _version(url) == "9.0.0-test" and httpx.get(url + "/readyz").status_code == 200

        _retag(first, tmp_path / "third.onnx", "9.1.0-test", "hflip").replace(served)
        mark = len(log)
        proc.send_signal(signal.SIGHUP)
        deadline = time.monotonic() + 60
        while _version(url) != "9.1.0-test":
            assert time.monotonic() < deadline, "".join(log[-5:])
            time.sleep(0.1)
        _, swapped = _log_line(log, "model swapped", mark)
        assert swapped["old_model"]["version"] == "9.0.0-test"
        assert swapped["new_model"]["version"] == "9.1.0-test"

        served.write_bytes(b"not a model")
        proc.send_signal(signal.SIGHUP)
        _, failed = _log_line(log, "SIGHUP: model not reloaded", mark)
        assert failed["level"] == "error" and "cannot load ONNX model" in str(failed["msg"])
        # the admin route's refusals are the client's errors (422): a warning, not an error
        assert _log_line(log, "model swap failed", mark)[1]["level"] == "warning"
        assert _version(url) == "9.1.0-test" and httpx.get(url + "/readyz").status_code == 200
        metrics = httpx.get(url + "/metrics").text
        assert 'celldepth_model_swaps_total{result="ok"} 4.0' in metrics
        assert 'celldepth_model_swaps_total{result="failed"} 1.0' in metrics
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(60) == 0
    finally:
        proc.kill()
