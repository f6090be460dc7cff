"""The OpenAPI document of one app, as its settings configure it.

Bearer security is declared only when ``CELLDEPTH_API_TOKEN`` is set: without a token the
``/v1/*`` routes answer without one (no ``security``, no ``securitySchemes``, no 401), and
``POST /v1/admin/model`` is switched off, so it is described by what it answers then (403,
and what the middleware answers before it: 413 for a declared body over the limit, 421).
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from celldepth.api.rest.errors import problem_responses
from celldepth.api.rest.schemas import CompleteJSONRequest, PlanJSONRequest

ADMIN = "/v1/admin/model"
ADMIN_OFF_STATUSES = (403, 413, 421)
ADMIN_OFF = (
    "Switched off on this server: it sets no CELLDEPTH_API_TOKEN, so every call is answered "
    "403 naming Authorization"
)
VERBS = ("get", "put", "post", "delete", "patch", "head", "options", "trace")


def document(app: FastAPI, token_set: bool) -> dict[str, Any]:
    """The app's OpenAPI document (cached on the app): JSON request models as components, and
    the security and admin route as ``token_set`` makes them."""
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
    if not token_set:
        _without_security(schema)
    app.openapi_schema = schema
    return schema


def _without_security(schema: dict[str, Any]) -> None:
    """No token configured: drop the bearer scheme and 401s; describe the admin route as off."""
    schema["components"].pop("securitySchemes", None)
    for path, item in schema.get("paths", {}).items():
        for verb in VERBS:
            operation = item.get(verb)
            if operation is None:
                continue
            operation.pop("security", None)
            operation.get("responses", {}).pop("401", None)
            if path == ADMIN:
                _switched_off(operation)


def _switched_off(operation: dict[str, Any]) -> None:
    """The admin operation of a server without a token: it answers only errors."""
    responses = problem_responses(*ADMIN_OFF_STATUSES)
    operation["responses"] = {
        str(status): {"description": entry["description"], "content": entry["content"]}
        for status, entry in responses.items()
    }
    operation["description"] = ADMIN_OFF
