"""`celldepth serve`: REST (uvicorn) and gRPC in one process over one Engine.

Start: load and check the model, bind both ports (health NOT_SERVING, /readyz 503), warm up,
then report ready. SIGTERM/SIGINT: report not-ready, stop accepting, finish admitted requests
(up to ``shutdown_grace_s``), exit 0.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import uvicorn
from pydantic import ValidationError

from service import logs
from service.engine import Engine
from service.runtime.card import ModelError
from service.settings import Settings

log = logging.getLogger("celldepth.serve")
# flag -> (type, help); each maps to the Settings field of the same name
FLAGS: dict[str, tuple[Any, str]] = {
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
    "capture_dir": (Path, "write each successful request as a training sample into DIR"),
    "shutdown_grace_s": (float, "seconds to finish admitted requests on SIGTERM (default 30)"),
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
        from service.api.rest.app import create_app

        self.settings = settings
        self.engine = Engine(settings)
        self.engine.load()
        self.grpc: Any = None
        self.grpc_port: int | None = None
        if settings.grpc_port >= 0:
            from service.api.grpc.server import create_server

            self.grpc, self.grpc_port = create_server(self.engine, settings)
        config = uvicorn.Config(
            create_app(self.engine, settings),
            host=settings.http_host,
            port=settings.http_port,
            log_config=None,
            access_log=False,
            lifespan="off",
            timeout_graceful_shutdown=max(1, int(settings.shutdown_grace_s)),
        )
        self.http = _Server(config)
        self._stopping = threading.Event()
        self._grpc_stopped = threading.Event()
        self.failed = False

    def stop(self, *_args: object) -> None:
        """Signal handler: begin a graceful shutdown of both transports (idempotent)."""
        if self._stopping.is_set():
            return
        self._stopping.set()
        log.info("shutting down: finishing admitted requests")
        self.engine.begin_drain()
        self.http.should_exit = True
        threading.Thread(target=self._stop_grpc, name="grpc-stop", daemon=True).start()

    def _stop_grpc(self) -> None:
        if self.grpc is not None:
            self.grpc.stop(self.settings.shutdown_grace_s).wait()
        self._grpc_stopped.set()

    def http_port(self) -> int:
        for server in getattr(self.http, "servers", []):
            for sock in server.sockets:
                return int(sock.getsockname()[1])
        return self.settings.http_port

    async def _main(self) -> None:
        task = asyncio.create_task(self.http.serve())
        while not self.http.started and not task.done():
            await asyncio.sleep(0.02)
        if task.done():  # bind failed: uvicorn logged why
            await task
            raise SystemExit(1)
        fields = {"http_port": self.http_port(), "grpc_port": self.grpc_port}
        log.info("listening", extra={"fields": fields})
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
        log.info("ready", extra={"fields": {"methods": self.engine.methods()}})
        await task

    def run(self) -> int:
        if self.grpc is not None:
            self.grpc.start()
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self.stop)
        asyncio.run(self._main())
        self.stop()
        self._grpc_stopped.wait(self.settings.shutdown_grace_s + 5)
        finished = self.engine.shutdown(self.settings.shutdown_grace_s)
        log.info("stopped", extra={"fields": {"all_requests_finished": finished}})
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
