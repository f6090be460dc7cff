"""20,000 idle TCP connections (as many as the hard limit of open files allows) must not stop a
new client from being served, and must not flood the server's log, even when the server runs
out of open files."""

from __future__ import annotations

import errno
import json
import selectors
import socket
import time
from collections.abc import Callable

import httpx

from tests.fault.conftest import Running, raise_nofile

IDLE = 20_000
RESERVE_FDS = 200  # pytest, httpx, the log file, the probe
CONNECT_WAIT_S = 30.0
LOG_LIMIT_BYTES = 1_000_000


def open_idle(port: int, count: int) -> list[socket.socket]:
    """``count`` connections to 127.0.0.1:port that never send a byte; waits (bounded) until the
    kernel reports each connected or failed. Returns the open sockets."""
    socks: list[socket.socket] = []
    sel = selectors.DefaultSelector()
    for _ in range(count):
        sock = socket.socket()
        sock.setblocking(False)
        code = sock.connect_ex(("127.0.0.1", port))
        if code not in (0, errno.EINPROGRESS):
            sock.close()
            break
        socks.append(sock)
        sel.register(sock, selectors.EVENT_WRITE)
    deadline = time.monotonic() + CONNECT_WAIT_S
    pending = len(socks)
    while pending and time.monotonic() < deadline:
        for key, _ in sel.select(timeout=1.0):
            sel.unregister(key.fileobj)
            pending -= 1
    sel.close()
    return socks


def test_idle_connections_do_not_starve_a_new_client(serve: Callable[..., Running]) -> None:
    limit = raise_nofile(IDLE + RESERVE_FDS)
    count = min(IDLE, limit - RESERVE_FDS)
    server = serve()
    socks = open_idle(server.port, count)
    try:
        start = time.perf_counter()
        with httpx.Client(timeout=10.0) as client:
            answer = client.get(server.url + "/v1/model")
        latency = time.perf_counter() - start
        print(
            f"\n{len(socks)} idle connections open (asked {IDLE}, soft limit {limit}); "
            f"a new client's GET /v1/model answered in {latency * 1000:.0f} ms"
        )
        assert answer.status_code == 200, answer.text
        assert latency < 5.0, f"served after {latency:.1f} s"
    finally:
        for sock in socks:
            sock.close()
    assert server.stop() == 0
    size = server.log.stat().st_size
    print(f"server log: {size} bytes")
    assert size < LOG_LIMIT_BYTES, server.log_text()[-2000:]


def test_accept_errors_are_rate_limited_when_open_files_run_out(
    serve: Callable[..., Running],
) -> None:
    """Hard limit 300 open files: bursts of idle connections make accept() fail (EMFILE);
    the log gets one line per 10 s with a count, and the server still serves."""
    raise_nofile(3000 + RESERVE_FDS)
    server = serve(nofile=300)
    start = time.monotonic()
    socks = open_idle(server.port, 3000)
    try:
        with httpx.Client(timeout=10.0) as client:
            answer = client.get(server.url + "/v1/model")
        assert answer.status_code == 200, answer.text
    finally:
        for sock in socks:
            sock.close()
    assert server.stop() == 0
    took = time.monotonic() - start
    lines = [json.loads(line) for line in server.log_text().splitlines() if line.startswith("{")]
    accept = [r for r in lines if r["msg"].startswith("socket.accept() out of system resource")]
    left = lines[-1].get("log_suppressed", {})  # the "stopped" line: counts not yet logged
    counted = len(accept) + sum(r.get("suppressed", 0) for r in accept)
    counted += sum(n for kind, n in left.items() if "socket.accept()" in kind)
    print(f"\n{len(accept)} accept-error lines for >= {counted} failed accepts in {took:.0f} s")
    assert accept, "no accept error: the test did not exhaust the server's open files"
    assert counted > len(accept), "failed accepts are counted, not logged one by one"
    assert len(accept) <= took / 10 + 2
    assert server.log.stat().st_size < LOG_LIMIT_BYTES
