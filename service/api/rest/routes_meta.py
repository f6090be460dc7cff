"""GET /v1/model, /healthz, /readyz, /metrics."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Response

from service.api.rest.deps import EngineDep, require_token
from service.api.rest.errors import problem_responses
from service.api.rest.schemas import Health, ModelCardOut
from service.core.errors import NotReady
from service.runtime.card import DEFAULT_PAD_MULTIPLE, DEFAULT_TIP_DIAMETER_UM

router = APIRouter()


@router.get(
    "/v1/model",
    tags=["model"],
    response_model=ModelCardOut,
    dependencies=[Depends(require_token)],
    responses=problem_responses(401),
    summary="The loaded model and the methods this server answers",
)
def read_model(engine: EngineDep) -> ModelCardOut:
    card = engine.card
    ref = engine.model_ref()
    return ModelCardOut(
        **ref,
        pixel_size_um=engine.pixel_size_default,
        tip_diameter_um=card.tip_diameter_um if card else DEFAULT_TIP_DIAMETER_UM,
        pad_multiple=card.pad_multiple if card else DEFAULT_PAD_MULTIPLE,
        inputs=card.inputs if card else [],
        outputs=card.outputs if card else [],
        metrics=card.metrics if card else {},
        metadata=card.metadata if card else {},
        methods=engine.methods(),
        default_method="network",
        network_available=engine.network_available,
        default_tta=engine.tta,
    )


@router.get(
    "/healthz",
    tags=["health"],
    response_model=Health,
    response_model_exclude_none=True,
    summary="Liveness: the process answers",
)
def read_health() -> Health:
    return Health(status="ok")


@router.get(
    "/readyz",
    tags=["health"],
    response_model=Health,
    responses=problem_responses(503),
    summary="Readiness: the engine is warm and answers (see /v1/model for which methods)",
)
def read_ready(engine: EngineDep) -> Health:
    if not engine.ready:
        raise NotReady("engine not ready (warming up or shutting down)")
    return Health(
        status="ready", network_available=engine.network_available, methods=engine.methods()
    )


@router.get(
    "/metrics",
    tags=["health"],
    response_class=Response,
    responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}}}},
    summary="Prometheus metrics",
)
def read_metrics(engine: EngineDep) -> Response:
    data, content_type = engine.metrics.render()
    return Response(data, media_type=content_type)
