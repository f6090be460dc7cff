"""gRPC: Complete/Plan/GetModel, health (NOT_SERVING until warm, drained at stop), reflection,
auth, overload, deadlines, message limits."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, TypeVar

import grpc
import numpy as np
import pytest
from grpc_health.v1 import health_pb2
from grpc_reflection.v1alpha import reflection_pb2, reflection_pb2_grpc

from celldepth.engine import CompleteRequest, Engine
from tests.service.conftest import complete_request, contacts_json, make_image, pb2, png

T = TypeVar("T")


def test_complete_matches_the_engine(running: Any) -> None:
    r = running()
    answer, call = r.stub.Complete.with_call(complete_request(method="delaunay"), timeout=30)
    depth = np.frombuffer(answer.depth, "<f4").reshape(answer.height, answer.width)
    direct = r.engine.complete(
        CompleteRequest(png(make_image()), contacts_json(), method="delaunay"), r.engine.model
    ).depth
    np.testing.assert_array_equal(depth, direct)
    assert (answer.units, answer.dtype, answer.contacts_used) == ("um", "float32", 4)
    assert "fill" in answer.timings_ms and answer.request_id
    meta = dict(call.initial_metadata())
    assert meta["x-request-id"] == answer.request_id and meta["x-model-version"] == "none"


def test_network_model_and_get_model(running: Any, tiny_model: Path) -> None:
    r = running(model=tiny_model)
    card = r.stub.GetModel(pb2.GetModelRequest(), timeout=10)
    assert card.name == "tiny-test" and card.network_available and card.methods[1] == "network"
    assert card.default_method == "auto"
    answer = r.stub.Complete(complete_request(), timeout=30)
    assert answer.method == "network" and answer.model.version == "0.0.1"


def test_network_without_model_is_unavailable(running: Any) -> None:
    r = running()
    with pytest.raises(grpc.RpcError) as info:
        r.stub.Complete(complete_request(method="network"), timeout=30)
    assert info.value.code() == grpc.StatusCode.UNAVAILABLE
    assert "no network model" in info.value.details()


def test_plan(running: Any) -> None:
    r = running()
    req = pb2.PlanRequest(image=png(make_image(96, 128)), count=10, strategy="uniform")
    answer = r.stub.Plan(req, timeout=30)
    assert 0 < len(answer.targets) <= 10 and answer.strategy == "uniform"


def test_health_not_serving_until_warm_then_draining(running: Any) -> None:
    r = running(warm=False)
    check = health_pb2.HealthCheckRequest(service="celldepth.v1.DepthCompletion")
    assert r.health.Check(check, timeout=5).status == health_pb2.HealthCheckResponse.NOT_SERVING
    with pytest.raises(grpc.RpcError) as info:
        r.stub.Complete(complete_request(method="delaunay"), timeout=30)
    assert info.value.code() == grpc.StatusCode.UNAVAILABLE
    r.warm()
    assert r.health.Check(check, timeout=5).status == health_pb2.HealthCheckResponse.SERVING
    r.server.health.enter_graceful_shutdown()
    assert r.health.Check(check, timeout=5).status == health_pb2.HealthCheckResponse.NOT_SERVING


def test_reflection_lists_every_service(running: Any) -> None:
    r = running()
    stub = reflection_pb2_grpc.ServerReflectionStub(r.channel)
    req = reflection_pb2.ServerReflectionRequest(list_services="")
    answer = next(iter(stub.ServerReflectionInfo(iter([req]), timeout=10)))
    names = {s.name for s in answer.list_services_response.service}
    assert {
        "celldepth.v1.DepthCompletion",
        "grpc.health.v1.Health",
        "grpc.reflection.v1alpha.ServerReflection",
    } <= names
    req = reflection_pb2.ServerReflectionRequest(
        file_containing_symbol="celldepth.v1.DepthCompletion"
    )
    answer = next(iter(stub.ServerReflectionInfo(iter([req]), timeout=10)))
    assert answer.file_descriptor_response.file_descriptor_proto


def test_token_in_authorization_metadata(running: Any) -> None:
    r = running(api_token="s3cret")
    with pytest.raises(grpc.RpcError) as info:
        r.stub.GetModel(pb2.GetModelRequest(), timeout=10)
    assert info.value.code() == grpc.StatusCode.UNAUTHENTICATED
    with pytest.raises(grpc.RpcError) as info:
        r.stub.GetModel(
            pb2.GetModelRequest(), timeout=10, metadata=(("authorization", "Bearer x"),)
        )
    assert info.value.code() == grpc.StatusCode.UNAUTHENTICATED
    ok = r.stub.GetModel(
        pb2.GetModelRequest(), timeout=10, metadata=(("authorization", "Bearer s3cret"),)
    )
    assert ok.name == "none"
    check = health_pb2.HealthCheckRequest(service="")
    assert r.health.Check(check, timeout=5).status == health_pb2.HealthCheckResponse.SERVING


def test_full_queue_is_resource_exhausted_with_retry_after(running: Any) -> None:
    r = running(queue_size=1)
    gate = threading.Event()
    held = r.engine.submit(lambda timeout, _model: gate.wait(timeout), 10)
    try:
        with pytest.raises(grpc.RpcError) as info:
            r.stub.Complete(complete_request(method="delaunay"), timeout=30)
        assert info.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
        assert dict(info.value.trailing_metadata())["retry-after"] == "1"
    finally:
        gate.set()
        held.result(5)


def test_deadline_is_honoured(running: Any) -> None:
    r = running(workers=1)
    gate = threading.Event()
    held = r.engine.submit(
        lambda timeout, _model: gate.wait(timeout), 10
    )  # occupies the only worker
    try:
        with pytest.raises(grpc.RpcError) as info:
            r.stub.Complete(complete_request(method="delaunay"), timeout=0.5)
        assert info.value.code() == grpc.StatusCode.DEADLINE_EXCEEDED
    finally:
        gate.set()
        held.result(5)


def test_message_limit_is_configurable(running: Any) -> None:
    r = running(grpc_max_message_bytes=64 * 1024)
    req = complete_request(method="delaunay")
    req.image = req.image + b"\0" * (100 * 1024)
    with pytest.raises(grpc.RpcError) as info:
        r.stub.Complete(req, timeout=10)
    assert info.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED


def test_structured_and_text_contacts_agree(running: Any) -> None:
    r = running()
    a = r.stub.Complete(complete_request(method="nearest"), timeout=30)
    text = pb2.CompleteRequest(
        image=png(make_image()), contacts_text=contacts_json().decode(), method="nearest"
    )
    b = r.stub.Complete(text, timeout=30)
    assert a.depth == b.depth


def answered_while_held(engine: Engine, call: Callable[[], T]) -> T:
    """Run ``call`` while the engine's only worker is busy, so that the server must wait for
    the answer; release the worker once the call is admitted (in flight), return its result."""
    gate = threading.Event()
    held = engine.submit(lambda timeout, _model: gate.wait(timeout), 30)
    with ThreadPoolExecutor(1) as pool:
        pending = pool.submit(call)
        for _ in range(600):  # until admitted behind the held work; at most 30 s
            if engine.admission.inflight >= 2 or pending.done():
                break
            time.sleep(0.05)
        gate.set()
        held.result(10)
        return pending.result(30)


def test_calls_without_a_deadline_are_answered(running: Any) -> None:
    """No client deadline: the server waits for the engine instead of failing INTERNAL."""
    r = running(workers=1)
    req = complete_request(method="delaunay")
    answer = answered_while_held(r.engine, lambda: r.stub.Complete(req))
    assert (answer.height, answer.width, answer.contacts_used) == (48, 64, 4)
    plan_req = pb2.PlanRequest(image=png(make_image(96, 128)), count=5, strategy="uniform")
    plan = answered_while_held(r.engine, lambda: r.stub.Plan(plan_req))
    assert 0 < len(plan.targets) <= 5


def test_sdk_without_a_deadline(live_factory: Any) -> None:
    """DepthClient(timeout=None, transport="grpc"): every call waits without a deadline."""
    from celldepth.client import DepthClient

    live = live_factory(workers=1)
    with DepthClient(live.grpc_target, transport="grpc", timeout=None, retries=0) as client:
        client.wait_until_ready(10)
        image, contacts = make_image(), contacts_json()
        result = answered_while_held(
            live.engine, lambda: client.complete(image, contacts, method="delaunay")
        )
        assert result.depth.shape == (48, 64) and result.contacts_used == 4
        targets = answered_while_held(
            live.engine, lambda: client.plan(make_image(96, 128), count=6, strategy="uniform")
        )
        assert 0 < len(targets) <= 6
        assert "delaunay" in client.model()["methods"]


def test_a_cancelled_call_drops_its_queued_work(
    running: Any, caplog: pytest.LogCaptureFixture
) -> None:
    """The client gives up while its call waits for the engine: the work never runs, the
    admission slot is freed, and the call is logged CANCELLED (not an internal error)."""
    r = running(workers=1)
    caplog.set_level(logging.INFO, logger="celldepth.grpc")
    gate = threading.Event()
    held = r.engine.submit(lambda timeout, _model: gate.wait(timeout), 30)
    try:
        call = r.stub.Complete.future(complete_request(method="delaunay"))
        for _ in range(600):  # until admitted behind the held work; at most 30 s
            if r.engine.admission.inflight >= 2:
                break
            time.sleep(0.05)
        assert r.engine.admission.inflight == 2
        call.cancel()
        for _ in range(600):
            if r.engine.admission.inflight == 1:
                break
            time.sleep(0.05)
        assert r.engine.admission.inflight == 1  # only the held work is left
    finally:
        gate.set()
        held.result(10)
    for _ in range(600):  # the handler logs once it has returned; at most 30 s
        if any(rec.name == "celldepth.grpc" for rec in caplog.records):
            break
        time.sleep(0.05)
    statuses = [
        rec.__dict__["fields"]["status"] for rec in caplog.records if rec.name == "celldepth.grpc"
    ]
    assert statuses == ["CANCELLED"]
    assert not [rec for rec in caplog.records if rec.levelno >= logging.ERROR]
