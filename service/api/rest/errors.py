"""The one table from errors to RFC 9457 ``application/problem+json`` answers.

Body: ``type`` (``urn:celldepth:problem:<slug>``), ``title``, ``status``, ``detail``,
``instance`` (``urn:celldepth:request:<request id>``), ``request_id`` and ``errors[]`` of
``{field, index, reason}``. 429 and 503 carry ``Retry-After``; 401 carries ``WWW-Authenticate``.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Sequence
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from celldepth.core import fields
from celldepth.core.errors import (
    CellDepthError,
    FieldError,
    Forbidden,
    InvalidInput,
    MalformedInput,
    NoNetworkModel,
    NotAcceptable,
    NotReady,
    Overloaded,
    PayloadTooLarge,
    RequestTimeout,
    SwapInProgress,
    Unauthorized,
    UnsupportedMediaType,
)

log = logging.getLogger("celldepth.rest")
PROBLEM_JSON = "application/problem+json"
FIELD_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
# pydantic location parts that name no field: request parts and union-member tags
REQUEST_PARTS = ("body", "query", "path", "header", "cookie")
LOC_TAGS = frozenset((*REQUEST_PARTS, "str", "int", "float", "bool", "none", "list", "dict"))


# error class -> (HTTP status, slug)
STATUS: dict[type[CellDepthError], tuple[int, str]] = {
    MalformedInput: (400, "malformed-input"),
    Unauthorized: (401, "unauthorized"),
    Forbidden: (403, "forbidden"),
    NotAcceptable: (406, "not-acceptable"),
    RequestTimeout: (408, "request-timeout"),
    SwapInProgress: (409, "swap-in-progress"),
    PayloadTooLarge: (413, "payload-too-large"),
    UnsupportedMediaType: (415, "unsupported-media-type"),
    InvalidInput: (422, "invalid-input"),
    Overloaded: (429, "overloaded"),
    NotReady: (503, "not-ready"),
}


def status_of(exc: CellDepthError) -> tuple[int, str]:
    for cls in type(exc).__mro__:
        if cls in STATUS:
            return STATUS[cls]
    return 500, "internal-error"


def request_id_of(request: Request) -> str:
    """The request's id (set by the middleware; else the client's header, if it is safe)."""
    rid = str(getattr(request.state, "request_id", "") or "")
    sent = request.headers.get("x-request-id", "")
    return rid or (sent if fields.request_id_ok(sent) else "")


def problem(
    request: Request,
    status: int,
    slug: str,
    title: str,
    detail: str,
    errors: list[FieldError] | None = None,
    headers: dict[str, str] | None = None,
) -> JSONResponse:
    body = problem_body(status, slug, title, detail, request_id_of(request), errors)
    return JSONResponse(body, status_code=status, headers=headers, media_type=PROBLEM_JSON)


def problem_body(
    status: int,
    slug: str,
    title: str,
    detail: str,
    rid: str,
    errors: list[FieldError] | None = None,
) -> dict[str, Any]:
    """The RFC 9457 object itself (also used by middleware that answers before the app)."""
    return {
        "type": f"urn:celldepth:problem:{slug}",
        "title": title,
        "status": status,
        "detail": detail,
        "instance": f"urn:celldepth:request:{rid}",
        "request_id": rid,
        "errors": [{"field": e.field, "index": e.index, "reason": e.reason} for e in errors or []],
    }


def problem_from_error(request: Request, exc: CellDepthError) -> JSONResponse:
    status, slug = status_of(exc)
    headers: dict[str, str] = {}
    if isinstance(exc, Overloaded):
        headers["Retry-After"] = str(max(1, math.ceil(exc.retry_after_s)))
    elif status == 503 and not isinstance(exc, NoNetworkModel):
        headers["Retry-After"] = "1"
    elif status == 401:
        headers["WWW-Authenticate"] = 'Bearer realm="celldepth"'
    return problem(request, status, slug, exc.title, exc.detail, exc.errors, headers)


async def _on_core_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, CellDepthError)
    return problem_from_error(request, exc)


def field_of(loc: Sequence[Any]) -> tuple[str, int | None]:
    """A pydantic error location as the field naming of the core and multipart: the dotted
    field names and the first list index, e.g. ``("body", "contacts", "list[ContactIn]", 3,
    "kind")`` -> ``("contacts.kind", 3)``. Request parts (``body``, ``query``…) and union-member
    tags (``list[ContactIn]``, ``str``, ``function-after[…]``) are dropped."""
    names: list[str] = []
    index: int | None = None
    for part in loc:
        text = str(part)
        if isinstance(part, int) or text.isdigit():
            index = int(text) if index is None else index
        elif FIELD_NAME.fullmatch(text) and text not in LOC_TAGS:
            names.append(text)
    return ".".join(names) or "body", index


async def _on_validation(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    errors: list[FieldError] = []
    for err in exc.errors():
        field, index = field_of(err.get("loc", ()))
        if any(e.field == field and e.index == index for e in errors):
            continue  # one error per field: a union reports each of its members
        errors.append(FieldError(field, fields.show(str(err.get("msg", "invalid")), 200), index))
    detail = "; ".join(str(e) for e in errors[:5]) or "request validation failed"
    return problem(request, 422, "invalid-input", "Invalid input", detail, errors[:50])


async def _on_http(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StarletteHTTPException)
    title = HTTPStatus(exc.status_code).phrase
    slug = title.lower().replace(" ", "-")
    detail = exc.detail if isinstance(exc.detail, str) else title
    return problem(request, exc.status_code, slug, title, detail, headers=dict(exc.headers or {}))


async def _on_unexpected(request: Request, exc: Exception) -> JSONResponse:
    log.exception("unhandled error in %s %s", request.method, request.url.path)
    rid = request_id_of(request)
    detail = f"internal error; quote request id {rid} when reporting it"
    return problem(request, 500, "internal-error", "Internal server error", detail)


def install(app: FastAPI) -> None:
    """Register the handlers; every error path of the app goes through this table."""
    app.add_exception_handler(CellDepthError, _on_core_error)
    app.add_exception_handler(RequestValidationError, _on_validation)
    app.add_exception_handler(StarletteHTTPException, _on_http)
    app.add_exception_handler(Exception, _on_unexpected)


CROSS_SITE_READ = (421,)
"""What celldepth.api.rest.origin refuses on every route but /healthz, /readyz and /metrics:
421 for a ``Host`` it does not accept."""
CROSS_SITE_WRITE = (403, 421)
"""... and on a state-changing route also 403 for a foreign ``Origin``."""
DESCRIPTIONS = {
    403: "Forbidden: a cross-site request (foreign Origin) or a route switched off",
    421: "Misdirected Request: the Host header names a host this server does not accept",
}


def problem_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses=`` entries for the given error statuses (problem+json schema)."""
    from celldepth.api.rest.schemas import Problem

    out: dict[int | str, dict[str, Any]] = {}
    for status in sorted(set(statuses)):
        out[status] = {
            "description": DESCRIPTIONS.get(status, HTTPStatus(status).phrase),
            "model": Problem,
            "content": {PROBLEM_JSON: {"schema": {"$ref": "#/components/schemas/Problem"}}},
        }
    return out
