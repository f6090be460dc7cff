"""Pure-ASGI middleware: request id, streamed body limit, body timeouts, drain cutoff, one JSON
log line and the request metrics per request.

It wraps ``receive`` so the limits hold while the body streams: reading past ``max_body_bytes``
raises PayloadTooLarge inside the handler (-> 413 naming ``body``); no body data for
``body_timeout_s``, or the whole body not in within ``body_deadline_s`` of the request's start,
raises RequestTimeout (-> 408 naming ``body``). An answer sent before the whole body was read
closes the connection. After SIGTERM, a request still running at the drain cutoff (``Drain``)
is cancelled and answered 503, so that the process exits within its grace period.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import re
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from celldepth.api.rest.errors import PROBLEM_JSON, problem_body
from celldepth.core.errors import FieldError, PayloadTooLarge, RequestTimeout
from celldepth.metrics import Metrics

log = logging.getLogger("celldepth.access")
REQUEST_ID = re.compile(r"^[A-Za-z0-9._:-]{1,128}$")
ENDPOINTS = {
    "/v1/complete",
    "/v1/plan",
    "/v1/model",
    "/v1/model/card",
    "/v1/admin/model",
    "/healthz",
    "/readyz",
    "/metrics",
}


def request_id_from(headers: list[tuple[bytes, bytes]]) -> str:
    """The client's X-Request-ID if it is sane (1-128 of [A-Za-z0-9._:-]), else a new uuid4 hex."""
    for key, value in headers:
        if key == b"x-request-id":
            text = value.decode("latin-1").strip()
            if REQUEST_ID.match(text):
                return text
    return uuid.uuid4().hex


class Drain:
    """The drain cutoff: ``begin(grace_s)`` (from any thread, e.g. a signal handler) sets
    ``cutoff`` ``grace_s - min(2, grace_s / 4)`` seconds later on the bound event loop."""

    def __init__(self) -> None:
        self.cutoff = asyncio.Event()
        self._loop: asyncio.AbstractEventLoop | None = None

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop

    def begin(self, grace_s: float) -> None:
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        delay = max(0.0, grace_s - min(2.0, grace_s / 4))
        loop.call_soon_threadsafe(loop.call_later, delay, self.cutoff.set)


@dataclass
class _Exchange:
    """What the middleware knows of one request/response while it runs."""

    body_done: bool
    code: int = 500
    bytes_in: int = 0
    started: bool = False


def _header(scope: Scope, name: bytes) -> bytes | None:
    for key, value in scope["headers"]:
        if key == name:
            return bytes(value)
    return None


class RequestContextMiddleware:
    def __init__(
        self,
        app: ASGIApp,
        *,
        max_body_bytes: int,
        body_timeout_s: float,
        metrics: Metrics,
        model_version: Callable[[], str],
        body_deadline_s: float = math.inf,
        drain: Drain | None = None,
    ) -> None:
        self.app = app
        self.max_body_bytes = max_body_bytes
        self.body_timeout_s = body_timeout_s
        self.body_deadline_s = body_deadline_s
        self.metrics = metrics
        self.model_version = model_version
        self.drain = drain

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        start = time.perf_counter()
        rid = request_id_from(scope["headers"])
        scope.setdefault("state", {})["request_id"] = rid
        declared = self._content_length(scope)
        chunked = _header(scope, b"transfer-encoding") is not None
        ex = _Exchange(body_done=not chunked and not declared)
        extra = [(b"x-request-id", rid.encode())]

        async def send_wrapped(message: Message) -> None:
            if message["type"] == "http.response.start":
                ex.code, ex.started = message["status"], True
                headers = [*message.get("headers", []), *extra]
                if not any(k.lower() == b"x-model-version" for k, _ in headers):
                    # the app names the model that computed the answer; else the current one
                    headers.append((b"x-model-version", self.model_version().encode()))
                if not ex.body_done and not any(k.lower() == b"connection" for k, _ in headers):
                    headers.append((b"connection", b"close"))  # the rest of the body is unread
                message["headers"] = headers
            await send(message)

        try:
            if declared is not None and declared > self.max_body_bytes:
                await self._reject_413(send_wrapped, rid, declared)
            else:
                deadline = time.monotonic() + self.body_deadline_s
                limited = self._limited(receive, ex, deadline)
                await self._until_cutoff(scope, limited, send_wrapped, ex, rid)
        finally:
            self._record(scope, rid, ex, time.perf_counter() - start)

    async def _until_cutoff(
        self, scope: Scope, receive: Receive, send: Send, ex: _Exchange, rid: str
    ) -> None:
        """Run the app; if the drain cutoff comes first, cancel it and answer 503."""
        if self.drain is None:
            await self.app(scope, receive, send)
            return
        task = asyncio.ensure_future(self.app(scope, receive, send))
        cutoff = asyncio.ensure_future(self.drain.cutoff.wait())
        try:
            await asyncio.wait({task, cutoff}, return_when=asyncio.FIRST_COMPLETED)
        except asyncio.CancelledError:
            task.cancel()
            raise
        finally:
            cutoff.cancel()
        if not task.done():
            task.cancel()
            try:
                await task
            except asyncio.CancelledError:
                current = asyncio.current_task()
                if current is not None and current.cancelling():
                    raise
            if not ex.started:
                await self._reject_503(send, rid, ex)
            return
        task.result()

    def _limited(self, receive: Receive, ex: _Exchange, deadline: float) -> Receive:
        async def limited() -> Message:
            if ex.body_done:
                return await receive()
            left = deadline - time.monotonic()
            total = left <= self.body_timeout_s
            try:
                message = await asyncio.wait_for(
                    receive(), max(0.0, min(left, self.body_timeout_s))
                )
            except TimeoutError:
                raise self._timeout(total) from None
            if message["type"] == "http.request":
                ex.bytes_in += len(message.get("body", b""))
                if ex.bytes_in > self.max_body_bytes:
                    reason = f"over the limit of {self.max_body_bytes} bytes"
                    raise PayloadTooLarge(f"request body {reason}", [FieldError("body", reason)])
                ex.body_done = not message.get("more_body", False)
            return message

        return limited

    def _timeout(self, total: bool) -> RequestTimeout:
        if total:
            reason = f"whole body not received within {self.body_deadline_s:g} s"
        else:
            reason = f"no body data for {self.body_timeout_s:g} s"
        return RequestTimeout(f"{reason}; upload aborted", [FieldError("body", reason)])

    @staticmethod
    def _content_length(scope: Scope) -> int | None:
        value = _header(scope, b"content-length")
        try:
            return None if value is None else int(value)
        except ValueError:
            return None

    async def _reject_413(self, send: Send, rid: str, declared: int) -> None:
        reason = f"{declared} is over the limit of {self.max_body_bytes} bytes"
        errors = [FieldError("Content-Length", reason)]
        detail = f"Content-Length {reason}"
        body = problem_body(413, "payload-too-large", "Payload too large", detail, rid, errors)
        await _send_problem(send, 413, body, [])

    async def _reject_503(self, send: Send, rid: str, ex: _Exchange) -> None:
        detail = "the server shut down before this request finished; retry on another instance"
        errors = [] if ex.body_done else [FieldError("body", "upload not finished at shutdown")]
        body = problem_body(503, "not-ready", "Not ready", detail, rid, errors)
        await _send_problem(send, 503, body, [(b"retry-after", b"1"), (b"connection", b"close")])

    def _record(self, scope: Scope, rid: str, ex: _Exchange, seconds: float) -> None:
        path = scope.get("path", "")
        endpoint = path if path in ENDPOINTS else "other"
        self.metrics.observe_request("rest", endpoint, ex.code, seconds)
        client = scope.get("client")
        fields: dict[str, Any] = {
            "request_id": rid,
            "transport": "rest",
            "method": scope.get("method"),
            "path": path,
            "status": ex.code,
            "duration_ms": round(seconds * 1000.0, 2),
            "bytes_in": ex.bytes_in,
            "client": f"{client[0]}:{client[1]}" if client else None,
        }
        log.info("request", extra={"fields": fields})


async def _send_problem(
    send: Send, status: int, body: dict[str, Any], headers: list[tuple[bytes, bytes]]
) -> None:
    """Send a problem+json answer straight from the middleware (before or instead of the app)."""
    head = [(b"content-type", PROBLEM_JSON.encode()), *headers]
    await send({"type": "http.response.start", "status": status, "headers": head})
    await send({"type": "http.response.body", "body": json.dumps(body).encode()})
