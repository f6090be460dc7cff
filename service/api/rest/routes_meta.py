"""GET /v1/model (short; ?full=true or /v1/model/card: the whole card), /healthz, /readyz,
/metrics."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request, Response

from celldepth.api.rest.deps import EngineDep, require_token
from celldepth.api.rest.errors import CROSS_SITE_READ, problem_responses
from celldepth.api.rest.schemas import HeadlineMetric, Health, ModelCardOut, ModelSummaryOut
from celldepth.core.errors import FieldError, InvalidInput, NotReady
from celldepth.engine_inputs import AUTO
from celldepth.runtime.card import DEFAULT_PAD_MULTIPLE, ModelCard
from celldepth.served import ServedModel

router = APIRouter()


def _headline(card: ModelCard | None) -> list[HeadlineMetric]:
    """method=network's MAE (and × Delaunay) per contact count on the card's main test set.

    Read from the card's ``test_metrics[SET][COUNT]["network"]`` (the evaluation report's
    layout); the first set is taken when there is no "main". Empty when the card has none.
    """
    tests = card.metadata.get("test_metrics") if card else None
    if not isinstance(tests, dict) or not tests:
        return []
    name = "main" if "main" in tests else next(iter(tests))
    rows = tests[name] if isinstance(tests[name], dict) else {}
    out = []
    for count, methods in rows.items():
        net = methods.get("network") if isinstance(methods, dict) else None
        if not str(count).isdigit() or not isinstance(net, dict):
            continue
        mae, ratio = net.get("mae"), net.get("mae_vs_delaunay")
        if isinstance(mae, int | float):
            ratio = float(ratio) if isinstance(ratio, int | float) else None
            out.append(
                HeadlineMetric(
                    test_set=name, contacts=int(count), mae_um=mae, mae_vs_delaunay=ratio
                )
            )
    return sorted(out, key=lambda m: m.contacts)


def _summary(model: ServedModel) -> dict[str, Any]:
    card = model.card
    return {
        **model.ref(),
        "pixel_size_um": model.pixel_size_um,
        "tip_diameter_um": model.tip_diameter_um,
        "methods": model.methods(),
        "default_method": AUTO,
        "network_available": model.network_available,
        "default_tta": model.tta,
        "headline_metrics": _headline(card),
    }


def _full(model: ServedModel) -> ModelCardOut:
    card = model.card
    return ModelCardOut(
        **_summary(model),
        pad_multiple=card.pad_multiple if card else DEFAULT_PAD_MULTIPLE,
        inputs=card.inputs if card else [],
        outputs=card.outputs if card else [],
        metrics=card.metrics if card else {},
        metadata=card.metadata if card else {},
    )


@router.get(
    "/v1/model",
    tags=["model"],
    response_model=ModelSummaryOut | ModelCardOut,
    dependencies=[Depends(require_token)],
    responses=problem_responses(401, 422, *CROSS_SITE_READ),
    summary="The loaded model in short (the whole card with ?full=true)",
)
def read_model(
    engine: EngineDep,
    request: Request,
    response: Response,
    full: Annotated[bool, Query(description="the whole model card (as /v1/model/card)")] = False,
) -> ModelSummaryOut | ModelCardOut:
    unknown = sorted(set(request.query_params) - {"full"})
    if unknown:  # a misspelt ?ful=true would otherwise silently give the short answer
        reason = "unknown query parameter; the only one is 'full'"
        raise InvalidInput(
            "unknown query parameter", [FieldError(name[:64], reason) for name in unknown[:8]]
        )
    model = engine.model  # one snapshot for the body and its header (live swaps)
    response.headers["X-Model-Version"] = model.version
    return _full(model) if full else ModelSummaryOut(**_summary(model))


@router.get(
    "/v1/model/card",
    tags=["model"],
    response_model=ModelCardOut,
    dependencies=[Depends(require_token)],
    responses=problem_responses(401, *CROSS_SITE_READ),
    summary="The whole model card: training, evaluation, preprocessing, provenance",
)
def read_model_card(engine: EngineDep, response: Response) -> ModelCardOut:
    model = engine.model
    response.headers["X-Model-Version"] = model.version
    return _full(model)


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
    model = engine.model
    return Health(
        status="ready", network_available=model.network_available, methods=model.methods()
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
