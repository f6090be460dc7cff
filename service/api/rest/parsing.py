"""Turn an HTTP request (multipart or JSON) into an engine request. Translation only: every
semantic check (image, contacts, method, pixel size) is the engine's and the core's."""

from __future__ import annotations

import base64
import binascii
import json
import math
from typing import Any

from fastapi import Request
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, ValidationError
from starlette.datastructures import FormData, UploadFile
from starlette.exceptions import HTTPException
from starlette.requests import ClientDisconnect

from service.api.rest.schemas import CompleteJSONRequest, PlanJSONRequest
from service.core.contacts import Contact
from service.core.errors import FieldError, InvalidInput, MalformedInput, UnsupportedMediaType
from service.engine import CompleteRequest, PlanRequest

ACCEPTED_BODIES = "multipart/form-data or application/json"


def _media_type(request: Request) -> str:
    return request.headers.get("content-type", "").split(";")[0].strip().lower()


async def _form(request: Request, max_bytes: int) -> FormData:
    try:
        return await request.form(max_files=8, max_fields=32, max_part_size=max_bytes)
    except HTTPException as exc:  # starlette's MultiPartException -> 400
        raise MalformedInput(
            f"multipart body: {exc.detail}", [FieldError("body", str(exc.detail))]
        ) from None
    except ClientDisconnect:
        raise MalformedInput(
            "upload aborted by the client", [FieldError("body", "incomplete")]
        ) from None


async def _json(request: Request, model: type[BaseModel]) -> Any:
    try:
        raw = await request.body()
    except ClientDisconnect:
        raise MalformedInput(
            "upload aborted by the client", [FieldError("body", "incomplete")]
        ) from None
    try:
        data = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise MalformedInput(
            f"body is not JSON: {exc}", [FieldError("body", "is not JSON")]
        ) from None
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise RequestValidationError(exc.errors()) from None


async def _file_bytes(form: FormData, name: str, required: bool = True) -> bytes | None:
    value = form.get(name)
    if value is None:
        if required:
            raise InvalidInput(f"{name} is missing", [FieldError(name, "is required")])
        return None
    if isinstance(value, UploadFile):
        return await value.read()
    if name == "image":
        raise InvalidInput(
            "image must be a file part", [FieldError("image", "must be a file part")]
        )
    return value.encode()


def _b64(text: str, field: str) -> bytes:
    try:
        return base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        raise MalformedInput(
            f"{field} is not valid base64", [FieldError(field, "is not base64")]
        ) from None


def _number(form: FormData, name: str, kind: type = float) -> Any:
    value = form.get(name)
    if value is None or isinstance(value, UploadFile) or value.strip() == "":
        return None
    try:
        number = kind(value)
    except ValueError:
        reason = f"{value[:40]!r} is not {'an integer' if kind is int else 'a number'}"
        raise InvalidInput(f"{name}: {reason}", [FieldError(name, reason)]) from None
    if kind is float and not math.isfinite(number):
        raise InvalidInput(f"{name} is not finite", [FieldError(name, "is not finite")])
    return number


def _text(form: FormData, name: str) -> str | None:
    value = form.get(name)
    return value if isinstance(value, str) and value.strip() else None


def _unsupported(request: Request) -> UnsupportedMediaType:
    got = _media_type(request) or "none"
    reason = f"is {got!r}; send {ACCEPTED_BODIES}"
    return UnsupportedMediaType(f"Content-Type {reason}", [FieldError("Content-Type", reason)])


async def complete_request(request: Request, max_bytes: int, rid: str) -> CompleteRequest:
    media = _media_type(request)
    if media == "multipart/form-data":
        form = await _form(request, max_bytes)
        image = await _file_bytes(form, "image")
        contacts = await _file_bytes(form, "contacts")
        assert image is not None and contacts is not None
        return CompleteRequest(
            image,
            contacts,
            _number(form, "pixel_size_um"),
            _text(form, "method"),
            rid,
            _text(form, "tta"),
        )
    if media == "application/json":
        body = await _json(request, CompleteJSONRequest)
        if isinstance(body.contacts, str):
            points: Any = body.contacts
        else:
            points = [Contact(c.x, c.y, c.height_um, c.kind) for c in body.contacts]
        image_bytes = _b64(body.image_b64, "image_b64")
        return CompleteRequest(image_bytes, points, body.pixel_size_um, body.method, rid, body.tta)
    raise _unsupported(request)


async def plan_request(request: Request, max_bytes: int, rid: str) -> PlanRequest:
    media = _media_type(request)
    if media == "multipart/form-data":
        form = await _form(request, max_bytes)
        image = await _file_bytes(form, "image")
        assert image is not None
        count = _number(form, "count", int)
        seed = _number(form, "seed", int)
        return PlanRequest(
            image,
            300 if count is None else count,
            _text(form, "strategy") or "regions",
            0 if seed is None else seed,
            _number(form, "pixel_size_um"),
            _number(form, "tip_diameter_um"),
            rid,
        )
    if media == "application/json":
        b = await _json(request, PlanJSONRequest)
        image_bytes = _b64(b.image_b64, "image_b64")
        return PlanRequest(
            image_bytes, b.count, b.strategy, b.seed, b.pixel_size_um, b.tip_diameter_um, rid
        )
    raise _unsupported(request)
