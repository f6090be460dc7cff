"""`celldepth serve`: REST (uvicorn) and gRPC in one process over one Engine.

Start: load and check the model, bind both ports (health NOT_SERVING, /readyz 503), warm up,
then report ready. SIGTERM/SIGINT: report not-ready, stop accepting, finish in-flight requests
and exit 0, all within ``shutdown_grace_s`` (REST requests still running at the drain cutoff,
shortly before, are answered 503). Keep the grace below the orchestrator's kill timeout
(Kubernetes ``terminationGracePeriodSeconds``, compose ``stop_grace_period``). SIGHUP: load the
``model`` setting's file again and swap to it live (Engine.swap_model; a file that fails to
load or warm up is logged at error level and the old model keeps serving).

REST runs on uvicorn's h11 protocol with the connection limits of ``api.rest.connections``
(header timeout, send timeout, connection limit, rate-limited accept errors).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import math
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import uvicorn
from pydantic import ValidationError

from celldepth import logs
from celldepth.api.rest import connections, origin
from celldepth.api.rest.middleware import Drain
from celldepth.core.errors import ModelError, SwapInProgress
from celldepth.engine import Engine
from celldepth.settings import Settings

if TYPE_CHECKING:
    from celldepth.api.grpc.server import GrpcServer

log = logging.getLogger("celldepth.serve")
# flag -> (type, help); each maps to the Settings field of the same name
FLAGS: dict[str, tuple[Callable[[str], object], str]] = {
    "http_host": (str, "REST bind address (default 127.0.0.1; 0.0.0.0 for all interfaces)"),
    "http_port": (int, "REST port (default 8080; 0 = any free port)"),
    "grpc_host": (str, "gRPC bind address (default 127.0.0.1)"),
    "grpc_port": (int, "gRPC port (default 50051; 0 = any free port; -1 = no gRPC)"),
    "model": (Path, "ONNX model (default: the bundled service/models/celldepth-default.onnx)"),
    "api_token": (str, "bearer token required on /v1/* (prefer the env var CELLDEPTH_API_TOKEN)"),
    "threads": (int, "ONNX Runtime intra-op threads (default: cores this process may use)"),
    "workers": (int, "requests computed at the same time (default 2)"),
    "queue_size": (int, "requests admitted, running + waiting; more get 429 (default 2 = workers)"),
    "max_body_bytes": (int, "request body limit (default 64 MiB)"),
    "max_pixels": (int, "decoded image width*height limit (default 2048*2048)"),
    "max_contacts": (int, "contacts per request limit (default 20000)"),
    "grpc_max_message_bytes": (int, "gRPC message limit (default 64 MiB)"),
    "retry_after_s": (float, "Retry-After seconds sent with 429 (default 1)"),
    "body_timeout_s": (float, "408 when the client sends no body data for this long (default 30)"),
    "body_deadline_s": (float, "408 unless the whole body arrives within this (default 120)"),
    "send_timeout_s": (float, "reset a connection whose answer is unread this long (default 60)"),
    "header_timeout_s": (float, "close a connection without complete headers after (default 10)"),
    "keep_alive_s": (int, "close an idle keep-alive connection after this (default 5)"),
    "max_connections": (int, "open REST connections; more close the longest-idle (default 1000)"),
    "grpc_max_connections": (int, "open gRPC connections; more are closed (default 1000)"),
    "allowed_hosts": (str, "Host names accepted, comma-separated; '*' = any (default loopback)"),
    "allowed_origins": (str, "cross-site browser origins allowed, with CORS (default none)"),
    "capture_dir": (Path, "write each successful request as a training sample into DIR"),
    "shutdown_grace_s": (float, "seconds to finish in-flight requests on SIGTERM (default 20)"),
    "log_level": (str, "debug, info, warning or error"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags override the CELLDEPTH_* environment, which overrides the defaults."""
    for name, (kind, help_text) in FLAGS.items():
        parser.add_argument("--" + name.replace("_", "-"), dest=name, type=kind, help=help_text)


def settings_from(args: argparse.Namespace) -> Settings:
    given = {k: v for k, v in vars(args).items() if k in FLAGS and v is not None}
    return Settings(**given)


class _Server(uvicorn.Server):
    """uvicorn without its own signal handling: serve.py owns SIGTERM for both transports."""

    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        yield


class Service:
    """Both servers over one engine; ``run()`` blocks until shutdown is complete."""

    def __init__(self, settings: Settings) -> None:
        from celldepth.api.rest.app import create_app

        self.settings = settings
        self.engine = Engine(settings)
        self.engine.load()
        self.grpc: GrpcServer | None = None
        self.grpc_port: int | None = None
        if settings.grpc_port >= 0:
            from celldepth.api.grpc.server import create_server

            self.grpc, self.grpc_port = create_server(self.engine, settings)
        self.drain = Drain()
        self.limits = connections.ConnectionLimits(
            connections.fit_open_files(settings.max_connections),
            settings.header_timeout_s,
            settings.send_timeout_s,
            self.engine.metrics,
        )
        app = create_app(
            self.engine, settings, allowed_hosts=origin.allowed_hosts(settings), drain=self.drain
        )
        config = uvicorn.Config(
            app,
            host=settings.http_host,
            port=settings.http_port,
            http=connections.protocol_class(self.limits),
            backlog=connections.BACKLOG,
            log_config=None,
            access_log=False,
            lifespan="off",
            timeout_keep_alive=settings.keep_alive_s,
            timeout_graceful_shutdown=max(1, math.ceil(settings.shutdown_grace_s)),
        )
        self.http = _Server(config)
        self._deadline = math.inf  # monotonic time by which shutdown must be complete
        self._stopping = threading.Event()
        self._grpc_stopped = threading.Event()
        self.failed = False

    def stop(self, *_args: object) -> None:
        """Signal handler: begin a graceful shutdown of both transports (idempotent)."""
        if self._stopping.is_set():
            return
        self._stopping.set()
        self._deadline = time.monotonic() + self.settings.shutdown_grace_s
        log.info("shutting down: finishing admitted requests")
        self.drain.begin(self.settings.shutdown_grace_s)
        self.engine.begin_drain()
        self.http.should_exit = True
        threading.Thread(target=self._stop_grpc, name="grpc-stop", daemon=True).start()

    def reload(self, *_args: object) -> None:
        """SIGHUP handler: swap to the model setting's file again, on a thread of its own."""
        threading.Thread(target=self._reload, name="model-reload", daemon=True).start()

    def _reload(self) -> None:
        if self._stopping.is_set() or not self.engine.ready:
            log.warning("SIGHUP ignored: the server is starting or shutting down")
            return
        log.info("SIGHUP: reloading the model", extra={"fields": {"path": self.settings.model}})
        try:
            self.engine.swap_model(self.settings.model)
        except (ModelError, SwapInProgress) as exc:  # the old model keeps serving
            log.error("SIGHUP: model not reloaded: %s", exc)

    def _stop_grpc(self) -> None:
        if self.grpc is not None:
            self.grpc.stop(self.settings.shutdown_grace_s).wait()
        self._grpc_stopped.set()

    def http_port(self) -> int:
        for server in getattr(self.http, "servers", []):
            for sock in server.sockets:
                return int(sock.getsockname()[1])
        return self.settings.http_port

    def _left(self) -> float:
        """Seconds left of the shutdown grace (0 when spent)."""
        return max(0.0, self._deadline - time.monotonic())

    async def _main(self) -> None:
        self.drain.bind(asyncio.get_running_loop())
        task = asyncio.create_task(self.http.serve())
        while not self.http.started and not task.done():
            await asyncio.sleep(0.02)
        if task.done():  # bind failed: uvicorn logged why
            await task
            raise SystemExit(1)
        fields = {"http_port": self.http_port(), "grpc_port": self.grpc_port}
        log.info("listening", extra={"fields": fields})
        model = self.engine.model.ref()
        log.info(
            "warming up", extra={"fields": {"model": model["name"], "version": model["version"]}}
        )
        start = time.perf_counter()
        try:
            await asyncio.get_running_loop().run_in_executor(None, self.engine.warm_up)
        except ModelError as exc:
            log.error("cannot start: %s", exc)
            self.failed = True
            self.stop()
            await task
            return
        if self.grpc is not None and not self._stopping.is_set():
            self.grpc.set_serving()
        warmup_ms = round((time.perf_counter() - start) * 1000.0, 1)
        ready = {"methods": self.engine.model.methods(), "warmup_ms": warmup_ms}
        log.info("ready", extra={"fields": ready})
        await task

    def run(self) -> int:
        if self.grpc is not None:
            self.grpc.start()
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self.stop)
        if hasattr(signal, "SIGHUP"):  # not on Windows
            signal.signal(signal.SIGHUP, self.reload)
        asyncio.run(self._main())
        self.stop()
        self._grpc_stopped.wait(self._left() + 1.0)
        finished = self.engine.shutdown(self._left())
        fields = {
            "all_requests_finished": finished,
            "connections": self.limits.counts,
            "log_suppressed": logs.suppressed(),  # rate-limited warnings not yet counted
        }
        log.info("stopped", extra={"fields": fields})
        return 2 if self.failed else 0


def run(args: argparse.Namespace) -> int:
    try:
        settings = settings_from(args)
    except ValidationError as exc:
        print(f"celldepth serve: invalid settings:\n{exc}", file=sys.stderr)
        return 2
    logs.configure(settings.log_level)
    try:
        service = Service(settings)
    except ModelError as exc:
        log.error("cannot start: %s", exc)
        return 2
    return service.run()
