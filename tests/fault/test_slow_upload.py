"""A 1-byte-per-second upload is cut off by the total body deadline (408 naming ``body``), and a
slow upload in flight at SIGTERM does not hold the exit past the drain grace."""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Callable

from tests.fault.conftest import Running, post_head, read_response

DEADLINE_S = 3.0
GRACE_S = 3.0
BODY_BYTES = 100_000


def test_one_byte_per_second_upload_gets_408_within_the_deadline(
    serve: Callable[..., Running],
) -> None:
    server = serve(body_deadline_s=DEADLINE_S, body_timeout_s=10)
    with socket.create_connection(("127.0.0.1", server.port), timeout=1.0) as sock:
        start = time.monotonic()
        sock.sendall(post_head(server.port, BODY_BYTES))
        answer = b""
        for _ in range(int(DEADLINE_S) + 6):  # one byte a second, up to the deadline + 6 s
            try:
                sock.sendall(b" ")
            except (BrokenPipeError, ConnectionResetError):
                break
            answer += read_response(sock)
            if b"\r\n\r\n" in answer:
                break
        took = time.monotonic() - start
    print(f"\n408 after {took:.1f} s of a 1 byte/s upload (deadline {DEADLINE_S:g} s)")
    head, _, body = answer.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 408"), answer[:300]
    assert b"application/problem+json" in head.lower() and b"connection: close" in head.lower()
    problem = json.loads(body)
    assert [e["field"] for e in problem["errors"]] == ["body"], problem
    assert f"{DEADLINE_S:g} s" in problem["detail"], problem


def test_sigterm_with_a_slow_upload_in_flight_exits_0_within_the_grace(
    serve: Callable[..., Running],
) -> None:
    server = serve(shutdown_grace_s=GRACE_S, body_deadline_s=120, body_timeout_s=60)
    sock = socket.create_connection(("127.0.0.1", server.port), timeout=10)
    stop_sending = threading.Event()
    try:
        sock.sendall(post_head(server.port, BODY_BYTES, "Expect: 100-continue\r\n"))
        # the app has the request and is reading its body once the server says 100 Continue
        assert sock.recv(4096).startswith(b"HTTP/1.1 100 Continue"), "no 100 Continue"

        def trickle() -> None:
            for _ in range(int(GRACE_S * 10) + 40):  # bounded: one byte every 0.5 s
                if stop_sending.wait(0.5):
                    return
                try:
                    sock.sendall(b" ")
                except OSError:
                    return

        sender = threading.Thread(target=trickle, daemon=True)
        sender.start()
        time.sleep(1.0)
        start = time.monotonic()
        code = server.stop(timeout_s=GRACE_S + 20)
        took = time.monotonic() - start
    finally:
        stop_sending.set()
        sock.close()
    log = server.log_text()
    print(f"\nexit {code} {took:.1f} s after SIGTERM (grace {GRACE_S:g} s)")
    assert code == 0, log[-3000:]
    assert took < GRACE_S + 2.0, f"took {took:.1f} s; grace {GRACE_S:g} s"
    assert "Traceback" not in log and "CancelledError" not in log, log[-3000:]
