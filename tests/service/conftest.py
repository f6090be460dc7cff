"""Fixtures of the service tests: tiny images, contacts, a tiny ONNX model, engines, apps, an
in-process gRPC server and a live in-process server (uvicorn + gRPC on free loopback ports).
ORT threads = 1 everywhere."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import cv2
import grpc
import numpy as np
import pytest
import uvicorn
from fastapi.testclient import TestClient
from grpc_health.v1 import health_pb2_grpc

from celldepth.api.grpc.build import load
from celldepth.api.grpc.server import GrpcServer, create_server
from celldepth.api.rest.app import create_app
from celldepth.engine import Engine
from celldepth.settings import Settings
from tests.core.scenes import make_scene

pb2, pb2_grpc = load()
T = TypeVar("T")
H, W = 48, 64
CONTACTS: list[dict[str, Any]] = [
    {"x": 3.0, "y": 4.0, "height_um": 0.0, "kind": "substrate"},
    {"x": 60.0, "y": 5.0, "height_um": 2.0},
    {"x": 30.0, "y": 40.0, "height_um": 4.0, "kind": "cell"},
    {"x": 10.0, "y": 30.0, "height_um": 1.0},
]


def make_image(h: int = H, w: int = W, seed: int = 0) -> np.ndarray:
    """Random uint8 grey image (h, w)."""
    return (np.random.default_rng(seed).random((h, w)) * 255).astype(np.uint8)


def cell_scene() -> tuple[np.ndarray, list[dict[str, Any]]]:
    """A 240×320 uint8 image of four textured cells 48–72 px across (tests.core.scenes) and
    contacts on a 24 px grid, each the true height (µm) under it."""
    scene = make_scene((240, 320), n_cells=4, seed=3, radius=(24, 36), gap=20)
    grid = [(x, y) for y in range(8, 240, 24) for x in range(8, 320, 24)]
    items = [{"x": x, "y": y, "height_um": float(scene.height[y, x])} for x, y in grid]
    return scene.image, items


def png(image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", image)
    assert ok
    return buf.tobytes()


def contacts_json(items: list[dict[str, Any]] | None = None) -> bytes:
    return json.dumps(CONTACTS if items is None else items).encode()


def write_tiny_model(
    path: Path,
    pixel_size_um: float = 0.293,
    drop_input: str | None = None,
    transpose: bool = False,
    extra_meta: dict[str, Any] | None = None,
) -> Path:
    """ONNX graph with the bundled model's interface: depth = relu(fill + weight·(sparse − fill)).

    Inputs image/sparse/weight/fill float32 (1, 1, H, W), output depth; metadata as the exporter's
    (plus ``extra_meta``). ``transpose=True`` makes a broken model whose output is (1, 1, W, H).
    """
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    names = [n for n in ("image", "sparse", "weight", "fill") if n != drop_input]
    inputs = [helper.make_tensor_value_info(n, TensorProto.FLOAT, [1, 1, "H", "W"]) for n in names]
    output = helper.make_tensor_value_info("depth", TensorProto.FLOAT, [1, 1, "H", "W"])
    src = "fill" if "fill" in names else names[0]
    nodes = [
        helper.make_node("Sub", ["sparse", src], ["diff"]),
        helper.make_node("Mul", ["weight", "diff"], ["delta"]),
        helper.make_node("Add", [src, "delta"], ["sum"]),
        helper.make_node("Relu", ["sum"], ["relu"]),
        helper.make_node("Transpose", ["relu"], ["depth"], perm=[0, 1, 3, 2])
        if transpose
        else helper.make_node("Identity", ["relu"], ["depth"]),
    ]
    graph = helper.make_graph(nodes, "tiny", inputs, [output])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    meta = {
        "name": "tiny-test",
        "version": "0.0.1",
        "pixel_size_um": pixel_size_um,
        "tip_diameter_um": 0.5,
        "pad_multiple": 32,
        "metrics": {"mae": 0.1},
        **(extra_meta or {}),
    }
    for key, value in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, json.dumps(value)
    onnx.save(model, str(path))
    return path


@pytest.fixture(scope="session")
def tiny_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_tiny_model(tmp_path_factory.mktemp("model") / "tiny.onnx")


def make_settings(**overrides: Any) -> Settings:
    base: dict[str, Any] = {
        "model": Path("/nonexistent/celldepth.onnx"),
        "threads": 1,
        "workers": 1,
        "queue_size": 4,
        "http_port": 0,
        "grpc_port": 0,
    }
    base.update(overrides)
    return Settings(**base)


def make_engine(**overrides: Any) -> Engine:
    engine = Engine(make_settings(**overrides))
    engine.load()
    engine.warm_up()
    return engine


@contextmanager
def closing_factory(
    make: Callable[..., T], close: Callable[[T], object]
) -> Iterator[Callable[..., T]]:
    """A factory ``(**overrides) -> make(**overrides)``; everything it made is closed at exit."""
    made: list[T] = []

    def factory(**overrides: Any) -> T:
        made.append(make(**overrides))
        return made[-1]

    try:
        yield factory
    finally:
        for item in made:
            close(item)


@pytest.fixture
def engine_factory() -> Iterator[Callable[..., Engine]]:
    with closing_factory(make_engine, lambda engine: engine.shutdown(5.0)) as factory:
        yield factory


@pytest.fixture
def rest(engine_factory: Callable[..., Engine]) -> Callable[..., TestClient]:
    """rest(**settings) -> TestClient over a fresh warm engine."""

    def factory(**overrides: Any) -> TestClient:
        engine = engine_factory(**overrides)
        return TestClient(create_app(engine, engine.settings), raise_server_exceptions=False)

    return factory


class Running:
    """An engine (``make_settings(**overrides)``) behind an in-process gRPC server on a free
    loopback port, with a channel, the DepthCompletion stub and the health stub.
    ``warm=False``: not warmed up, so health says NOT_SERVING until :meth:`warm`."""

    def __init__(self, warm: bool = True, **overrides: Any) -> None:
        self.engine = Engine(make_settings(**overrides))
        self.engine.load()
        self.server: GrpcServer
        self.server, port = create_server(self.engine, self.engine.settings)
        self.server.start()
        if warm:
            self.warm()
        self.target = f"127.0.0.1:{port}"
        self.channel = grpc.insecure_channel(self.target)
        self.stub = pb2_grpc.DepthCompletionStub(self.channel)
        self.health = health_pb2_grpc.HealthStub(self.channel)

    def warm(self) -> None:
        self.engine.warm_up()
        self.server.set_serving()

    def close(self) -> None:
        self.channel.close()
        self.server.stop(0)
        self.engine.shutdown(5)


@pytest.fixture
def running() -> Iterator[Callable[..., Running]]:
    """running(warm=True, **settings) -> a :class:`Running` gRPC server, closed at the end."""
    with closing_factory(Running, Running.close) as factory:
        yield factory


def complete_request(**kw: Any) -> Any:
    """A gRPC CompleteRequest of ``make_image()`` and CONTACTS, with fields ``kw``."""
    contacts = [pb2.Contact(x=c["x"], y=c["y"], height_um=c["height_um"]) for c in CONTACTS]
    return pb2.CompleteRequest(image=png(make_image()), contacts=contacts, **kw)


@dataclass
class Live:
    engine: Engine
    http_url: str
    grpc_target: str


class LiveServer:
    """uvicorn (thread) + gRPC over one engine on free loopback ports; the real transports."""

    def __init__(self, **overrides: Any) -> None:
        from celldepth.serve import _Server

        self.engine = make_engine(**overrides)
        self.grpc, grpc_port = create_server(self.engine, self.engine.settings)
        config = uvicorn.Config(
            create_app(self.engine, self.engine.settings),
            host="127.0.0.1",
            port=0,
            log_config=None,
            access_log=False,
            lifespan="off",
        )
        self.http = _Server(config)
        self.thread = threading.Thread(target=self.http.run, daemon=True)
        self.grpc.start()
        self.grpc.set_serving()
        self.thread.start()
        deadline = time.monotonic() + 20
        while not self.http.started:
            assert time.monotonic() < deadline, "uvicorn did not start"
            time.sleep(0.02)
        port = self.http.servers[0].sockets[0].getsockname()[1]
        self.live = Live(self.engine, f"http://127.0.0.1:{port}", f"127.0.0.1:{grpc_port}")

    def close(self) -> None:
        self.http.should_exit = True
        self.thread.join(10)
        self.grpc.stop(1).wait(5)
        self.engine.shutdown(5.0)


@pytest.fixture
def live_factory() -> Iterator[Callable[..., Live]]:
    """live_factory(**settings) -> the :class:`Live` of a fresh LiveServer, closed at the end."""
    with closing_factory(LiveServer, LiveServer.close) as factory:
        yield lambda **overrides: factory(**overrides).live
