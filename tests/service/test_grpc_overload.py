"""gRPC under a burst over the admission limit: the service's own RESOURCE_EXHAUSTED with
retry-after for every refusal (logged and counted), health checks answered throughout."""

from __future__ import annotations

import concurrent.futures
import contextlib
import logging
import threading
import time
from collections.abc import Iterator
from typing import Any

import grpc
import pytest
from grpc_health.v1 import health_pb2
from grpc_reflection.v1alpha import reflection_pb2, reflection_pb2_grpc

from tests.service.conftest import Running, complete_request
from tests.service.test_grpc_hardening import grpc_log

HEALTH_CHECK = health_pb2.HealthCheckRequest(service="celldepth.v1.DepthCompletion")


def _sample(r: Running, endpoint: str, code: str) -> float:
    labels = {"transport": "grpc", "endpoint": endpoint, "status": code}
    total = 0.0
    for metric in r.engine.metrics.registry.collect():
        for s in metric.samples:
            if s.name == "celldepth_requests_total" and labels.items() <= s.labels.items():
                total += s.value
    return total


@contextlib.contextmanager
def open_reflection_streams(channel: grpc.Channel, n: int) -> Iterator[None]:
    """n reflection streams held open (as grpcurl or GUI clients keep them), each
    occupying a server handler thread until the block ends."""
    stop = threading.Event()
    stub = reflection_pb2_grpc.ServerReflectionStub(channel)

    def requests() -> Iterator[Any]:
        yield reflection_pb2.ServerReflectionRequest(list_services="")
        stop.wait(60)

    streams = [stub.ServerReflectionInfo(requests(), timeout=60) for _ in range(n)]
    try:
        for stream in streams:
            assert next(stream).list_services_response.service  # the stream is being served
        yield
    finally:
        stop.set()
        for stream in streams:
            stream.cancel()


@pytest.fixture
def saturated() -> Iterator[Running]:
    """A server with queue 4 and one engine worker."""
    r = Running(queue_size=4, workers=1)
    yield r
    r.close()


def test_burst_over_admission_refuses_with_retry_after_and_health_answers(
    saturated: Running, caplog: pytest.LogCaptureFixture
) -> None:
    """queue 4, the only engine worker held, 9 reflection streams open: 3 calls admitted and
    waiting, the other 21 refused by the service (RESOURCE_EXHAUSTED + retry-after, logged,
    counted); 8 health checks in the same burst and 8 more while it is held answer SERVING."""
    r = saturated
    caplog.set_level(logging.INFO, logger="celldepth.grpc")
    gate = threading.Event()
    held = r.engine.submit(
        lambda timeout, _model: gate.wait(timeout), 60
    )  # one admission slot + the only engine worker
    burst, checks = 24, 8
    start = threading.Barrier(burst + checks)
    req = complete_request(method="delaunay")

    def complete(_: int) -> tuple[grpc.StatusCode, dict[str, str]]:
        start.wait(30)
        try:
            r.stub.Complete(req, timeout=60)
        except grpc.RpcError as err:
            return err.code(), dict(err.trailing_metadata() or ())
        return grpc.StatusCode.OK, {}

    def health(_: int) -> Any:
        start.wait(30)
        return r.health.Check(HEALTH_CHECK, timeout=30).status

    with (
        open_reflection_streams(r.channel, 9),
        concurrent.futures.ThreadPoolExecutor(burst + checks) as pool,
    ):
        calls = [pool.submit(complete, i) for i in range(burst)]
        probes = [pool.submit(health, i) for i in range(checks)]
        try:
            for _ in range(600):  # the refusals come back at once; at most 30 s
                if sum(c.done() for c in calls) >= burst - 3:
                    break
                time.sleep(0.05)
            later = [r.health.Check(HEALTH_CHECK, timeout=10).status for _ in range(checks)]
        finally:
            gate.set()
        results = [c.result(60) for c in calls]
        statuses = [p.result(60) for p in probes] + later
    held.result(10)
    assert statuses == [health_pb2.HealthCheckResponse.SERVING] * (2 * checks)
    codes = [code for code, _ in results]
    assert codes.count(grpc.StatusCode.OK) == 3, codes
    refusals = [meta for code, meta in results if code == grpc.StatusCode.RESOURCE_EXHAUSTED]
    assert len(refusals) == burst - 3, codes
    assert all(meta.get("retry-after") == "1" for meta in refusals), refusals
    assert _sample(r, "Complete", "RESOURCE_EXHAUSTED") == burst - 3
    rejected = r.engine.metrics.registry.get_sample_value(
        "celldepth_rejected_total", {"reason": "overloaded"}
    )
    assert rejected == burst - 3
    logged = [f["status"] for f in grpc_log(caplog)]
    assert logged.count("RESOURCE_EXHAUSTED") == burst - 3 and logged.count("OK") == 3


def test_connections_over_the_limit_are_closed_and_the_open_ones_keep_working(
    running: Any,
) -> None:
    """grpc_max_connections=2: the Running fixture's channel and one more are served; a third
    channel's connection is closed on accept (UNAVAILABLE), and once one closes a new one
    gets in."""
    from grpc_health.v1 import health_pb2_grpc

    r = running(grpc_max_connections=2)
    target = r.target

    def check(channel: grpc.Channel) -> Any:
        return health_pb2_grpc.HealthStub(channel).Check(HEALTH_CHECK, timeout=5)

    assert check(r.channel).status == health_pb2.HealthCheckResponse.SERVING
    # own subchannel pools: channels to one target would otherwise share one connection
    own = [("grpc.use_local_subchannel_pool", 1)]
    second = grpc.insecure_channel(target, options=own)
    third = grpc.insecure_channel(target, options=own)
    try:
        assert check(second).status == health_pb2.HealthCheckResponse.SERVING
        with pytest.raises(grpc.RpcError) as info:
            check(third)
        assert info.value.code() == grpc.StatusCode.UNAVAILABLE
        assert check(r.channel).status == health_pb2.HealthCheckResponse.SERVING
        second.close()
        deadline = time.monotonic() + 10
        while True:  # the server counts the closed connection out asynchronously
            try:
                fresh = grpc.insecure_channel(target, options=own)
                assert check(fresh).status == health_pb2.HealthCheckResponse.SERVING
                fresh.close()
                break
            except grpc.RpcError:
                fresh.close()
                assert time.monotonic() < deadline, "a closed connection was never counted out"
                time.sleep(0.1)
    finally:
        second.close()
        third.close()
