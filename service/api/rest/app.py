"""create_app(engine, settings): the FastAPI application over one Engine."""

from __future__ import annotations

import importlib.metadata
from typing import Any

from fastapi import Depends, FastAPI
from fastapi.openapi.utils import get_openapi

from service.api.rest import errors
from service.api.rest.deps import require_token
from service.api.rest.middleware import RequestContextMiddleware
from service.api.rest.routes_depth import router as depth_router
from service.api.rest.routes_meta import router as meta_router
from service.api.rest.schemas import CompleteJSONRequest, PlanJSONRequest
from service.engine import Engine
from service.settings import Settings

DESCRIPTION = """Dense height maps (µm) of cell dishes from a microscope image and sparse
micropipette contacts. Errors are RFC 9457 `application/problem+json`."""


def _openapi(app: FastAPI) -> dict[str, Any]:
    if app.openapi_schema:
        return app.openapi_schema
    schema = get_openapi(
        title=app.title, version=app.version, description=app.description, routes=app.routes
    )
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    for model in (CompleteJSONRequest, PlanJSONRequest):
        extra = model.model_json_schema(ref_template="#/components/schemas/{model}")
        components.update(extra.pop("$defs", {}))
        components[model.__name__] = extra
    app.openapi_schema = schema
    return schema


def _version() -> str:
    try:
        return importlib.metadata.version("celldepth")
    except importlib.metadata.PackageNotFoundError:
        return "0.0.0"


def create_app(engine: Engine, settings: Settings | None = None) -> FastAPI:
    """The REST app. ``settings`` defaults to the engine's (they must be the same object)."""
    settings = settings or engine.settings
    app = FastAPI(title="celldepth", version=_version(), description=DESCRIPTION)
    app.state.engine = engine
    app.state.settings = settings
    errors.install(app)
    app.include_router(depth_router, dependencies=[Depends(require_token)])
    app.include_router(meta_router)
    app.add_middleware(
        RequestContextMiddleware,
        max_body_bytes=settings.max_body_bytes,
        body_timeout_s=settings.body_timeout_s,
        metrics=engine.metrics,
        model_version=lambda: engine.model_ref()["version"],
    )
    app.openapi = lambda: _openapi(app)  # type: ignore[method-assign]
    return app
