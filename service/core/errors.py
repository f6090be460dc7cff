"""Plain exceptions raised by the core and the engine.

Each transport maps them exactly once (REST: RFC 9457 problem+json in
``service/api/rest/errors.py``; gRPC: status codes with ``google.rpc.BadRequest``
details in ``service/api/grpc/errors.py``). The docstring of each class names the
status it becomes.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class FieldError:
    """One problem with one input field.

    Attributes:
        field: dotted name of the field, e.g. ``"contacts"``, ``"contacts.height_um"``,
            ``"image"``, ``"pixel_size_um"``.
        reason: human-readable reason, e.g. ``"is NaN"``.
        index: position in a list field (contact index, CSV data row index), if any.
    """

    field: str
    reason: str
    index: int | None = None

    def __str__(self) -> str:
        where = self.field if self.index is None else f"{self.field}[{self.index}]"
        return f"{where}: {self.reason}"


class CellDepthError(Exception):
    """Base class of every error the core and the engine raise on purpose."""

    title = "celldepth error"

    def __init__(self, detail: str, errors: list[FieldError] | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.errors: list[FieldError] = list(errors or [])


class InvalidInput(CellDepthError):
    """Input is well-formed but semantically wrong -> REST 422, gRPC INVALID_ARGUMENT."""

    title = "Invalid input"


class MalformedInput(CellDepthError):
    """Input cannot be parsed (bad JSON/CSV, corrupt image) -> REST 400, gRPC INVALID_ARGUMENT."""

    title = "Malformed input"


class UnsupportedMediaType(CellDepthError):
    """Content type or image format not supported -> REST 415, gRPC INVALID_ARGUMENT."""

    title = "Unsupported media type"


class PayloadTooLarge(CellDepthError):
    """Body, image bytes or pixel count over a limit -> REST 413, gRPC INVALID_ARGUMENT."""

    title = "Payload too large"


class Overloaded(CellDepthError):
    """Admission queue full -> REST 429 + Retry-After, gRPC RESOURCE_EXHAUSTED."""

    title = "Overloaded"

    def __init__(self, detail: str, retry_after_s: float = 1.0) -> None:
        super().__init__(detail)
        self.retry_after_s = retry_after_s


class NotReady(CellDepthError):
    """Model not loaded / not warmed, or no network model bundled -> REST 503, gRPC UNAVAILABLE."""

    title = "Service unavailable"


class Unauthorized(CellDepthError):
    """Missing or wrong bearer token -> REST 401, gRPC UNAUTHENTICATED."""

    title = "Unauthorized"


@dataclass
class Report:
    """Non-fatal notes collected while validating input (e.g. merged duplicates)."""

    notes: list[str] = field(default_factory=list)
