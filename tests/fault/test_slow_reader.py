"""A client that asks for a large answer (a 2048 x 2048 float32 .npy, 16 MiB) and then reads it
a few bytes at a time is cut off within the send timeout: the connection is reset before the
answer is through, the event is counted in /metrics, and meanwhile other clients are answered
at once (the worker is free; the event loop is not blocked)."""

from __future__ import annotations

import base64
import contextlib
import json
import re
import socket
import time
from collections.abc import Callable

import cv2
import httpx
import numpy as np

from tests.fault.conftest import Running, post_head, read_response

SEND_TIMEOUT_S = 3.0
SIDE = 2048  # pixels: the default max_pixels, so the answer is 16 MiB
READ_BYTES, READ_EVERY_S = 64, 0.5  # ~128 B/s: the answer would take 1.5 days
WAIT_S = SEND_TIMEOUT_S + 10.0  # bound on the wait for the cut
SLACK_S = 2.5  # the cut may come this much after the timeout (polling, a loaded machine)
COUNTER = 'celldepth_connection_events_total{event="send_timed_out"}'


def big_request() -> bytes:
    """JSON body of POST /v1/complete: a SIDE x SIDE grey PNG and 8 contacts, method nearest."""
    rng = np.random.default_rng(3)
    image = (np.add.outer(np.arange(SIDE), np.arange(SIDE)) % 256).astype(np.uint8)
    ok, png = cv2.imencode(".png", image)
    assert ok
    points = [(0, 0), (SIDE - 1, 0), (0, SIDE - 1), (SIDE - 1, SIDE - 1)]
    points += [(int(x), int(y)) for x, y in rng.integers(0, SIDE, size=(4, 2))]
    contacts = [{"x": x, "y": y, "height_um": 1.0 + (x + y) / SIDE} for x, y in points]
    body = {"image_b64": base64.b64encode(png.tobytes()).decode(), "contacts": contacts}
    return json.dumps({**body, "method": "nearest"}).encode()


def read_head(sock: socket.socket) -> tuple[bytes, bytes]:
    """(status line and headers, the body bytes that came with them), reading until CRLFCRLF."""
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = sock.recv(4096)
        assert chunk, data[:300]
        data += chunk
    head, _, rest = data.partition(b"\r\n\r\n")
    return head, rest


def sent_events(server: Running) -> float:
    """The server's count of connections reset for an unread answer (0 before the first)."""
    text = httpx.get(server.url + "/metrics", timeout=5.0).text
    found = re.search(re.escape(COUNTER) + r" ([0-9.e+]+)", text)
    return float(found.group(1)) if found else 0.0


def small_complete(server: Running) -> float:
    """Seconds a small POST /v1/complete of another client takes (asserting its 200)."""
    contacts = [{"x": x, "y": y, "height_um": 1.0} for x, y in [(0, 0), (15, 0), (0, 15), (9, 7)]]
    ok, png = cv2.imencode(".png", np.full((16, 16), 128, np.uint8))
    assert ok
    body = {"image_b64": base64.b64encode(png.tobytes()).decode(), "contacts": contacts}
    start = time.monotonic()
    resp = httpx.post(server.url + "/v1/complete", json={**body, "method": "nearest"}, timeout=5)
    assert resp.status_code == 200, resp.text[:300]
    return time.monotonic() - start


def test_unread_answer_is_reset_within_the_send_timeout(serve: Callable[..., Running]) -> None:
    server = serve(send_timeout_s=SEND_TIMEOUT_S, header_timeout_s=30, keep_alive_s=30)
    body = big_request()
    slow = socket.socket()
    slow.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # little room in the kernel
    slow.settimeout(WAIT_S)
    slow.connect(("127.0.0.1", server.port))
    try:
        slow.sendall(post_head(server.port, len(body), "Accept: application/x-npy\r\n") + body)
        head, got = read_head(slow)
        answered = time.monotonic()
        assert head.startswith(b"HTTP/1.1 200"), head[:300]
        declared = re.search(rb"content-length: (\d+)", head.lower())
        assert declared, head[:300]
        length = int(declared.group(1))
        assert length > SIDE * SIDE * 4
        slow.settimeout(READ_EVERY_S)
        others: list[float] = []
        cut_after = None
        while time.monotonic() - answered < WAIT_S:
            with contextlib.suppress(TimeoutError):  # nothing yet: read again later
                got += slow.recv(READ_BYTES)
            others.append(small_complete(server))
            if sent_events(server) >= 1:
                cut_after = time.monotonic() - answered
                break
            time.sleep(READ_EVERY_S)
        assert cut_after is not None, f"not cut within {WAIT_S:g} s of the answer's start"
        slow.settimeout(5.0)
        got += read_response(slow)  # what the kernel still held, then the reset or EOF
    finally:
        slow.close()
    print(
        f"\nanswer of {length} bytes cut after {cut_after:.1f} s with {len(got)} bytes read "
        f"(send timeout {SEND_TIMEOUT_S:g} s); other clients' requests meanwhile: "
        f"{len(others)}, slowest {max(others):.3f} s"
    )
    assert SEND_TIMEOUT_S - 0.5 <= cut_after <= SEND_TIMEOUT_S + SLACK_S
    assert len(got) < length
    assert len(others) >= 2 and max(others) < 2.0, others
    log = server.log_text()
    assert "answer was unread" in log and "Traceback" not in log, log[-3000:]
    assert server.stop() == 0
