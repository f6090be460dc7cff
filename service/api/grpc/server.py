"""create_server(engine, settings) -> (server, port): DepthCompletion + health + reflection."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import grpc
from grpc_health.v1 import health, health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection

from celldepth.api.grpc.build import load
from celldepth.api.grpc.gateway import GatewayInterceptor
from celldepth.api.grpc.servicer import DepthCompletionServicer
from celldepth.engine import Engine
from celldepth.settings import Settings

SERVICE_NAME = "celldepth.v1.DepthCompletion"
HEADROOM_THREADS = 16
"""Handler threads beyond the admitted calls: health checks, reflection, refusals."""
BACKSTOP_RPCS = 1024
"""grpc's own concurrent-call limit: far above admission, only against a flood of streams."""


class GrpcServer:
    """A started-on-demand grpc.Server plus its health servicer.

    Health is NOT_SERVING until ``set_serving()`` (called once the engine is warm) and turns
    NOT_SERVING again in ``stop()`` before in-flight calls are given ``grace`` seconds.
    """

    def __init__(self, server: grpc.Server, health_servicer: health.HealthServicer) -> None:
        self.server = server
        self.health = health_servicer
        for name in ("", SERVICE_NAME):
            self.health.set(name, health_pb2.HealthCheckResponse.NOT_SERVING)

    def start(self) -> None:
        self.server.start()

    def set_serving(self) -> None:
        for name in ("", SERVICE_NAME):
            self.health.set(name, health_pb2.HealthCheckResponse.SERVING)

    def stop(self, grace: float | None) -> threading.Event:
        """Health NOT_SERVING, refuse new calls, let admitted ones finish; returns an Event."""
        self.health.enter_graceful_shutdown()
        return self.server.stop(grace)

    def wait_for_termination(self, timeout: float | None = None) -> bool:
        return bool(self.server.wait_for_termination(timeout))


def create_server(engine: Engine, settings: Settings) -> tuple[GrpcServer, int]:
    """Build (not start) the gRPC server on settings.grpc_host:grpc_port; port 0 = any free.

    The engine's admission is the gate: a call over its limit gets the service's
    RESOURCE_EXHAUSTED with ``retry-after``. Admitted calls hold at most ``queue_size`` handler
    threads, so HEADROOM_THREADS more keep health checks and refusals answered at once.
    """
    pb2, pb2_grpc = load()
    limit = settings.grpc_max_message_bytes
    threads = settings.queue_size + HEADROOM_THREADS
    interceptor = GatewayInterceptor(settings.token(), engine.metrics, engine.precheck)
    server = grpc.server(
        ThreadPoolExecutor(max_workers=threads, thread_name_prefix="grpc"),
        interceptors=[interceptor],
        maximum_concurrent_rpcs=max(BACKSTOP_RPCS, 4 * threads),
        options=[
            ("grpc.max_receive_message_length", limit),
            ("grpc.max_send_message_length", limit),
            ("grpc.so_reuseport", 0),
            # gRPC core's connection quota: a connection over the limit is closed on accept
            ("grpc.max_allowed_incoming_connections", settings.grpc_max_connections),
        ],
    )
    pb2_grpc.add_DepthCompletionServicer_to_server(DepthCompletionServicer(engine, pb2), server)
    health_servicer = health.HealthServicer(experimental_non_blocking=True)
    health_pb2_grpc.add_HealthServicer_to_server(health_servicer, server)
    names = (SERVICE_NAME, health.SERVICE_NAME, reflection.SERVICE_NAME)
    reflection.enable_server_reflection(names, server)
    address = f"{settings.grpc_host}:{settings.grpc_port}"
    port = server.add_insecure_port(address)
    if port == 0:
        raise OSError(f"cannot bind gRPC to {address}")
    return GrpcServer(server, health_servicer), port
