"""DepthClient: the SDK rig software uses (REST or gRPC; no onnxruntime, no torch)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, Literal, TypeVar

from celldepth.client.exceptions import RETRYABLE, CellDepthClientError, NotReady
from celldepth.client.transport import SwapsModels, Transport
from celldepth.client.types import (
    ContactsIn,
    DepthResult,
    ImageIn,
    Target,
    contacts_payload,
    image_bytes,
)

T = TypeVar("T")
MIB = 1024 * 1024


class DepthClient:
    """Client of one celldepth server.

    Args:
        url: ``http://host:8080`` (REST) or ``host:50051`` / ``grpc://host:50051`` (gRPC).
        transport: "rest" or "grpc".
        token: bearer token, when the server sets CELLDEPTH_API_TOKEN.
        timeout: seconds per attempt (gRPC deadline); None waits without a limit.
        retries: extra attempts on 429 / 503 / UNAVAILABLE / RESOURCE_EXHAUSTED / connection
            errors, waiting the server's Retry-After or else backoff_s · 2^attempt (max 10 s).
            A 503 without Retry-After (no network model on the server) is not retried.
    """

    def __init__(
        self,
        url: str,
        transport: Literal["rest", "grpc"] = "rest",
        token: str | None = None,
        timeout: float | None = 30.0,
        retries: int = 3,
        backoff_s: float = 0.25,
        max_message_bytes: int = 64 * MIB,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.retries = max(0, retries)
        self.backoff_s = backoff_s
        self._sleep = sleep
        self._transport: Transport
        if transport == "rest":
            from celldepth.client.rest import RestTransport

            self._transport = RestTransport(url, token, timeout)
        elif transport == "grpc":
            from celldepth.client.grpc_transport import GrpcTransport

            self._transport = GrpcTransport(url, token, timeout, max_message_bytes)
        else:
            raise ValueError(f"transport must be 'rest' or 'grpc', got {transport!r}")

    def _retrying(self, call: Callable[[], T]) -> T:
        for attempt in range(self.retries + 1):
            try:
                return call()
            except RETRYABLE as exc:
                assert isinstance(exc, CellDepthClientError)
                permanent = isinstance(exc, NotReady) and exc.retry_after_s is None
                if attempt == self.retries or permanent:
                    raise
                wait = min(10.0, self.backoff_s * 2**attempt)
                if exc.retry_after_s is not None:
                    wait = min(60.0, max(wait, exc.retry_after_s))
                self._sleep(wait)
        raise AssertionError("unreachable")

    def complete(
        self,
        image: ImageIn,
        contacts: ContactsIn,
        pixel_size_um: float | None = None,
        method: str | None = None,
        tta: str | None = None,
        folds: int | None = None,
    ) -> DepthResult:
        """Dense height map (float32 (H, W) µm) of ``image`` from ``contacts``, checked against
        its own contacts (``r.heldout_mae_um``, ``r.self_check``).

        method: None or "auto" (the server's default: the method that measures best on these
        contacts), "network" or a classical fill (``model()["methods"]``).
        tta: method=network's test-time ensemble, "none" (one pass, fastest), "hflip",
        "flip4" or "d4" (8 passes); None: the server's default (``model()["default_tta"]``).
        folds: the self-check's folds, 2-10 (None: the server's, 5); 0 skips the check (no
        heldout_mae_um, and method=auto answers with its default method).

        image: ndarray (H, W[, C]) uint8/uint16, encoded file bytes, or a path.
        contacts: (N, 3) array x, y, height_um; dicts; (x, y, h[, kind]) tuples; JSON/CSV
        bytes; or a path to a JSON/CSV file. x = column, y = row in pixels.
        """
        img = image_bytes(image)
        body, _ = contacts_payload(contacts)
        return self._retrying(
            lambda: self._transport.complete(img, body, pixel_size_um, method, tta, folds)
        )

    def plan(
        self,
        image: ImageIn,
        count: int = 300,
        strategy: str = "regions",
        seed: int = 0,
        pixel_size_um: float | None = None,
    ) -> list[Target]:
        """Where to place ``count`` contacts on ``image``."""
        img = image_bytes(image)
        return self._retrying(
            lambda: self._transport.plan(img, count, strategy, seed, pixel_size_um)
        )

    def plan_next(
        self,
        image: ImageIn,
        contacts: ContactsIn,
        count: int = 10,
        pixel_size_um: float | None = None,
    ) -> list[Target]:
        """Where the next ``count`` contacts most reduce the map's expected error, given the
        ``contacts`` taken so far (strategy ``next``: the network's uncertainty map, greedy with
        the tip-spacing rule and spread over the frame; needs a server with the network)."""
        img = image_bytes(image)
        body, _ = contacts_payload(contacts)
        return self._retrying(
            lambda: self._transport.plan(img, count, "next", 0, pixel_size_um, body)
        )

    def model(self, full: bool = False) -> dict[str, Any]:
        """The server's model: name, version, sha256, pixel_size_um, tip_diameter_um, methods,
        default_method, network_available, default_tta and (REST) headline_metrics; with
        ``full`` also the whole card (inputs, outputs, metrics, metadata, ...). gRPC's GetModel
        always sends the whole card."""
        return self._retrying(lambda: self._transport.model(full))

    def swap_model(self, path: str) -> dict[str, Any]:
        """Make the server serve the ONNX file at ``path`` (on the server's disk) from now on,
        without a restart; requests already running finish on the old model. REST only; needs
        the server's token (Unauthorized: 401 wrong or missing, 403 the server sets none).

        Returns {"model": {name, version, sha256}, "previous": {...}, "default_tta", "load_ms"}.
        Raises InvalidInput (422, ``errors[0].field == "path"``: the file is missing, not ONNX,
        not a celldepth model or failed its warm-up; the old model keeps serving; 409: another
        swap is running). Not retried.
        """
        if not isinstance(self._transport, SwapsModels):
            raise ValueError("swap_model needs the REST transport (the admin route is REST only)")
        return self._transport.swap_model(str(path))

    def wait_until_ready(self, timeout: float = 60.0, interval: float = 0.25) -> None:
        """Poll readiness until the server answers ready; NotReady after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while not self._transport.ready():
            if time.monotonic() >= deadline:
                raise NotReady(f"server not ready after {timeout:g} s")
            time.sleep(interval)

    def close(self) -> None:
        self._transport.close()

    def __enter__(self) -> DepthClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
