"""Turn an HTTP request (multipart or JSON) into an engine request. Translation only: the type,
range and length rules of the scalar fields are :mod:`celldepth.core.fields`' (shared with gRPC),
the contacts' are :mod:`celldepth.core.contacts`', and every semantic check (image, method, tta,
strategy, pixel size against the image) is the engine's and the core's.

Bodies: a multipart body must end with its closing ``--boundary--`` delimiter (else 400, it was
cut off); a JSON body must be valid JSON nested less than Python's recursion limit (~1000
levels; else 400; integers of any length are read, see :func:`celldepth.core.fields.loads`);
``image_b64`` is RFC 4648 base64 where spaces, tabs and line breaks (RFC 2045
MIME line wrapping) are ignored and any other non-alphabet character is refused.
"""

from __future__ import annotations

import base64
import binascii
from typing import Literal, TypeVar, overload

from fastapi import Request
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, ValidationError
from python_multipart.exceptions import FormParserError
from python_multipart.multipart import parse_options_header
from starlette.datastructures import FormData, UploadFile
from starlette.exceptions import HTTPException
from starlette.requests import ClientDisconnect

from celldepth.api.rest.schemas import CompleteJSONRequest, PlanJSONRequest
from celldepth.core import contacts, fields
from celldepth.core.errors import FieldError, InvalidInput, MalformedInput, UnsupportedMediaType
from celldepth.engine import CompleteRequest, PlanRequest
from celldepth.engine_types import ContactsIn

ACCEPTED_BODIES = "multipart/form-data or application/json"
B64_IGNORED = str.maketrans("", "", " \t\r\n")
M = TypeVar("M", bound=BaseModel)


def _media_type(request: Request) -> str:
    return request.headers.get("content-type", "").split(";")[0].strip().lower()


def _malformed(reason: str, field: str = "body") -> MalformedInput:
    return MalformedInput(f"{field}: {reason}", [FieldError(field, reason)])


async def _body(request: Request) -> bytes:
    try:
        return await request.body()
    except ClientDisconnect:
        raise MalformedInput(
            "upload aborted by the client", [FieldError("body", "incomplete")]
        ) from None


def _check_closed(request: Request, raw: bytes) -> None:
    """MalformedInput unless the body holds its closing ``--boundary--`` (RFC 2046 §5.1.1)."""
    _, params = parse_options_header(request.headers.get("content-type", ""))
    boundary = params.get(b"boundary")
    if boundary and b"--" + boundary + b"--" not in raw:
        raise _malformed("multipart body truncated: no closing --boundary-- delimiter")


async def _form(request: Request, max_bytes: int) -> FormData:
    _check_closed(request, await _body(request))  # the form parser reads the same bytes
    try:
        return await request.form(max_files=8, max_fields=32, max_part_size=max_bytes)
    except HTTPException as exc:  # starlette's MultiPartException -> 400
        raise _malformed(f"malformed multipart body: {exc.detail}") from None
    except FormParserError as exc:
        raise _malformed(f"malformed multipart body: {fields.show(str(exc), 80)}") from None


async def _json(request: Request, model: type[M]) -> M:
    raw = await _body(request)
    try:
        data = fields.loads(raw)
    except RecursionError:
        raise _malformed("is not JSON: nested too deeply") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise MalformedInput(
            f"body is not JSON: {fields.show(str(exc), 120)}", [FieldError("body", "is not JSON")]
        ) from None
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise RequestValidationError(exc.errors(include_input=False)) from None


async def _file_bytes(form: FormData, name: str) -> bytes:
    value = form.get(name)
    if value is None:
        raise InvalidInput(f"{name} is missing", [FieldError(name, "is required")])
    if isinstance(value, UploadFile):
        return await value.read()
    if name == "image":
        raise InvalidInput(
            "image must be a file part", [FieldError("image", "must be a file part")]
        )
    return value.encode()


def _form_text(form: FormData, name: str) -> str | None:
    value = form.get(name)
    if isinstance(value, UploadFile):
        reason = "must be a form field, not a file part"
        raise InvalidInput(f"{name} {reason}", [FieldError(name, reason)])
    return value


@overload
def _number(form: FormData, name: Literal["count", "seed", "folds"]) -> int | None: ...
@overload
def _number(form: FormData, name: Literal["pixel_size_um", "tip_diameter_um"]) -> float | None: ...
def _number(form: FormData, name: str) -> int | float | None:
    """A number form field (int for the integer fields of fields.RANGES), None when blank."""
    value = _form_text(form, name)
    if value is None or value.strip() == "":
        return None
    return fields.parse_number(name, value)


def _name(form: FormData, name: str) -> str | None:
    return fields.name(_form_text(form, name), name)


def _b64(text: str, field: str) -> bytes:
    try:
        return base64.b64decode(text.translate(B64_IGNORED), validate=True)
    except (binascii.Error, ValueError):
        raise _malformed("is not base64", field) from None


def _json_contacts(value: object) -> ContactsIn:
    """The JSON body's contacts: a list of objects (core rule) or JSON/CSV text (engine)."""
    if isinstance(value, str):
        return value
    if isinstance(value, list):
        return contacts.from_objects(value)
    reason = (
        f"expected a list of contact objects or their JSON/CSV text, got {type(value).__name__}"
    )
    raise InvalidInput(f"contacts: {reason}", [FieldError("contacts", reason)])


def _unsupported(request: Request) -> UnsupportedMediaType:
    got = fields.show(_media_type(request) or "none", 60)
    reason = f"is {got}; send {ACCEPTED_BODIES}"
    return UnsupportedMediaType(f"Content-Type {reason}", [FieldError("Content-Type", reason)])


async def complete_request(request: Request, max_bytes: int, rid: str) -> CompleteRequest:
    media = _media_type(request)
    if media == "multipart/form-data":
        form = await _form(request, max_bytes)
        image = await _file_bytes(form, "image")
        text = await _file_bytes(form, "contacts")
        px, method, tta = _number(form, "pixel_size_um"), _name(form, "method"), _name(form, "tta")
        return CompleteRequest(
            image=image,
            contacts=text,
            pixel_size_um=px,
            method=method,
            request_id=rid,
            tta=tta,
            folds=_number(form, "folds"),
        )
    if media == "application/json":
        body = await _json(request, CompleteJSONRequest)
        method, tta = fields.name(body.method, "method"), fields.name(body.tta, "tta")
        points = _json_contacts(body.contacts)
        image = _b64(body.image_b64, "image_b64")
        return CompleteRequest(
            image=image,
            contacts=points,
            pixel_size_um=body.pixel_size_um,
            method=method,
            request_id=rid,
            tta=tta,
            folds=body.folds,
        )
    raise _unsupported(request)


async def plan_request(request: Request, max_bytes: int, rid: str) -> PlanRequest:
    media = _media_type(request)
    if media == "multipart/form-data":
        form = await _form(request, max_bytes)
        image = await _file_bytes(form, "image")
        count, seed = _number(form, "count"), _number(form, "seed")
        points: ContactsIn | None = None
        if "contacts" in form:
            points = await _file_bytes(form, "contacts")
        return PlanRequest(
            image=image,
            count=300 if count is None else count,
            strategy=_name(form, "strategy") or "regions",
            seed=0 if seed is None else seed,
            pixel_size_um=_number(form, "pixel_size_um"),
            tip_diameter_um=_number(form, "tip_diameter_um"),
            request_id=rid,
            contacts=points,
        )
    if media == "application/json":
        b = await _json(request, PlanJSONRequest)
        strategy = fields.name(b.strategy, "strategy") or "regions"
        image = _b64(b.image_b64, "image_b64")
        taken = None if b.contacts is None else _json_contacts(b.contacts)
        return PlanRequest(
            image=image,
            count=b.count,
            strategy=strategy,
            seed=b.seed,
            pixel_size_um=b.pixel_size_um,
            tip_diameter_um=b.tip_diameter_um,
            request_id=rid,
            contacts=taken,
        )
    raise _unsupported(request)
