"""The one table from errors to gRPC status codes, and the interceptor that applies it.

InvalidInput / MalformedInput / UnsupportedMediaType / PayloadTooLarge -> INVALID_ARGUMENT with
``google.rpc.BadRequest`` field violations (``field`` like ``contacts[3].height_um``);
Overloaded -> RESOURCE_EXHAUSTED (+ ``retry-after`` trailing metadata, seconds);
NotReady -> UNAVAILABLE; Unauthorized -> UNAUTHENTICATED; anything else -> INTERNAL (logged).
The interceptor also checks the bearer token (``authorization: Bearer TOKEN`` metadata), and
records one metrics sample and one JSON log line per call of ``celldepth.v1.DepthCompletion``.
"""

from __future__ import annotations

import contextvars
import hmac
import logging
import math
import time
import uuid
from collections.abc import Callable
from typing import Any, NamedTuple

import grpc
from google.protobuf import any_pb2
from google.rpc import code_pb2, error_details_pb2, status_pb2

from service.core.errors import (
    CellDepthError,
    FieldError,
    InvalidInput,
    MalformedInput,
    NotReady,
    Overloaded,
    PayloadTooLarge,
    Unauthorized,
    UnsupportedMediaType,
)
from service.engine import NoNetworkModel
from service.metrics import Metrics

log = logging.getLogger("celldepth.grpc")
SERVICE_PREFIX = "/celldepth.v1.DepthCompletion/"
DETAILS_KEY = "grpc-status-details-bin"
# request id of the call being handled (x-request-id metadata, else generated)
REQUEST_ID: contextvars.ContextVar[str] = contextvars.ContextVar("request_id", default="")

CODES: dict[type[CellDepthError], grpc.StatusCode] = {
    MalformedInput: grpc.StatusCode.INVALID_ARGUMENT,
    InvalidInput: grpc.StatusCode.INVALID_ARGUMENT,
    UnsupportedMediaType: grpc.StatusCode.INVALID_ARGUMENT,
    PayloadTooLarge: grpc.StatusCode.INVALID_ARGUMENT,
    Overloaded: grpc.StatusCode.RESOURCE_EXHAUSTED,
    NotReady: grpc.StatusCode.UNAVAILABLE,
    Unauthorized: grpc.StatusCode.UNAUTHENTICATED,
}
# for the metrics outcome label (same buckets as REST)
HTTP_EQUIVALENT = {
    grpc.StatusCode.OK: 200,
    grpc.StatusCode.INVALID_ARGUMENT: 400,
    grpc.StatusCode.UNAUTHENTICATED: 401,
    grpc.StatusCode.RESOURCE_EXHAUSTED: 429,
    grpc.StatusCode.UNAVAILABLE: 503,
    grpc.StatusCode.DEADLINE_EXCEEDED: 504,
}


class RpcStatus(NamedTuple):
    """A grpc.Status (code, details, trailing_metadata) for ``context.abort_with_status``."""

    code: grpc.StatusCode
    details: str
    trailing_metadata: tuple[tuple[str, str | bytes], ...]


def code_of(exc: CellDepthError) -> grpc.StatusCode:
    for cls in type(exc).__mro__:
        if cls in CODES:
            return CODES[cls]
    return grpc.StatusCode.INTERNAL


def violation_field(err: FieldError) -> str:
    """``contacts.height_um`` at index 3 -> ``contacts[3].height_um``."""
    if err.index is None:
        return err.field
    head, dot, rest = err.field.partition(".")
    return f"{head}[{err.index}]{dot}{rest}"


def to_status(exc: CellDepthError) -> RpcStatus:
    code = code_of(exc)
    message = f"{exc.title}: {exc.detail}"
    rich = status_pb2.Status(code=getattr(code_pb2, code.name), message=message)
    if exc.errors:
        bad = error_details_pb2.BadRequest(
            field_violations=[
                error_details_pb2.BadRequest.FieldViolation(
                    field=violation_field(e), description=e.reason
                )
                for e in exc.errors
            ]
        )
        packed = any_pb2.Any()
        packed.Pack(bad)
        rich.details.append(packed)
    metadata: list[tuple[str, str | bytes]] = [(DETAILS_KEY, rich.SerializeToString())]
    if isinstance(exc, Overloaded):
        metadata.append(("retry-after", str(max(1, math.ceil(exc.retry_after_s)))))
    elif code == grpc.StatusCode.UNAVAILABLE and not isinstance(exc, NoNetworkModel):
        metadata.append(("retry-after", "1"))
    return RpcStatus(code, message, tuple(metadata))


def check_token(token: str | None, metadata: tuple[Any, ...] | None) -> None:
    """Raise Unauthorized unless ``authorization: Bearer TOKEN`` matches (no-op if token None)."""
    if token is None:
        return
    sent = next((str(v) for k, v in metadata or () if k == "authorization"), None)
    if sent is None:
        reason = "missing; send metadata 'authorization: Bearer TOKEN'"
        raise Unauthorized(f"bearer token {reason}", [FieldError("authorization", reason)])
    scheme, _, value = sent.partition(" ")
    if scheme.lower() != "bearer" or not hmac.compare_digest(
        value.strip().encode(), token.encode()
    ):
        raise Unauthorized("bearer token is wrong", [FieldError("authorization", "wrong token")])


class GatewayInterceptor(grpc.ServerInterceptor):
    """Auth + error mapping + metrics + log for unary calls of DepthCompletion."""

    def __init__(self, token: str | None, metrics: Metrics) -> None:
        self.token = token
        self.metrics = metrics

    def intercept_service(
        self,
        continuation: Callable[[grpc.HandlerCallDetails], grpc.RpcMethodHandler | None],
        handler_call_details: grpc.HandlerCallDetails,
    ) -> grpc.RpcMethodHandler | None:
        handler = continuation(handler_call_details)
        method = str(handler_call_details.method)
        if handler is None or not method.startswith(SERVICE_PREFIX) or not handler.unary_unary:
            return handler
        inner = handler.unary_unary
        metadata = handler_call_details.invocation_metadata
        endpoint = method.removeprefix(SERVICE_PREFIX)

        def behavior(request: Any, context: grpc.ServicerContext) -> Any:
            start = time.perf_counter()
            code = grpc.StatusCode.OK
            sent = next((str(v) for k, v in metadata or () if k == "x-request-id"), "")
            rid = getattr(request, "request_id", "") or sent[:128] or uuid.uuid4().hex
            REQUEST_ID.set(rid)
            try:
                check_token(self.token, metadata)
                return inner(request, context)
            except CellDepthError as exc:
                status = to_status(exc)
                code = status.code
                context.abort_with_status(status)
            except Exception:
                if context.code() not in (None, grpc.StatusCode.OK):  # servicer aborted itself
                    code = context.code()
                    raise
                code = grpc.StatusCode.INTERNAL
                log.exception("unhandled error in %s", method)
                context.abort(code, "internal error; see the server log")
            finally:
                self._record(endpoint, code, time.perf_counter() - start, context, rid)

        return grpc.unary_unary_rpc_method_handler(
            behavior,
            request_deserializer=handler.request_deserializer,
            response_serializer=handler.response_serializer,
        )

    def _record(
        self,
        endpoint: str,
        code: grpc.StatusCode,
        seconds: float,
        context: grpc.ServicerContext,
        rid: str,
    ) -> None:
        http = HTTP_EQUIVALENT.get(code, 500)
        self.metrics.observe_request("grpc", endpoint, http, seconds, label=code.name)
        fields = {
            "request_id": rid,
            "transport": "grpc",
            "method": endpoint,
            "status": code.name,
            "duration_ms": round(seconds * 1000.0, 2),
            "peer": context.peer(),
        }
        log.info("request", extra={"fields": fields})
