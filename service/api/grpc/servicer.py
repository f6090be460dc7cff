"""celldepth.v1.DepthCompletion: translate messages to engine requests and back (results via
celldepth.api.wire); nothing else."""

from __future__ import annotations

import json
from collections.abc import Callable
from concurrent.futures import CancelledError
from concurrent.futures import TimeoutError as FutureTimeout
from types import ModuleType
from typing import TYPE_CHECKING, TypeVar

import grpc

from celldepth.api import wire
from celldepth.api.grpc.gateway import REQUEST_ID
from celldepth.api.grpc.requests import complete_request, plan_request
from celldepth.engine import AUTO, CompleteRequest, Engine, PlanRequest
from celldepth.runtime.card import DEFAULT_PAD_MULTIPLE
from celldepth.served import ServedModel

if TYPE_CHECKING:
    from celldepth.api.grpc._gen import celldepth_pb2

T = TypeVar("T")
R = TypeVar("R", CompleteRequest, PlanRequest)
NO_DEADLINE_S = 1e7
"""``time_remaining()`` above this many seconds (~4 months) means the client set no deadline."""


def wait_limit(context: grpc.ServicerContext) -> float | None:
    """Seconds left until the call's deadline; None (wait for the answer) without a deadline."""
    remaining = context.time_remaining()
    if remaining is None or remaining > NO_DEADLINE_S:
        return None
    return float(remaining)


class DepthCompletionServicer:
    """Unary handlers; errors raised here are mapped by errors.GatewayInterceptor."""

    def __init__(self, engine: Engine, pb2: ModuleType) -> None:
        self.engine = engine
        self.pb2 = pb2

    def _run(self, fn: Callable[[R, ServedModel], T], req: R, context: grpc.ServicerContext) -> T:
        """Admit, compute on the engine pool, honour the deadline (if the client set one)."""
        model = self.engine.model  # the request runs on it: metadata and answer agree
        context.send_initial_metadata(
            (("x-request-id", req.request_id), ("x-model-version", model.version))
        )
        future = self.engine.submit(fn, req, model)
        context.add_callback(future.cancel)  # the call ended first: drop the work if not started
        try:
            return future.result(timeout=wait_limit(context))
        except FutureTimeout:
            future.cancel()
            context.abort(grpc.StatusCode.DEADLINE_EXCEEDED, "deadline exceeded before the answer")
            raise
        except CancelledError:
            context.abort(grpc.StatusCode.CANCELLED, "the call ended before the answer")
            raise

    def Complete(
        self, request: celldepth_pb2.CompleteRequest, context: grpc.ServicerContext
    ) -> celldepth_pb2.CompleteResponse:
        req = complete_request(request, REQUEST_ID.get())
        return wire.complete_to_grpc(self._run(self.engine.complete, req, context), self.pb2)

    def Plan(
        self, request: celldepth_pb2.PlanRequest, context: grpc.ServicerContext
    ) -> celldepth_pb2.PlanResponse:
        req = plan_request(request, REQUEST_ID.get())
        return wire.plan_to_grpc(self._run(self.engine.plan, req, context), self.pb2)

    def GetModel(
        self, request: celldepth_pb2.GetModelRequest, context: grpc.ServicerContext
    ) -> celldepth_pb2.ModelCard:
        return self._model_card(self.engine.model)  # one snapshot for the whole card

    def _model_card(self, model: ServedModel) -> celldepth_pb2.ModelCard:
        card = model.card
        return self.pb2.ModelCard(
            **model.ref(),
            pixel_size_um=model.pixel_size_um,
            tip_diameter_um=model.tip_diameter_um,
            pad_multiple=card.pad_multiple if card else DEFAULT_PAD_MULTIPLE,
            inputs=card.inputs if card else [],
            outputs=card.outputs if card else [],
            methods=model.methods(),
            default_method=AUTO,
            network_available=model.network_available,
            default_tta=model.tta,
            metrics_json=json.dumps(card.metrics if card else {}, default=str),
            metadata_json=json.dumps(card.metadata if card else {}, default=str),
        )
