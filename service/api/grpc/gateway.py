"""The interceptor every ``celldepth.v1.DepthCompletion`` call goes through.

Per call, in order:

1. the request id: the message's ``request_id`` field when set (it must be 1-128 characters
   of ``[A-Za-z0-9._:-]``, else INVALID_ARGUMENT naming ``request_id``), else the
   ``x-request-id`` metadata when it follows that rule (else ignored, as REST ignores a bad
   X-Request-ID), else a generated uuid4 hex;
2. the bearer token (``authorization: Bearer TOKEN`` metadata) -> UNAUTHENTICATED;
3. for Complete and Plan, the admission pre-check at arrival: a full server answers the
   service's RESOURCE_EXHAUSTED + ``retry-after`` without parsing the message;
4. a message that does not parse (corrupt wire format, invalid UTF-8 in a string field)
   -> INVALID_ARGUMENT naming ``body`` (grpc itself would answer INTERNAL);
5. the handler; its errors mapped by :mod:`celldepth.api.grpc.errors`;
6. one metrics sample and one JSON log line.

Health and reflection calls pass untouched.
"""

from __future__ import annotations

import contextvars
import logging
import time
import uuid
from collections.abc import Callable
from typing import NamedTuple

import grpc
from google.protobuf.message import Message

from celldepth.api.grpc.errors import HTTP_EQUIVALENT, Metadata, check_token, to_status
from celldepth.core import fields
from celldepth.core.errors import CellDepthError, FieldError, InvalidInput, MalformedInput
from celldepth.metrics import Metrics

log = logging.getLogger("celldepth.grpc")
SERVICE_PREFIX = "/celldepth.v1.DepthCompletion/"
ADMITTED = ("Complete", "Plan")
REQUEST_ID_RULE = "1-128 characters of A-Z a-z 0-9 . _ : -"
# request id of the call being handled
REQUEST_ID: contextvars.ContextVar[str] = contextvars.ContextVar("request_id", default="")


class Undecodable(NamedTuple):
    """Stands in for a request message whose bytes did not parse."""

    reason: str


Incoming = Message | Undecodable | bytes
"""What a wrapped handler is given: the parsed message, Undecodable, or (for a call refused at
arrival, whose message is never parsed) its bytes."""
Handler = Callable[[Incoming, grpc.ServicerContext], Message | None]
"""A unary handler: the answer message (None only where ``context.abort`` returned)."""


def lenient(deserialize: Callable[[bytes], Message] | None) -> Callable[[bytes], Incoming]:
    """``deserialize``, answering Undecodable instead of raising (grpc would say INTERNAL)."""

    def parse(raw: bytes) -> Incoming:
        if deserialize is None:
            return raw
        try:
            return deserialize(raw)
        except Exception as exc:  # DecodeError: corrupt wire format, bad UTF-8 in a string
            return Undecodable(str(exc)[:200])

    return parse


def request_id_of(request: Incoming, metadata: Metadata | None) -> tuple[str, FieldError | None]:
    """(request id to use, error for a ``request_id`` field that breaks the rule, or None).

    The message's ``request_id`` if set and valid; else ``x-request-id`` metadata if valid
    (surrounding spaces dropped), else a new uuid4 hex. A set but invalid field is an error.
    """
    sent = getattr(request, "request_id", "")
    sent = sent if isinstance(sent, str) else ""
    if sent and fields.request_id_ok(sent):
        return sent, None
    error = None
    if sent:
        reason = f"must be {REQUEST_ID_RULE}; got {len(sent)} characters: {fields.show(sent)}"
        error = FieldError("request_id", reason)
    header = next((v for k, v in metadata or () if k == "x-request-id"), "")
    header = header.strip() if isinstance(header, str) else ""
    return (header if fields.request_id_ok(header) else uuid.uuid4().hex), error


def _raising(exc: CellDepthError) -> Handler:
    def refuse(_request: Incoming, _context: grpc.ServicerContext) -> Message:
        raise exc

    return refuse


def _check_request(request: Incoming, error: FieldError | None) -> None:
    if isinstance(request, Undecodable):
        reason = f"is not a valid request message: {request.reason}"
        raise MalformedInput(f"body {reason}", [FieldError("body", reason)])
    if error is not None:
        raise InvalidInput(str(error), [error])


class GatewayInterceptor(grpc.ServerInterceptor):
    """Request id + auth + admission pre-check + parse errors + error mapping + metrics + log.

    Args:
        token: the bearer token calls must carry, or None (no authentication).
        metrics: where each call is counted.
        precheck: raises Overloaded / NotReady when the engine would refuse at once
            (without admitting); called for Complete and Plan before their message is parsed.
    """

    def __init__(
        self, token: str | None, metrics: Metrics, precheck: Callable[[], None] | None = None
    ) -> None:
        self.token = token
        self.metrics = metrics
        self.precheck = precheck

    def intercept_service(
        self,
        continuation: Callable[[grpc.HandlerCallDetails], grpc.RpcMethodHandler | None],
        handler_call_details: grpc.HandlerCallDetails,
    ) -> grpc.RpcMethodHandler | None:
        handler = continuation(handler_call_details)
        method = str(handler_call_details.method)
        if handler is None or not method.startswith(SERVICE_PREFIX) or not handler.unary_unary:
            return handler
        endpoint = method.removeprefix(SERVICE_PREFIX)
        inner: Handler = handler.unary_unary
        deserialize = lenient(handler.request_deserializer)
        refusal = self._refusal() if endpoint in ADMITTED else None
        if refusal is not None:  # refused at arrival: the message is not even parsed
            inner, deserialize = _raising(refusal), lenient(None)
        return grpc.unary_unary_rpc_method_handler(
            self._behavior(endpoint, inner, handler_call_details.invocation_metadata),
            request_deserializer=deserialize,
            response_serializer=handler.response_serializer,
        )

    def _refusal(self) -> CellDepthError | None:
        if self.precheck is None:
            return None
        try:
            self.precheck()
        except CellDepthError as exc:
            return exc
        return None

    def _behavior(
        self,
        endpoint: str,
        inner: Handler,
        metadata: Metadata | None,
    ) -> Handler:
        def behavior(request: Incoming, context: grpc.ServicerContext) -> Message | None:
            start = time.perf_counter()
            code = grpc.StatusCode.OK
            rid, rid_error = request_id_of(request, metadata)
            REQUEST_ID.set(rid)
            try:
                check_token(self.token, metadata)
                _check_request(request, rid_error)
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
                log.exception("unhandled error in %s%s", SERVICE_PREFIX, endpoint)
                context.abort(code, "internal error; see the server log")
            finally:
                self._record(endpoint, code, time.perf_counter() - start, context, rid)
            return None  # not reached: context.abort raises

        return behavior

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
        record = {
            "request_id": rid,
            "transport": "grpc",
            "method": endpoint,
            "status": code.name,
            "duration_ms": round(seconds * 1000.0, 2),
            "peer": context.peer(),
        }
        log.info("request", extra={"fields": record})
