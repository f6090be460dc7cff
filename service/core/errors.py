"""Every exception class of the server side (the SDK has its own: service/client/exceptions.py).

The :class:`CellDepthError` family are the answers: each transport maps them exactly once
(REST: RFC 9457 problem+json in ``service/api/rest/errors.py``; gRPC: status codes with
``google.rpc.BadRequest`` details in ``service/api/grpc/errors.py``), and the docstring of each
class names the status it becomes; those REST alone raises say "REST only". :class:`ModelError`
and :class:`DatasetError` are never answered as themselves: the docstring of each says who
catches them.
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
    """Base class of the errors that become an answer (raised on purpose by the core, the
    engine and the REST adapter); a subclass in neither table would be 500 / INTERNAL."""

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


class NoNetworkModel(NotReady):
    """method=network on a server without a model: REST 503, gRPC UNAVAILABLE like NotReady,
    but permanent, so it is sent without Retry-After (clients do not retry it)."""

    title = "No network model"


class Unauthorized(CellDepthError):
    """Missing or wrong bearer token -> REST 401, gRPC UNAUTHENTICATED."""

    title = "Unauthorized"


class Forbidden(CellDepthError):
    """The route is switched off on this server (admin without a token) -> REST 403 (REST only:
    the admin route has no gRPC method)."""

    title = "Forbidden"


class NotAcceptable(CellDepthError):
    """No supported representation matches the Accept header -> REST 406 (REST only: gRPC
    answers one message type)."""

    title = "Not acceptable"


class RequestTimeout(CellDepthError):
    """The client stopped sending the body -> REST 408 (REST only: gRPC has the deadline)."""

    title = "Request timeout"


class SwapInProgress(CellDepthError):
    """Another model swap (or the start's warm-up) is running -> REST 409 (REST only: the swap
    is the REST admin route or SIGHUP, which logs it)."""

    title = "Model swap in progress"


class ModelError(Exception):
    """The model file lacks what the engine relies on (raised at start, never per request):
    the start fails, SIGHUP logs it, the admin route answers it as InvalidInput naming
    ``path``."""


class DatasetError(ValueError):
    """A dataset folder or one of its files is missing or malformed; the message names the file.
    Raised by celldepth.core.dataset and training's readers (and in the capture's background
    writes); no transport answers it."""


@dataclass
class Report:
    """Non-fatal notes collected while validating input (e.g. merged duplicates)."""

    notes: list[str] = field(default_factory=list)
