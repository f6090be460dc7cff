"""One real ``celldepth serve`` (bundled model) on free loopback ports for the hostile-input
suite, with small limits so that every limit is cheap to reach; its PID lets the suite read the
process's peak memory (VmHWM) at the end."""

from __future__ import annotations

import os
import secrets
import signal
import subprocess
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import grpc
import httpx
import pytest

from service.api.grpc.build import load
from tests.contract.conftest import _free_port, _serve_command, _wait_ready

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
    http_port, grpc_port = _free_port(), _free_port()
    token = secrets.token_urlsafe(16)
    env = {
        **os.environ,
        **SETTINGS,
        "CELLDEPTH_HTTP_HOST": "127.0.0.1",
        "CELLDEPTH_HTTP_PORT": str(http_port),
        "CELLDEPTH_GRPC_HOST": "127.0.0.1",
        "CELLDEPTH_GRPC_PORT": str(grpc_port),
        "CELLDEPTH_API_TOKEN": token,
    }
    for name in ("CELLDEPTH_CAPTURE_DIR", "CELLDEPTH_MODEL", "CELLDEPTH_TTA"):
        env.pop(name, None)  # the bundled model, with its own test-time ensemble
    base_url = f"http://127.0.0.1:{http_port}"
    with tempfile.TemporaryDirectory(prefix="celldepth-hostile-") as tmp:
        log = Path(tmp) / "server.log"
        with log.open("wb") as out:
            proc = subprocess.Popen(
                _serve_command(), env=env, stdout=out, stderr=subprocess.STDOUT, cwd=tmp
            )
        try:
            _wait_ready(base_url, proc, log)
            yield Hostile(base_url, f"127.0.0.1:{grpc_port}", token, proc.pid, 8 * MIB)
        finally:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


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
