"""Typed errors of the client SDK (the same for the REST and the gRPC transport)."""

from __future__ import annotations

from celldepth.core.errors import FieldError

# One problem the server found with one input field (``index``: contact / row index): the same
# type the core raises with, so client and server agree on its fields and its text.
FieldViolation = FieldError


class CellDepthClientError(Exception):
    """Base class. ``status``: HTTP status (gRPC codes are given their HTTP equivalent)."""

    def __init__(
        self,
        detail: str,
        status: int = 0,
        errors: list[FieldViolation] | None = None,
        request_id: str = "",
        retry_after_s: float | None = None,
    ) -> None:
        super().__init__(detail)
        self.detail = detail
        self.status = status
        self.errors = list(errors or [])
        self.request_id = request_id
        self.retry_after_s = retry_after_s

    def __str__(self) -> str:
        head = f"{self.status} {self.detail}" if self.status else self.detail
        return head + (f" (request id {self.request_id})" if self.request_id else "")


class InvalidInput(CellDepthClientError):
    """The server rejected the input (400, 406, 413, 415, 422; gRPC INVALID_ARGUMENT)."""


class Unauthorized(CellDepthClientError):
    """Missing or wrong token (401; gRPC UNAUTHENTICATED), or an admin call to a server that
    sets no token (403)."""


class Overloaded(CellDepthClientError):
    """Server queue full after all retries (429; gRPC RESOURCE_EXHAUSTED)."""


class NotReady(CellDepthClientError):
    """Server warming up, shutting down or without the method (503; gRPC UNAVAILABLE)."""


class ServerError(CellDepthClientError):
    """The server failed (5xx other than 503; gRPC INTERNAL and others)."""


class TransportError(CellDepthClientError):
    """No answer: connection refused, reset, or timed out."""


RETRYABLE = (Overloaded, NotReady, TransportError)


def for_status(status: int) -> type[CellDepthClientError]:
    """The exception class of an HTTP status."""
    if status in (401, 403):
        return Unauthorized
    if status == 429:
        return Overloaded
    if status == 503:
        return NotReady
    if 400 <= status < 500:
        return InvalidInput
    return ServerError
