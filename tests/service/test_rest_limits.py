"""Body limits and timeouts of the REST middleware (413 / 408 naming the field, the total body
deadline, the drain cutoff), /docs off by default, and the rate-limited log filter."""

from __future__ import annotations

import asyncio
import json
import logging
import math
from collections.abc import Callable, Iterator, MutableMapping
from typing import Any

import pytest
from fastapi.testclient import TestClient

from celldepth.api.rest.middleware import Drain, RequestContextMiddleware
from celldepth.core.errors import RequestTimeout
from celldepth.logs import RateLimitFilter
from celldepth.metrics import Metrics

Message = MutableMapping[str, Any]


def test_413_names_content_length_or_body(rest: Callable[..., TestClient]) -> None:
    client = rest(max_body_bytes=64 * 1024)
    big = b"\0" * (100 * 1024)
    declared = client.post("/v1/complete", content=big, headers={"Content-Type": "image/png"})
    assert declared.status_code == 413
    assert [e["field"] for e in declared.json()["errors"]] == ["Content-Length"]

    def chunks() -> Iterator[bytes]:  # no Content-Length
        for _ in range(4):
            yield b"\0" * (32 * 1024)

    headers = {"Content-Type": "application/json"}
    streamed = client.post("/v1/complete", content=chunks(), headers=headers)
    assert streamed.status_code == 413, streamed.text
    assert [e["field"] for e in streamed.json()["errors"]] == ["body"]
    assert streamed.headers["connection"] == "close"


def test_docs_are_off_unless_enabled(rest: Callable[..., TestClient]) -> None:
    default = rest()
    assert default.get("/docs").status_code == 404 and default.get("/redoc").status_code == 404
    assert default.get("/openapi.json").status_code == 200
    assert rest(docs=True).get("/docs").status_code == 200


async def _drive(
    middleware: RequestContextMiddleware, chunks: list[tuple[float, bytes]], drain: Drain | None
) -> list[Message]:
    """Run one POST through ``middleware``; ``chunks`` are (delay s, bytes) of the body."""
    sent: list[Message] = []
    pending = list(chunks)
    if drain is not None:
        drain.bind(asyncio.get_running_loop())

    async def receive() -> Message:
        if not pending:
            await asyncio.Event().wait()  # the client sends nothing more
        delay, data = pending.pop(0)
        await asyncio.sleep(delay)
        return {"type": "http.request", "body": data, "more_body": True}

    async def send(message: Message) -> None:
        sent.append(message)

    scope = {
        "type": "http",
        "method": "POST",
        "path": "/v1/complete",
        "headers": [(b"content-length", b"1000")],
    }
    await middleware(scope, receive, send)
    return sent


async def read_body(scope: Any, receive: Any, send: Any) -> None:
    """An app that reads the whole body, then answers 200."""
    while (await receive()).get("more_body"):
        pass
    await send({"type": "http.response.start", "status": 200, "headers": []})
    await send({"type": "http.response.body", "body": b"ok"})


def _middleware(app: Any, **kwargs: Any) -> RequestContextMiddleware:
    options: dict[str, Any] = {
        "max_body_bytes": 10**6,
        "body_timeout_s": 10.0,
        "body_deadline_s": math.inf,
        **kwargs,
    }
    return RequestContextMiddleware(app, metrics=Metrics(), model_version=lambda: "test", **options)


def test_total_body_deadline_cuts_a_trickle() -> None:
    """A byte every 0.05 s never trips the 10 s idle timeout, but the 0.5 s deadline holds."""
    trickle = [(0.05, b"x")] * 200
    with pytest.raises(RequestTimeout) as info:
        asyncio.run(_drive(_middleware(read_body, body_deadline_s=0.5), trickle, None))
    assert [e.field for e in info.value.errors] == ["body"]
    assert "0.5 s" in info.value.detail


def test_drain_cutoff_answers_503_and_closes() -> None:
    drain = Drain()

    async def run() -> list[Message]:
        task = asyncio.ensure_future(_drive(_middleware(read_body, drain=drain), [], drain))
        await asyncio.sleep(0.05)
        drain.begin(0.1)  # cutoff 0.1 - 0.025 s later
        return await asyncio.wait_for(task, 5)

    sent = asyncio.run(run())
    start = sent[0]
    assert start["status"] == 503
    headers = dict(start["headers"])
    assert headers[b"connection"] == b"close" and headers[b"retry-after"] == b"1"
    problem = json.loads(sent[1]["body"])
    assert [e["field"] for e in problem["errors"]] == ["body"]


def test_rate_limit_filter_passes_one_line_per_interval_with_a_count() -> None:
    now = [0.0]
    limiter = RateLimitFilter(every_s=10.0, clock=lambda: now[0])

    def record(msg: str, level: int = logging.ERROR) -> logging.LogRecord:
        return logging.LogRecord("asyncio", level, __file__, 1, msg, None, None)

    flood = "socket.accept() out of system resource\nsocket: <fd=6>"
    passed = [r for r in (record(flood) for _ in range(10_000)) if limiter.filter(r)]
    assert len(passed) == 1 and passed[0].fields == {"suppressed": 0}  # type: ignore[attr-defined]
    assert limiter.filter(record("another kind"))
    assert limiter.filter(record(flood, logging.INFO))  # below WARNING: never limited
    now[0] = 10.5
    later = record(flood)
    assert limiter.filter(later) and later.fields == {"suppressed": 9_999}  # type: ignore[attr-defined]
