"""Prometheus metrics of one service process (its own registry, so tests can build many apps)."""

from __future__ import annotations

from collections.abc import Callable

from prometheus_client import (
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    Info,
    generate_latest,
)
from prometheus_client.exposition import CONTENT_TYPE_LATEST

LATENCY_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)

OUTCOMES = {401: "unauthorized", 429: "overloaded", 503: "unavailable"}
# REST connections a limit closed (celldepth.api.rest.connections), by event
CONNECTION_EVENTS = ("evicted", "refused", "timed_out", "send_timed_out")


def outcome_of(status: int) -> str:
    """Coarse outcome label of an HTTP status (gRPC codes are translated to HTTP first)."""
    if status in OUTCOMES:
        return OUTCOMES[status]
    if status < 400:
        return "ok"
    return "client_error" if status < 500 else "server_error"


class Metrics:
    """Counters and histograms shared by the engine, REST and gRPC."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        self.requests = Counter(
            "celldepth_requests",
            "Requests answered, by transport, endpoint, status and outcome.",
            ["transport", "endpoint", "status", "outcome"],
            registry=self.registry,
        )
        self.latency = Histogram(
            "celldepth_request_duration_seconds",
            "Wall time from request start to answer, by transport and endpoint.",
            ["transport", "endpoint"],
            buckets=LATENCY_BUCKETS,
            registry=self.registry,
        )
        self.stage = Histogram(
            "celldepth_stage_duration_seconds",
            "Engine time per stage "
            "(decode, validate, rescale, augment, infer, correct, restore, fill).",
            ["stage", "method"],
            buckets=LATENCY_BUCKETS,
            registry=self.registry,
        )
        self.inflight = Gauge(
            "celldepth_inflight_requests",
            "Requests admitted (running + waiting).",
            registry=self.registry,
        )
        self.rejected = Counter(
            "celldepth_rejected",
            "Requests refused at admission, by reason.",
            ["reason"],
            registry=self.registry,
        )
        self.captures = Counter(
            "celldepth_captures", "Capture writes, by outcome.", ["outcome"], registry=self.registry
        )
        self.ready = Gauge(
            "celldepth_ready", "1 when the engine can answer.", registry=self.registry
        )
        self.model_swaps = Counter(
            "celldepth_model_swaps",
            "Live model swaps (POST /v1/admin/model, SIGHUP), by result (ok, failed).",
            ["result"],
            registry=self.registry,
        )
        for result in ("ok", "failed"):
            self.model_swaps.labels(result)  # exported as 0 before the first swap
        self.connection_events = Counter(
            "celldepth_connection_events",
            "REST connections closed by a limit, by event: evicted (the idle one, at the "
            "connection limit), refused (every one busy), timed_out (headers too slow), "
            "send_timed_out (answer unread for CELLDEPTH_SEND_TIMEOUT_S; reset).",
            ["event"],
            registry=self.registry,
        )
        for event in CONNECTION_EVENTS:
            self.connection_events.labels(event)
        self.model = Info(
            "celldepth_model",
            "The model serving now: name, version, sha256 (name 'none': no network model).",
            registry=self.registry,
        )

    def set_model(self, ref: dict[str, str]) -> None:
        """Label celldepth_model_info with the serving model's {name, version, sha256}."""
        self.model.info(ref)

    def track_inflight(self, fn: Callable[[], float]) -> None:
        self.inflight.set_function(fn)

    def observe_request(
        self, transport: str, endpoint: str, status: int, seconds: float, label: str | None = None
    ) -> None:
        """One answered request; ``label`` replaces the status label (gRPC code names)."""
        self.requests.labels(transport, endpoint, label or str(status), outcome_of(status)).inc()
        self.latency.labels(transport, endpoint).observe(seconds)

    def observe_stages(self, method: str, timings_ms: dict[str, float]) -> None:
        for stage, ms in timings_ms.items():
            self.stage.labels(stage, method).observe(ms / 1000.0)

    def render(self) -> tuple[bytes, str]:
        return generate_latest(self.registry), CONTENT_TYPE_LATEST
