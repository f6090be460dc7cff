"""Header timeout, keep-alive timeout and the connection limit of a live ``celldepth serve``."""

from __future__ import annotations

import json
import re
import socket
import time
from collections.abc import Callable

import httpx

from tests.fault.conftest import Running, post_head, read_response

HEADER_TIMEOUT_S = 1.0
WAIT_S = HEADER_TIMEOUT_S + 4.0  # bound on every wait for the server to act


def connect(server: Running) -> socket.socket:
    return socket.create_connection(("127.0.0.1", server.port), timeout=WAIT_S)


def hold(server: Running) -> socket.socket:
    """A connection whose request is in the handler, waiting for its body (100 Continue)."""
    sock = connect(server)
    sock.sendall(post_head(server.port, 1000, "Expect: 100-continue\r\n"))
    assert sock.recv(4096).startswith(b"HTTP/1.1 100 Continue")
    return sock


def get(sock: socket.socket, port: int, path: str = "/healthz") -> bytes:
    """One keep-alive GET on ``sock``: the whole response (by its Content-Length)."""
    sock.sendall(f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n".encode())
    answer = b""
    while b"\r\n\r\n" not in answer:
        chunk = sock.recv(65536)
        assert chunk, answer
        answer += chunk
    head, _, body = answer.partition(b"\r\n\r\n")
    length = re.search(rb"content-length: (\d+)", head.lower())
    assert length, head
    while len(body) < int(length.group(1)):
        chunk = sock.recv(65536)
        assert chunk, answer
        body += chunk
    return head + b"\r\n\r\n" + body


def test_incomplete_headers_get_408_and_silent_connections_are_closed(
    serve: Callable[..., Running],
) -> None:
    server = serve(header_timeout_s=HEADER_TIMEOUT_S)
    with connect(server) as slow, connect(server) as silent:
        start = time.monotonic()
        slow.sendall(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n")  # never ends the headers
        answer = read_response(slow)
        took = time.monotonic() - start
        assert read_response(silent) == b""  # closed without a word
    head, _, body = answer.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 408"), answer[:300]
    assert [e["field"] for e in json.loads(body)["errors"]] == ["headers"]
    assert took < WAIT_S
    assert server.stop() == 0


def test_idle_keep_alive_connection_is_closed(serve: Callable[..., Running]) -> None:
    server = serve(keep_alive_s=1, header_timeout_s=30)
    with connect(server) as sock:
        assert get(sock, server.port).startswith(b"HTTP/1.1 200")
        start = time.monotonic()
        assert read_response(sock) == b""
        took = time.monotonic() - start
    assert took < 3.0, f"closed after {took:.1f} s (keep-alive 1 s; uvicorn's default is 5 s)"


def test_connection_limit_closes_the_idle_one_then_answers_503(
    serve: Callable[..., Running],
) -> None:
    server = serve(max_connections=3, header_timeout_s=30)
    idle = connect(server)
    busy = [hold(server), hold(server)]
    try:
        time.sleep(0.2)  # the idle connection is the oldest idle one
        with connect(server) as newcomer:
            assert get(newcomer, server.port).startswith(b"HTTP/1.1 200")
            assert read_response(idle) == b""  # closed to make room
            busy.append(hold(server))
            with connect(server) as refused:
                answer = read_response(refused)
            assert answer.startswith(b"HTTP/1.1 503"), answer[:300]
            assert b"retry-after: 1" in answer.lower()
    finally:
        idle.close()
        for sock in busy:
            sock.close()
    assert httpx.get(server.url + "/healthz", timeout=WAIT_S).status_code == 200
    assert server.stop() == 0
