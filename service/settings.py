"""Service settings: environment variables ``CELLDEPTH_*``, overridden by ``celldepth serve`` flags.

Defaults bind to loopback (127.0.0.1) so a rig PC does not expose an unauthenticated service to
the lab network by accident; containers set ``CELLDEPTH_HTTP_HOST=0.0.0.0`` and
``CELLDEPTH_GRPC_HOST=0.0.0.0`` explicitly. A port of 0 binds a free port (logged at start).
For the same reason REST answers only requests addressed to a loopback name or the bind address
(``Host``; DNS rebinding) and refuses state-changing requests from other web sites (``Origin``)
unless ``CELLDEPTH_ALLOWED_HOSTS`` / ``CELLDEPTH_ALLOWED_ORIGINS`` allow them.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from celldepth.core import symmetry

BUNDLED_MODEL = Path(__file__).resolve().parent / "models" / "celldepth-default.onnx"
MIB = 1024 * 1024
# defaults shown in the settings table where repr(default) would not say what the user gets
SHOWN_DEFAULTS = {"threads": "cores available", "model": "service/models/celldepth-default.onnx"}
TTA_CHOICES = ("model", *symmetry.MODES)  # model: the model's own (its metadata key tta)
_PASSES = "/".join(str(len(syms)) for syms in symmetry.MODES.values())


def available_cores() -> int:
    """Number of CPU cores this process may run on (affinity mask, not the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


class Settings(BaseSettings):
    """Every knob of ``celldepth serve``; env var = ``CELLDEPTH_`` + upper-case field name."""

    model_config = SettingsConfigDict(env_prefix="CELLDEPTH_", extra="ignore")

    http_host: str = "127.0.0.1"
    http_port: int = Field(default=8080, ge=0, le=65535)
    grpc_host: str = "127.0.0.1"
    grpc_port: int = Field(default=50051, ge=-1, le=65535, description="-1 disables gRPC")
    model: Path = Field(
        default=BUNDLED_MODEL, description="ONNX model; a missing file disables method=network"
    )
    api_token: SecretStr | None = Field(
        default=None, description="bearer token; unset = no authentication"
    )
    threads: int = Field(default_factory=available_cores, ge=1, description="ONNX Runtime intra-op")
    workers: int = Field(default=2, ge=1, description="requests computed at the same time")
    queue_size: int = Field(
        default=2, ge=1, description="requests admitted (running + waiting); keep it near workers"
    )
    retry_after_s: float = Field(default=1.0, gt=0, description="Retry-After sent with 429")
    max_body_bytes: int = Field(default=64 * MIB, ge=1024)
    max_pixels: int = Field(default=2048 * 2048, ge=1, description="decoded width × height limit")
    max_contacts: int = Field(default=20_000, ge=3)
    grpc_max_message_bytes: int = Field(default=64 * MIB, ge=1024)
    body_timeout_s: float = Field(
        default=30.0, gt=0, description="max wait for the next body chunk"
    )
    body_deadline_s: float = Field(
        default=120.0, gt=0, description="the whole body must arrive within this (else 408)"
    )
    send_timeout_s: float = Field(
        default=60.0,
        gt=0,
        description="a client must read its answer: once the server's send buffers are full, "
        "it has this long to take them (else the connection is reset and the answer dropped)",
    )
    header_timeout_s: float = Field(
        default=10.0,
        gt=0,
        description="request line + headers must arrive within this of a connection opening "
        "or of the previous response (else the connection is closed)",
    )
    keep_alive_s: int = Field(
        default=5, ge=1, description="an idle keep-alive connection is closed after this"
    )
    max_connections: int = Field(
        default=1000,
        ge=1,
        description="open REST connections; one more closes the longest-idle one, "
        "or is answered 503 when all have a request in progress",
    )
    grpc_max_connections: int = Field(
        default=1000,
        ge=1,
        description="open gRPC connections; one more is closed at once (the client sees "
        "UNAVAILABLE and retries)",
    )
    shutdown_grace_s: float = Field(
        default=20.0,
        ge=0,
        description="SIGTERM: time to finish in-flight requests, then exit; keep it below "
        "the orchestrator's kill timeout (k8s terminationGracePeriodSeconds)",
    )
    allowed_hosts: str = Field(
        default="127.0.0.1,localhost,::1",
        description="Host header names REST accepts (any port), comma-separated, plus the "
        "bind address; '*' = any. /healthz, /readyz, /metrics accept any Host",
    )
    allowed_origins: str = Field(
        default="",
        description="browser origins (scheme://host[:port]) allowed to call the API "
        "cross-site, comma-separated, with CORS; '*' = any. Empty = same-origin only",
    )
    docs: bool = Field(
        default=False, description="serve /docs and /redoc (their scripts load from a CDN)"
    )
    capture_dir: Path | None = Field(
        default=None, description="write each request as a training sample"
    )
    tta: str = Field(
        default="model",
        json_schema_extra={"enum": list(TTA_CHOICES)},
        description="test-time flip ensemble: 'model' = the model's own (metadata tta); "
        f"{'/'.join(symmetry.MODES)} = {_PASSES} passes per request",
    )
    log_level: Literal["debug", "info", "warning", "error"] = "info"

    @field_validator("tta")
    @classmethod
    def _known_tta(cls, value: str) -> str:
        """One of TTA_CHOICES, exactly as written (CELLDEPTH_TTA=D4 is refused)."""
        if value not in TTA_CHOICES:
            raise ValueError(f"must be one of {', '.join(TTA_CHOICES)}")
        return value

    def token(self) -> str | None:
        """The bearer token in clear, or None when authentication is off."""
        if self.api_token is None or not self.api_token.get_secret_value():
            return None
        return self.api_token.get_secret_value()


def settings_table() -> list[tuple[str, str, str]]:
    """(env var, default, description) for every setting, for README and ``--help``."""
    rows = []
    for name, info in Settings.model_fields.items():
        default = SHOWN_DEFAULTS.get(name, repr(info.default))
        rows.append((f"CELLDEPTH_{name.upper()}", default, info.description or ""))
    return rows
