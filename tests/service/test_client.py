"""Client SDK over both transports against a live in-process server; retries; CLI; imports."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import tifffile

from service.client import (
    DepthClient,
    InvalidInput,
    NotReady,
    Overloaded,
    Unauthorized,
)
from service.client.cli_complete import add_arguments as complete_args
from service.client.cli_complete import run as complete_run
from service.client.exceptions import TransportError
from tests.service.conftest import CONTACTS, Live, make_image, png

Factory = Callable[..., Live]


def clients(live: Live, **kw: object) -> list[DepthClient]:
    return [
        DepthClient(live.http_url, transport="rest", **kw),  # type: ignore[arg-type]
        DepthClient(live.grpc_target, transport="grpc", **kw),  # type: ignore[arg-type]
    ]


def test_both_transports_give_the_same_depth(live_factory: Factory) -> None:
    live = live_factory()
    image = make_image()
    arr = np.array([[c["x"], c["y"], c["height_um"]] for c in CONTACTS])
    results = []
    for client in clients(live):
        with client:
            client.wait_until_ready(10)
            results.append(client.complete(image, arr, method="delaunay"))
            tuples = [(c["x"], c["y"], c["height_um"]) for c in CONTACTS]
            again = client.complete(png(image), tuples, pixel_size_um=0.293, method="delaunay")
            np.testing.assert_array_equal(again.depth, results[-1].depth)
            assert client.model()["methods"] == ["delaunay", "nearest", "bilinear", "ellipse"]
            targets = client.plan(make_image(96, 128), count=8, strategy="uniform")
            assert 0 < len(targets) <= 8
    rest, grpc_ = results
    assert rest.depth.dtype == np.float32 and rest.depth.shape == image.shape
    np.testing.assert_array_equal(rest.depth, grpc_.depth)
    assert rest.contacts_used == grpc_.contacts_used == 4 and rest.request_id


def test_typed_errors_carry_the_field_violations(live_factory: Factory) -> None:
    live = live_factory(api_token="tok")
    bad = [*CONTACTS[:3], {"x": 5, "y": 4, "height_um": 1e6}]
    for client in clients(live, token="tok", retries=0):
        with pytest.raises(InvalidInput) as info:
            client.complete(make_image(), [CONTACTS[0]], method="delaunay")
        assert info.value.errors[0].field == "contacts"
        with pytest.raises(InvalidInput) as info:
            client.complete(make_image(), bad, method="delaunay")
        assert (info.value.errors[0].field, info.value.errors[0].index) == ("contacts.height_um", 3)
        with pytest.raises(NotReady):
            client.complete(make_image(), CONTACTS)  # no network model bundled here
        client.close()
    for client in clients(live, token="wrong", retries=0):
        with client, pytest.raises(Unauthorized):
            client.model()


class FlakyTransport:
    def __init__(self, failures: list[Exception]) -> None:
        self.failures = failures
        self.calls = 0

    def model(self) -> dict[str, str]:
        self.calls += 1
        if self.failures:
            raise self.failures.pop(0)
        return {"name": "ok"}


def test_retries_honour_retry_after_then_give_up() -> None:
    waits: list[float] = []
    client = DepthClient("http://127.0.0.1:9", retries=3, backoff_s=0.1, sleep=waits.append)
    flaky = FlakyTransport(
        [Overloaded("busy", 429, retry_after_s=2.0), NotReady("warming", 503, retry_after_s=0.1)]
    )
    client._transport = flaky
    assert client.model() == {"name": "ok"}
    assert waits == [2.0, 0.2] and flaky.calls == 3
    client._transport = FlakyTransport([NotReady("no network model", 503)])
    with pytest.raises(NotReady):
        client.model()  # 503 without Retry-After is permanent
    client._transport = FlakyTransport([TransportError("down")] * 5)
    waits.clear()
    with pytest.raises(TransportError):
        client.model()
    assert waits == [0.1, 0.2, 0.4]
    client._transport = FlakyTransport([InvalidInput("no", 422)])
    with pytest.raises(InvalidInput):
        client.model()  # never retried


def test_cli_complete_writes_a_float32_tiff(live_factory: Factory, tmp_path: Path) -> None:
    import argparse

    live = live_factory()
    image, contacts, out = tmp_path / "a.png", tmp_path / "c.json", tmp_path / "depth.tif"
    image.write_bytes(png(make_image()))
    contacts.write_text(json.dumps(CONTACTS))
    parser = argparse.ArgumentParser()
    complete_args(parser)
    args = parser.parse_args(
        [str(image), str(contacts), "--url", live.http_url, "-o", str(out), "--method", "delaunay"]
    )
    assert complete_run(args) == 0
    depth = tifffile.imread(out)
    assert depth.dtype == np.float32 and depth.shape == (48, 64)
    args.method = "magic"
    assert complete_run(args) == 1


def test_cli_plan_prints_csv(live_factory: Factory, tmp_path: Path) -> None:
    live = live_factory()
    image = tmp_path / "a.png"
    image.write_bytes(png(make_image(96, 128)))
    cmd = [sys.executable, "-m", "service.cli", "plan", str(image), "--count", "5"]
    cmd += ["--strategy", "uniform", "--url", live.http_url]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=True).stdout
    lines = out.strip().splitlines()
    assert lines[0] == "x,y,region" and 1 < len(lines) <= 6


def test_sdk_imports_without_onnxruntime_or_torch() -> None:
    code = (
        "import sys\n"
        "for name in ('onnxruntime', 'torch'):\n"
        "    sys.modules[name] = None  # any import of them would now fail\n"
        "import service.client as c\n"
        "c.DepthClient('http://127.0.0.1:1')\n"
        "c.DepthClient('127.0.0.1:1', transport='grpc')\n"
        "import service.client.cli_complete, service.client.cli_plan\n"
        "server = ('service.engine', 'service.api.rest', 'fastapi')\n"
        "bad = [m for m in sys.modules if m.startswith(server)]\n"
        "assert not bad, bad\n"
        "print('ok')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.stdout.strip() == "ok", done.stderr
