"""Contract tests against a live celldepth server (REST + gRPC).

The server is either the one at ``CELLDEPTH_BASE_URL`` (gRPC at ``CELLDEPTH_GRPC_TARGET``; used by
``make test-container``), or ``celldepth serve`` started here as a real subprocess on free
loopback ports, configured through the same ``CELLDEPTH_*`` variables a user would set.

The tests read the server's relevant settings from the same variables the server reads
(``CELLDEPTH_API_TOKEN``, ``CELLDEPTH_MAX_BODY_BYTES``, ``CELLDEPTH_QUEUE_SIZE``,
``CELLDEPTH_BODY_TIMEOUT_S``), so a caller
that starts the server with them passes them to pytest too.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import httpx
import numpy as np
import pytest

from tests.contract import payloads as P
from tests.support.server import Launch, fail_unready, wait_ready

MIB = 1024 * 1024
# What a subprocess server gets: small limits so that 413 and 429 are cheap to provoke.
SUBPROCESS_SETTINGS = {
    "CELLDEPTH_MAX_BODY_BYTES": str(4 * MIB),
    "CELLDEPTH_QUEUE_SIZE": "2",
    "CELLDEPTH_WORKERS": "1",
    "CELLDEPTH_THREADS": "1",
    "CELLDEPTH_BODY_TIMEOUT_S": "1",
}


@dataclass(frozen=True)
class Server:
    """Where the server under test listens and what the tests may assume about it.

    Attributes:
        base_url: REST root, e.g. ``http://127.0.0.1:18080`` (no trailing slash).
        grpc_target: ``host:port`` of the gRPC server.
        token: bearer token the server requires, or None when authentication is off.
        max_body_bytes: the server's request body limit (``CELLDEPTH_MAX_BODY_BYTES``).
        queue_size: admitted requests (running + waiting), if known (``CELLDEPTH_QUEUE_SIZE``).
        body_timeout_s: the server's wait for the next body chunk (``CELLDEPTH_BODY_TIMEOUT_S``).
    """

    base_url: str
    grpc_target: str
    token: str | None
    max_body_bytes: int
    queue_size: int | None
    body_timeout_s: float

    @property
    def auth_headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"} if self.token else {}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark ``contract`` every test of this folder that talks to the server (``server`` fixture)."""
    here = Path(__file__).parent
    for item in items:
        if here in item.path.parents and "server" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.contract)


def _env_int(name: str, default: int | None) -> int | None:
    value = os.environ.get(name)
    return int(value) if value else default


@pytest.fixture(scope="session")
def server() -> Iterator[Server]:
    """The server under test (external, or a ``celldepth serve`` subprocess we own)."""
    base_url = os.environ.get("CELLDEPTH_BASE_URL", "").rstrip("/")
    if not base_url:
        with subprocess_server() as started:
            yield started
        return
    host = urlsplit(base_url).hostname or "127.0.0.1"
    target = os.environ.get("CELLDEPTH_GRPC_TARGET") or f"{host}:50051"
    if not wait_ready(base_url):
        fail_unready(base_url)
    yield Server(
        base_url,
        target,
        os.environ.get("CELLDEPTH_API_TOKEN") or None,
        _env_int("CELLDEPTH_MAX_BODY_BYTES", 64 * MIB) or 64 * MIB,
        _env_int("CELLDEPTH_QUEUE_SIZE", None),
        float(os.environ.get("CELLDEPTH_BODY_TIMEOUT_S") or 30.0),
    )


@contextmanager
def subprocess_server(
    overrides: dict[str, str] | None = None, authenticated: bool = True
) -> Iterator[Server]:
    """A ``celldepth serve`` subprocess with SUBPROCESS_SETTINGS (and ``overrides``): the
    bundled model unless ``overrides`` names another ``CELLDEPTH_MODEL``; a fresh bearer token,
    or none (``authenticated`` False: no ``CELLDEPTH_API_TOKEN``, not even an inherited one)."""
    token = secrets.token_urlsafe(16) if authenticated else None
    launch = Launch(
        {**SUBPROCESS_SETTINGS, "OMP_NUM_THREADS": "1", **(overrides or {})},
        token=token,
        # the contract is the product's: the bundled model
        drop=("CELLDEPTH_CAPTURE_DIR", "CELLDEPTH_MODEL", "CELLDEPTH_API_TOKEN"),
    )
    with launch.serving("celldepth-contract-") as served:
        yield Server(
            served.base_url,
            served.grpc_target,
            token,
            int(SUBPROCESS_SETTINGS["CELLDEPTH_MAX_BODY_BYTES"]),
            int(SUBPROCESS_SETTINGS["CELLDEPTH_QUEUE_SIZE"]),
            float(SUBPROCESS_SETTINGS["CELLDEPTH_BODY_TIMEOUT_S"]),
        )


@pytest.fixture(scope="session")
def base_url(server: Server) -> str:
    """REST root of the server under test, e.g. ``http://127.0.0.1:18080``."""
    return server.base_url


@pytest.fixture(scope="session")
def client(server: Server) -> Iterator[httpx.Client]:
    """HTTP client that authenticates (when the server wants a token)."""
    with httpx.Client(base_url=server.base_url, headers=server.auth_headers, timeout=60.0) as c:
        yield c


@pytest.fixture(scope="session")
def anon_client(server: Server) -> Iterator[httpx.Client]:
    """HTTP client without credentials."""
    with httpx.Client(base_url=server.base_url, timeout=60.0) as c:
        yield c


# Shared by the error-path modules (test_errors, test_errors_422); a module may override them.
@pytest.fixture(scope="module")
def rng() -> np.random.Generator:
    return np.random.default_rng(7)


@pytest.fixture(scope="module")
def image(rng: np.random.Generator) -> bytes:
    return P.png_bytes(rng)


@pytest.fixture(scope="module")
def good_contacts(rng: np.random.Generator) -> list[dict[str, Any]]:
    return P.plane_contacts(rng)


@pytest.fixture(scope="module")
def scene(rng: np.random.Generator) -> tuple[bytes, list[dict[str, Any]]]:
    """(PNG bytes, contacts on the reference plane) of payloads.SHAPE, from the module's rng."""
    return P.png_bytes(rng), P.plane_contacts(rng)
