"""create_app(engine, settings): the FastAPI application over one Engine."""

from __future__ import annotations

import importlib.metadata
from collections.abc import Collection

from fastapi import Depends, FastAPI

from celldepth.api.rest import errors, openapi
from celldepth.api.rest.deps import require_token
from celldepth.api.rest.middleware import Drain, RequestContextMiddleware
from celldepth.api.rest.origin import CrossSiteMiddleware, allowed_origins
from celldepth.api.rest.routes_admin import router as admin_router
from celldepth.api.rest.routes_depth import router as depth_router
from celldepth.api.rest.routes_meta import router as meta_router
from celldepth.api.rest.routes_viewer import router as viewer_router
from celldepth.engine import Engine
from celldepth.settings import Settings

DESCRIPTION = """Dense height maps (µm) of cell dishes from a microscope image and sparse
micropipette contacts. Errors are RFC 9457 `application/problem+json`."""


def _version() -> str:
    try:
        return importlib.metadata.version("celldepth")
    except importlib.metadata.PackageNotFoundError:
        return "0.0.0"


def create_app(
    engine: Engine,
    settings: Settings | None = None,
    *,
    allowed_hosts: Collection[str] | None = None,
    drain: Drain | None = None,
) -> FastAPI:
    """The REST app. ``settings`` defaults to the engine's (they must be the same object).

    ``allowed_hosts``: Host names accepted (``celldepth serve`` passes
    ``origin.allowed_hosts(settings)``); None = no Host check, for in-process clients.
    ``drain``: the shutdown cutoff of in-flight requests (see middleware.Drain).
    /docs and /redoc (scripts from a CDN) exist only with ``settings.docs``; /openapi.json always
    (bearer security in it only when ``settings`` sets a token: see api.rest.openapi).
    """
    settings = settings or engine.settings
    app = FastAPI(
        title="celldepth",
        version=_version(),
        description=DESCRIPTION,
        docs_url="/docs" if settings.docs else None,
        redoc_url="/redoc" if settings.docs else None,
    )
    app.state.engine = engine
    app.state.settings = settings
    errors.install(app)
    app.include_router(depth_router, dependencies=[Depends(require_token)])
    app.include_router(meta_router)
    app.include_router(admin_router)  # POST /v1/admin/model: its own token rule
    app.include_router(viewer_router)  # GET / : the browser viewer (no token: it asks)
    app.add_middleware(
        CrossSiteMiddleware, hosts=allowed_hosts, origins=allowed_origins(settings)
    )  # inside the request context: refusals get a request id, a log line and metrics
    app.add_middleware(
        RequestContextMiddleware,
        max_body_bytes=settings.max_body_bytes,
        body_timeout_s=settings.body_timeout_s,
        body_deadline_s=settings.body_deadline_s,
        drain=drain,
        metrics=engine.metrics,
        model_version=lambda: engine.model.version,
    )
    token_set = settings.token() is not None
    app.openapi = lambda: openapi.document(app, token_set)  # type: ignore[method-assign]
    return app
