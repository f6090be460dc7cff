"""Pure-ASGI middleware: request id, streamed body limit and idle timeout, one JSON log line and
the request metrics per request. It wraps ``receive`` so the limit holds while the body streams:
reading past ``max_body_bytes`` raises PayloadTooLarge inside the handler (-> 413)."""

from __future__ import annotations

import asyncio
import json
import logging
import re
import time
import uuid
from collections.abc import Callable
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.api.rest.errors import PROBLEM_JSON, RequestTimeout, problem_body
from service.core.errors import PayloadTooLarge
from service.metrics import Metrics

log = logging.getLogger("celldepth.access")
REQUEST_ID = re.compile(r"^[A-Za-z0-9._:-]{1,128}$")
ENDPOINTS = {"/v1/complete", "/v1/plan", "/v1/model", "/healthz", "/readyz", "/metrics"}


def request_id_from(headers: list[tuple[bytes, bytes]]) -> str:
    """The client's X-Request-ID if it is sane (1-128 of [A-Za-z0-9._:-]), else a new uuid4 hex."""
    for key, value in headers:
        if key == b"x-request-id":
            text = value.decode("latin-1").strip()
            if REQUEST_ID.match(text):
                return text
    return uuid.uuid4().hex


class RequestContextMiddleware:
    def __init__(
        self,
        app: ASGIApp,
        *,
        max_body_bytes: int,
        body_timeout_s: float,
        metrics: Metrics,
        model_version: Callable[[], str],
    ) -> None:
        self.app = app
        self.max_body_bytes = max_body_bytes
        self.body_timeout_s = body_timeout_s
        self.metrics = metrics
        self.model_version = model_version

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        start = time.perf_counter()
        rid = request_id_from(scope["headers"])
        scope.setdefault("state", {})["request_id"] = rid
        status = {"code": 500, "bytes_in": 0}
        extra = [
            (b"x-request-id", rid.encode()),
            (b"x-model-version", self.model_version().encode()),
        ]

        async def send_wrapped(message: Message) -> None:
            if message["type"] == "http.response.start":
                status["code"] = message["status"]
                message["headers"] = [*message.get("headers", []), *extra]
            await send(message)

        try:
            declared = self._content_length(scope)
            if declared is not None and declared > self.max_body_bytes:
                await self._reject_413(send_wrapped, rid, declared)
            else:
                await self.app(scope, self._limited(receive, status), send_wrapped)
        finally:
            self._record(scope, rid, status, time.perf_counter() - start)

    def _limited(self, receive: Receive, status: dict[str, int]) -> Receive:
        done = False

        async def limited() -> Message:
            nonlocal done
            if done:
                return await receive()
            try:
                message = await asyncio.wait_for(receive(), self.body_timeout_s)
            except TimeoutError:
                raise RequestTimeout(
                    f"no body data for {self.body_timeout_s:g} s; upload aborted"
                ) from None
            if message["type"] == "http.request":
                status["bytes_in"] += len(message.get("body", b""))
                if status["bytes_in"] > self.max_body_bytes:
                    raise PayloadTooLarge(
                        f"request body over the limit of {self.max_body_bytes} bytes"
                    )
                done = not message.get("more_body", False)
            return message

        return limited

    @staticmethod
    def _content_length(scope: Scope) -> int | None:
        for key, value in scope["headers"]:
            if key == b"content-length":
                try:
                    return int(value)
                except ValueError:
                    return None
        return None

    async def _reject_413(self, send: Send, rid: str, declared: int) -> None:
        detail = f"Content-Length {declared} is over the limit of {self.max_body_bytes} bytes"
        body = json.dumps(problem_body(413, "payload-too-large", "Payload too large", detail, rid))
        headers = [(b"content-type", PROBLEM_JSON.encode()), (b"connection", b"close")]
        await send({"type": "http.response.start", "status": 413, "headers": headers})
        await send({"type": "http.response.body", "body": body.encode()})

    def _record(self, scope: Scope, rid: str, status: dict[str, int], seconds: float) -> None:
        path = scope.get("path", "")
        endpoint = path if path in ENDPOINTS else "other"
        self.metrics.observe_request("rest", endpoint, status["code"], seconds)
        client = scope.get("client")
        fields: dict[str, Any] = {
            "request_id": rid,
            "transport": "rest",
            "method": scope.get("method"),
            "path": path,
            "status": status["code"],
            "duration_ms": round(seconds * 1000.0, 2),
            "bytes_in": status["bytes_in"],
            "client": f"{client[0]}:{client[1]}" if client else None,
        }
        log.info("request", extra={"fields": fields})
