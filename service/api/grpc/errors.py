"""The one table from errors to gRPC status codes (applied by gateway.GatewayInterceptor).

InvalidInput / MalformedInput / UnsupportedMediaType / PayloadTooLarge -> INVALID_ARGUMENT with
``google.rpc.BadRequest`` field violations (``field`` like ``contacts[3].height_um``: the core's
field name with the index after its first part; REST sends the same as ``field`` + ``index``);
Overloaded -> RESOURCE_EXHAUSTED (+ ``retry-after`` trailing metadata, seconds);
NotReady -> UNAVAILABLE; Unauthorized -> UNAUTHENTICATED; anything else -> INTERNAL (logged).
Status messages and violation descriptions are cut to a few hundred characters, so that the
trailers stay far below grpc's metadata limit (8 KiB) whatever the input was.
"""

from __future__ import annotations

import hmac
import math
from collections.abc import Sequence
from typing import NamedTuple

import grpc
from google.protobuf import any_pb2
from google.rpc import code_pb2, error_details_pb2, status_pb2

from celldepth.core.errors import (
    CellDepthError,
    FieldError,
    InvalidInput,
    MalformedInput,
    NoNetworkModel,
    NotReady,
    Overloaded,
    PayloadTooLarge,
    Unauthorized,
    UnsupportedMediaType,
)
from celldepth.core.fields import cut

DETAILS_KEY = "grpc-status-details-bin"
MESSAGE_MAX_CHARS = 500
DESCRIPTION_MAX_CHARS = 200
VIOLATIONS_MAX_CHARS = 3000
Metadata = Sequence[tuple[str, str | bytes]]
"""A call's invocation metadata: (key, value) pairs; values of ``-bin`` keys are bytes."""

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
    grpc.StatusCode.CANCELLED: 499,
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


def violations(errors: list[FieldError]) -> list[error_details_pb2.BadRequest.FieldViolation]:
    """BadRequest.FieldViolation per error, as many as fit in VIOLATIONS_MAX_CHARS."""
    out: list[error_details_pb2.BadRequest.FieldViolation] = []
    budget = VIOLATIONS_MAX_CHARS
    for e in errors:
        field = cut(violation_field(e), DESCRIPTION_MAX_CHARS)
        description = cut(e.reason, DESCRIPTION_MAX_CHARS)
        budget -= len(field) + len(description.encode())
        if budget < 0:
            break
        out.append(
            error_details_pb2.BadRequest.FieldViolation(field=field, description=description)
        )
    return out


def to_status(exc: CellDepthError) -> RpcStatus:
    code = code_of(exc)
    message = cut(f"{exc.title}: {exc.detail}", MESSAGE_MAX_CHARS)
    rich = status_pb2.Status(code=getattr(code_pb2, code.name), message=message)
    if exc.errors:
        packed = any_pb2.Any()
        packed.Pack(error_details_pb2.BadRequest(field_violations=violations(exc.errors)))
        rich.details.append(packed)
    metadata: list[tuple[str, str | bytes]] = [(DETAILS_KEY, rich.SerializeToString())]
    if isinstance(exc, Overloaded):
        metadata.append(("retry-after", str(max(1, math.ceil(exc.retry_after_s)))))
    elif code == grpc.StatusCode.UNAVAILABLE and not isinstance(exc, NoNetworkModel):
        metadata.append(("retry-after", "1"))
    return RpcStatus(code, message, tuple(metadata))


def check_token(token: str | None, metadata: Metadata | None) -> None:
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
