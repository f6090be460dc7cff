"""POST /v1/complete and POST /v1/plan: parse, hand to the engine, encode. No computing here."""

from __future__ import annotations

import asyncio
from typing import Any

from fastapi import APIRouter, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

from service.api.rest import parsing
from service.api.rest.deps import EngineDep
from service.api.rest.errors import CROSS_SITE_WRITE, problem_responses
from service.api.rest.representations import (
    ENCODERS,
    JSON,
    NPY,
    NPZ,
    PNG,
    TIFF,
    choose,
    depth_b64,
    encode_npz,
)
from service.api.rest.schemas import (
    NEXT_NEEDS_CONTACTS,
    CompleteResponse,
    ModelRef,
    PlanResponse,
    TargetOut,
    WarningOut,
    integer_bounds,
)
from service.core import symmetry
from service.core.warnings import to_header
from service.engine import METHODS, STRATEGIES, CompleteResult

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
                    "method": {"type": "string", "enum": list(METHODS)},
                    "tta": {"type": "string", "enum": list(symmetry.MODES)},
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


ANSWER_HEADERS = {
    "X-Pixel-Size-Um": {
        "description": "the pixel size used, µm per pixel (the request's or the model's)",
        "schema": {"type": "string", "examples": ["0.293"]},
    },
    "X-Warnings": {
        "description": "comma-separated warning codes (as the JSON answer's warnings); absent "
        "when there are none",
        "schema": {"type": "string", "examples": ["contacts_look_like_um, pixel_size_default"]},
    },
    "X-Warning-Messages": {
        "description": "the warnings themselves, for answers without JSON: code=message per "
        "warning, joined by ', ', each message percent-encoded UTF-8 ('%', ',' and all but "
        "printable ASCII as %XX; decode with urllib.parse.unquote or decodeURIComponent); "
        "absent when there are none",
        "schema": {
            "type": "string",
            "examples": [
                "pixel_size_default=pixel_size_um not given: the default 0.293 %C2%B5m/px"
            ],
        },
    },
    "X-Expected-MAE-Um": {
        "description": "expected_mae_um, µm; absent without σ and when a warning doubts the "
        "input (contacts_look_like_um)",
        "schema": {"type": "string", "examples": ["0.213"]},
    },
}


def _headers(result: CompleteResult) -> dict[str, str]:
    timing = ", ".join(f"{k};dur={v:.2f}" for k, v in result.timings_ms.items())
    h, w = result.depth.shape
    headers = {
        "Server-Timing": timing,
        "X-Method": result.method,
        "X-Model-Version": result.model["version"],  # the model this request was pinned to
        "X-Contacts-Used": str(result.contacts_used),
        "X-Depth-Shape": f"{h},{w}",
        "X-TTA": result.tta,
        "X-Pixel-Size-Um": repr(float(result.pixel_size_um)),
    }
    if result.warnings:
        headers["X-Warnings"] = ", ".join(w.code for w in result.warnings)
        headers["X-Warning-Messages"] = to_header(result.warnings)
    headers["X-Uncertainty-Source"] = result.uncertainty_source
    if result.expected_mae_um is not None:
        headers["X-Expected-MAE-Um"] = f"{result.expected_mae_um:.6g}"
    return headers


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
            "headers": ANSWER_HEADERS,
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
    headers = _headers(result)
    unc = result.uncertainty
    if media == JSON:
        h, w = result.depth.shape
        body = CompleteResponse(
            width=w,
            height=h,
            depth_b64=depth_b64(result.depth),
            model=ModelRef(**result.model),
            method=result.method,
            pixel_size_um=result.pixel_size_um,
            contacts_used=result.contacts_used,
            contacts_merged=result.contacts_merged,
            request_id=rid,
            timings_ms={k: round(v, 3) for k, v in result.timings_ms.items()},
            tta=result.tta,
            warnings=[WarningOut(code=w.code, message=w.message) for w in result.warnings],
            uncertainty_b64=None if unc is None else depth_b64(unc),
            uncertainty_source=result.uncertainty_source,
            expected_mae_um=result.expected_mae_um,
        )
        return JSONResponse(body.model_dump(), headers=headers)
    if media == NPZ:
        data = await run_in_threadpool(encode_npz, result.depth, unc)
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
    targets = [TargetOut(x=int(t.x), y=int(t.y), region=int(t.region)) for t in result.targets]
    return PlanResponse(
        targets=targets,
        count=len(targets),
        strategy=result.strategy,
        request_id=rid,
        timings_ms={k: round(v, 3) for k, v in result.timings_ms.items()},
        expected_mae_um=result.expected_mae_um,
    )
