"""POST /v1/complete and POST /v1/plan: parse, hand to the engine, encode (celldepth.api.wire).
No computing here."""

from __future__ import annotations

import asyncio
from typing import Any

from fastapi import APIRouter, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

from celldepth.api import wire
from celldepth.api.rest import parsing
from celldepth.api.rest.deps import EngineDep
from celldepth.api.rest.errors import CROSS_SITE_WRITE, problem_responses
from celldepth.api.rest.representations import (
    ENCODERS,
    JSON,
    NPY,
    NPZ,
    PNG,
    TIFF,
    choose,
    encode_npz,
)
from celldepth.api.rest.schemas import (
    FOLDS_DOC,
    NEXT_NEEDS_CONTACTS,
    NOT_ONE,
    CompleteResponse,
    PlanResponse,
    integer_bounds,
)
from celldepth.core import symmetry
from celldepth.engine import METHODS, STRATEGIES

router = APIRouter(prefix="/v1", tags=["depth"])
PIXEL_SIZE = {"type": "number", "minimum": 0.01, "maximum": 10.0, "description": "µm per pixel"}
BINARY = {"schema": {"type": "string", "format": "binary"}}
# multipart part types (the service reads the bytes, whatever a part's Content-Type says)
PARTS = {
    "image": {"contentType": "image/png, image/tiff, image/jpeg, image/bmp"},
    "contacts": {"contentType": "application/json, text/csv"},
}
CONTACTS_DOC = (
    'JSON array of {"x","y","height_um"[,"kind"]} or CSV x,y,height_um[,kind] with that header '
    "or, in that column order, without one; x = column, y = row in pixels, height in µm"
)
COMPLETE_BODY: dict[str, Any] = {
    "required": True,
    "content": {
        "multipart/form-data": {
            "schema": {
                "type": "object",
                "required": ["image", "contacts"],
                "properties": {
                    "image": {
                        "type": "string",
                        "format": "binary",
                        "description": "PNG/TIFF/JPEG/BMP",
                    },
                    "contacts": {"type": "string", "format": "binary", "description": CONTACTS_DOC},
                    "pixel_size_um": PIXEL_SIZE,
                    "method": {"type": "string", "enum": list(METHODS), "default": "auto"},
                    "tta": {"type": "string", "enum": list(symmetry.MODES)},
                    "folds": {
                        "type": "integer",
                        **integer_bounds("folds"),
                        **NOT_ONE,
                        "default": 5,
                        "description": FOLDS_DOC,
                    },
                },
            },
            "encoding": PARTS,
        },
        "application/json": {"schema": {"$ref": "#/components/schemas/CompleteJSONRequest"}},
    },
}
PLAN_BODY: dict[str, Any] = {
    "required": True,
    "content": {
        "multipart/form-data": {
            "schema": {
                "type": "object",
                "required": ["image"],
                "properties": {
                    "image": {"type": "string", "format": "binary"},
                    "contacts": {
                        "type": "string",
                        "format": "binary",
                        "description": "strategy next (required there): the contacts taken so "
                        f"far; {CONTACTS_DOC}",
                    },
                    "count": {"type": "integer", **integer_bounds("count"), "default": 300},
                    "strategy": {"type": "string", "enum": list(STRATEGIES), "default": "regions"},
                    "seed": {"type": "integer", **integer_bounds("seed"), "default": 0},
                    "pixel_size_um": PIXEL_SIZE,
                    "tip_diameter_um": {"type": "number", "exclusiveMinimum": 0, "maximum": 50},
                },
                **NEXT_NEEDS_CONTACTS,
            },
            "encoding": PARTS,
        },
        "application/json": {"schema": {"$ref": "#/components/schemas/PlanJSONRequest"}},
    },
}
ERRORS = (400, 401, 406, 408, 413, 415, 422, 429, 503, *CROSS_SITE_WRITE)


@router.post(
    "/complete",
    summary="Dense height map (µm) from an image and sparse contacts",
    openapi_extra={"requestBody": COMPLETE_BODY},
    response_class=Response,
    responses={
        200: {
            "description": "float32 height map in µm, in the representation chosen by Accept "
            "(image/tiff: an ImageJ TIFF calibrated in µm, as Fiji reads it)",
            "model": CompleteResponse,
            "content": {
                NPY: BINARY,
                TIFF: BINARY,
                PNG: {**BINARY, "description": "uint16 nm"},
                NPZ: {**BINARY, "description": "NumPy .npz: depth and uncertainty, float32 µm"},
            },
            "headers": wire.HEADER_DOCS,
        },
        **problem_responses(*ERRORS),
    },
)
async def complete_depth(request: Request, engine: EngineDep) -> Response:
    media = choose(request.headers.get("accept"))
    engine.precheck()  # full: 429 before reading the body (counted as rejected)
    rid = request.state.request_id
    req = await parsing.complete_request(request, engine.settings.max_body_bytes, rid)
    result = await asyncio.wrap_future(engine.submit(engine.complete, req))
    headers = wire.complete_headers(result)
    if media == JSON:
        return JSONResponse(wire.complete_to_rest(result), headers=headers)
    if media == NPZ:
        data = await run_in_threadpool(encode_npz, result.depth, result.uncertainty)
    else:
        data = await run_in_threadpool(ENCODERS[media], result.depth, result.pixel_size_um)
    return Response(data, media_type=media, headers=headers)


@router.post(
    "/plan",
    summary="Where to place the next contacts",
    openapi_extra={"requestBody": PLAN_BODY},
    response_model=PlanResponse,
    responses=problem_responses(400, 401, 408, 413, 415, 422, 429, 503, *CROSS_SITE_WRITE),
)
async def plan_contacts(request: Request, engine: EngineDep) -> PlanResponse:
    engine.precheck()
    rid = request.state.request_id
    req = await parsing.plan_request(request, engine.settings.max_body_bytes, rid)
    result = await asyncio.wrap_future(engine.submit(engine.plan, req))
    return wire.plan_to_rest(result)
