"""One real ``celldepth serve`` (bundled model) on free loopback ports for the hostile-input
suite, with small limits so that every limit is cheap to reach; its PID lets the suite read the
process's peak memory (VmHWM) at the end."""

from __future__ import annotations

import secrets
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import grpc
import httpx
import pytest

from celldepth.api.grpc.build import load
from tests.support.server import Launch

MIB = 1024 * 1024
SETTINGS = {
    "CELLDEPTH_MAX_BODY_BYTES": str(8 * MIB),
    "CELLDEPTH_GRPC_MAX_MESSAGE_BYTES": str(24 * MIB),  # a 2048² float32 answer is 16 MiB
    "CELLDEPTH_MAX_PIXELS": str(2048 * 2048),
    "CELLDEPTH_QUEUE_SIZE": "2",
    "CELLDEPTH_WORKERS": "1",
    "CELLDEPTH_THREADS": "2",
    "CELLDEPTH_BODY_TIMEOUT_S": "5",
    "OMP_NUM_THREADS": "1",
}
LAST = "hostile_last"  # tests with this fixture run after every other test of the folder


@dataclass(frozen=True)
class Hostile:
    """The server under attack: REST root, gRPC target, bearer token, process id."""

    base_url: str
    grpc_target: str
    token: str
    pid: int
    max_body_bytes: int

    @property
    def auth(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Run the survival checks (fixture ``hostile_last``) after all cases of this folder."""
    here = Path(__file__).parent
    last = [i for i in items if here in i.path.parents and LAST in getattr(i, "fixturenames", ())]
    items[:] = [i for i in items if i not in last] + last


@pytest.fixture(scope="session")
def hostile() -> Iterator[Hostile]:
    token = secrets.token_urlsafe(16)
    # the bundled model, with its own test-time ensemble
    drop = ("CELLDEPTH_CAPTURE_DIR", "CELLDEPTH_MODEL", "CELLDEPTH_TTA")
    launch = Launch(SETTINGS, token=token, drop=drop)
    with launch.serving("celldepth-hostile-", stop_timeout_s=30.0) as served:
        yield Hostile(served.base_url, served.grpc_target, token, served.proc.pid, 8 * MIB)


@pytest.fixture(scope="session")
def rest(hostile: Hostile) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=hostile.base_url, headers=hostile.auth, timeout=120.0) as c:
        yield c


@pytest.fixture(scope="session")
def anon(hostile: Hostile) -> Iterator[httpx.Client]:
    """A client without the bearer token."""
    with httpx.Client(base_url=hostile.base_url, timeout=120.0) as c:
        yield c


@pytest.fixture(scope="session")
def channel(hostile: Hostile) -> Iterator[grpc.Channel]:
    options = [
        ("grpc.max_send_message_length", 32 * MIB),
        ("grpc.max_receive_message_length", 32 * MIB),
    ]
    with grpc.insecure_channel(hostile.grpc_target, options=options) as ch:
        yield ch


@pytest.fixture(scope="session")
def stub(channel: grpc.Channel) -> object:
    _, pb2_grpc = load()
    return pb2_grpc.DepthCompletionStub(channel)


@pytest.fixture(scope="session")
def hostile_last() -> None:
    """Marker fixture: the test runs after the rest of tests/hostile (see collection hook)."""
