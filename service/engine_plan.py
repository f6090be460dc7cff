"""The engine's contact planning (``Engine.plan``): the image-only strategies of
celldepth.core.planner, and strategy ``next`` from the network's uncertainty
(celldepth.core.planner_next). Runs on the engine pool, pinned to one served model."""

from __future__ import annotations

import numpy as np

from celldepth import engine_inputs as inputs
from celldepth.core import planner, planner_next
from celldepth.core.errors import FieldError, InvalidInput, NoNetworkModel
from celldepth.core.timing import stage
from celldepth.engine_types import PlanRequest, PlanResult
from celldepth.metrics import Metrics
from celldepth.served import ServedModel
from celldepth.settings import Settings


def plan(req: PlanRequest, model: ServedModel, settings: Settings, metrics: Metrics) -> PlanResult:
    """Contact targets for one image (x = column, y = row, integer pixels) with ``model`` (the
    request's snapshot: its pixel size, tip and network); raises core errors naming the bad
    field."""
    t: dict[str, float] = {}
    inputs.strategy(req.strategy)
    count = inputs.count(req.count, settings.max_contacts)
    seed = inputs.seed(req.seed)
    px = inputs.pixel_size(req.pixel_size_um, model.pixel_size_um)
    tip = inputs.tip_diameter(req.tip_diameter_um, model.tip_diameter_um)
    image = inputs.image(req.image, settings, t)
    if req.strategy == planner_next.STRATEGY:
        return _plan_next(req, model, image, px, tip, settings, metrics, t)
    with stage(t, "plan"):
        targets = planner.plan(
            image, count, req.strategy, seed, tip_diameter_um=tip, pixel_size_um=px
        )
    metrics.observe_stages("plan", t)
    return PlanResult(
        targets=list(targets), strategy=req.strategy, request_id=req.request_id, timings_ms=t
    )


def _plan_next(
    req: PlanRequest,
    model: ServedModel,
    image: np.ndarray,
    px: float,
    tip: float,
    settings: Settings,
    metrics: Metrics,
    t: dict[str, float],
) -> PlanResult:
    """Strategy next: the network's uncertainty from the contacts taken so far, then
    celldepth.core.planner_next (greedy, spacing rule, batch diversity)."""
    if req.contacts is None:
        reason = "strategy next needs the contacts taken so far"
        raise InvalidInput(f"contacts: {reason}", [FieldError("contacts", reason)])
    cset = inputs.contact_set(req.contacts, image.shape[:2], settings, t)
    predictor = model.predictor
    if predictor is None:
        raise NoNetworkModel(
            "strategy next needs the network model, which this server lacks",
            [FieldError("strategy", "next needs the network model")],
        )
    limit = settings.max_pixels
    pred = predictor.predict_full(image, cset, px, tta=model.tta, timings=t, max_pixels=limit)
    assert pred.uncertainty is not None
    with stage(t, "plan"):
        spacing = planner.min_spacing_px(tip_diameter_um=tip, pixel_size_um=px)
        pts = planner_next.plan_next(pred.uncertainty, cset.points, req.count, spacing)
        targets = planner.targets_of(pts, image.shape[:2])
    metrics.observe_stages("plan", t)
    return PlanResult(
        targets=targets,
        strategy=req.strategy,
        request_id=req.request_id,
        timings_ms=t,
        expected_mae_um=pred.expected_mae_um,
    )
