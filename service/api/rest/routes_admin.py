"""POST /v1/admin/model: swap the served model live (both transports; no restart).

The route needs the bearer token even on loopback: on a server without
``CELLDEPTH_API_TOKEN`` it answers 403, so that nobody who can merely reach the port can
change the model. The new file is loaded and warmed up beside the old one (the start's
warm-up, which checks the output shape); if that fails the old model keeps serving and the
answer is 422 naming ``path`` with the loader's reason. One swap at a time: 409 meanwhile.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Depends, Request, Response
from fastapi.security import HTTPAuthorizationCredentials
from pydantic import BaseModel, ConfigDict, Field
from starlette.concurrency import run_in_threadpool

from celldepth.api.rest.deps import EngineDep, bearer, get_engine, require_token
from celldepth.api.rest.errors import CROSS_SITE_WRITE, problem_responses
from celldepth.api.rest.schemas import ModelRef
from celldepth.core import fields
from celldepth.core.errors import FieldError, Forbidden, InvalidInput, MalformedInput, ModelError

router = APIRouter()
REASON_MAX_CHARS = 300  # ONNX Runtime's messages can run to pages
PATH_MAX_CHARS = 4096


class SwapRequest(BaseModel):
    """Which model file to serve from now on."""

    model_config = ConfigDict(extra="forbid")
    path: str = Field(
        min_length=1,
        max_length=PATH_MAX_CHARS,
        description="ONNX model file on the server's disk (absolute, or relative to the "
        "server's working directory)",
        examples=["/models/celldepth-2.onnx"],
    )


class SwapResponse(BaseModel):
    """The model now serving and the one it replaced."""

    model: ModelRef
    previous: ModelRef
    default_tta: str = Field(description="test-time ensemble of requests that name none")
    load_ms: float = Field(description="load + warm-up time of the new model, ms")


def require_admin(
    request: Request,
    creds: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)],
) -> None:
    """403 when the server sets no token (admin routes are off), else the token check (401)."""
    if get_engine(request).settings.token() is None:
        reason = "the server sets no CELLDEPTH_API_TOKEN, so admin routes are off"
        raise Forbidden("admin needs CELLDEPTH_API_TOKEN", [FieldError("Authorization", reason)])
    require_token(request, creds)


async def _path_of(request: Request) -> Path:
    """The body's ``path`` (a SwapRequest); MalformedInput / InvalidInput naming the field.

    Parsed here rather than by FastAPI, whose error locations drop a field named ``path``."""
    try:
        data = fields.loads(await request.body())
    except (ValueError, RecursionError):
        raise MalformedInput(
            "body is not JSON", [FieldError("body", 'must be JSON: {"path": "..."}')]
        ) from None
    value = data.get("path") if isinstance(data, dict) else None
    if not isinstance(value, str) or not 1 <= len(value) <= PATH_MAX_CHARS or "\x00" in value:
        reason = f"must be a file path of 1 to {PATH_MAX_CHARS} characters, without NUL"
        raise InvalidInput(f"path {reason}", [FieldError("path", reason)])
    if extra := sorted(set(data) - {"path"}):
        reason = f"unknown field {fields.show(extra[0], 80)}; only 'path' is accepted"
        raise InvalidInput(reason, [FieldError(str(extra[0])[:80], "unknown field")])
    return Path(value)


def _reason(exc: ModelError, path: Path) -> str:
    """The loader's reason without the leading path, cut to REASON_MAX_CHARS."""
    text = str(exc).removeprefix(f"{path}: ")
    return text if len(text) <= REASON_MAX_CHARS else text[: REASON_MAX_CHARS - 3] + "..."


@router.post(
    "/v1/admin/model",
    tags=["admin"],
    response_model=SwapResponse,
    dependencies=[Depends(require_admin)],
    responses=problem_responses(400, 401, 409, 413, 422, 503, *CROSS_SITE_WRITE),
    summary="Serve another model file from now on (loaded and warmed up first; no restart)",
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {"application/json": {"schema": SwapRequest.model_json_schema()}},
        }
    },
)
async def swap_model(request: Request, engine: EngineDep, response: Response) -> SwapResponse:
    path = await _path_of(request)
    serving = engine.model.describe()
    try:
        old, new, load_ms = await run_in_threadpool(engine.swap_model, path)
    except ModelError as exc:
        reason = _reason(exc, path)
        raise InvalidInput(
            f"model not swapped, still serving {serving}: {reason}", [FieldError("path", reason)]
        ) from None
    response.headers["X-Model-Version"] = new.version
    return SwapResponse(
        model=ModelRef(**new.ref()),
        previous=ModelRef(**old.ref()),
        default_tta=new.tta,
        load_ms=round(load_ms, 1),
    )
