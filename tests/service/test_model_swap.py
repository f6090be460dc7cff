"""Live model swap (POST /v1/admin/model, Engine.swap_model): both transports switch at once,
requests finish on the model they were admitted with, readiness holds, broken files leave the
old model serving, one swap at a time, token required.

The two models are constant maps (depth = VALUE everywhere), so every answer's depth says
which model computed it and can be checked against the version the answer names.
"""

from __future__ import annotations

import base64
import json
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import grpc
import httpx
import numpy as np
import pytest

from celldepth.api.grpc.build import load
from celldepth.client import DepthClient
from celldepth.client.exceptions import Unauthorized
from celldepth.engine import CompleteRequest
from celldepth.served import ServedModel
from tests.service.conftest import (
    CONTACTS,
    Live,
    contacts_json,
    make_engine,
    make_image,
    png,
    write_tiny_model,
)

pb2, pb2_grpc = load()
TOKEN = "s3cret"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
VALUE = {"1.0.0": 1.0, "2.0.0": 2.0}  # version -> the constant map its model answers


def write_const_model(path: Path, version: str) -> Path:
    """ONNX model with the celldepth interface whose depth is VALUE[version] everywhere."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    names = ("image", "sparse", "weight", "fill")
    inputs = [helper.make_tensor_value_info(n, TensorProto.FLOAT, [1, 1, "H", "W"]) for n in names]
    output = helper.make_tensor_value_info("depth", TensorProto.FLOAT, [1, 1, "H", "W"])
    consts = [
        helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0]),
        helper.make_tensor("value", TensorProto.FLOAT, [], [VALUE[version]]),
    ]
    nodes = [
        helper.make_node("Mul", ["fill", "zero"], ["zeros"]),
        helper.make_node("Add", ["zeros", "value"], ["depth"]),
    ]
    graph = helper.make_graph(nodes, "const", inputs, [output], initializer=consts)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    for key, value in {"name": "const-test", "version": version, "pad_multiple": 32}.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, json.dumps(value)
    onnx.save(model, str(path))
    return path


@pytest.fixture
def models(tmp_path: Path) -> dict[str, Path]:
    return {v: write_const_model(tmp_path / f"const-{v}.onnx", v) for v in VALUE}


def request() -> CompleteRequest:
    return CompleteRequest(png(make_image()), contacts_json())


def test_request_admitted_before_a_swap_finishes_on_the_old_model(
    models: dict[str, Path],
) -> None:
    engine = make_engine(model=models["1.0.0"], workers=1)
    entered, release = threading.Event(), threading.Event()

    def held(req: CompleteRequest, model: ServedModel) -> Any:
        entered.set()
        assert release.wait(20)
        return engine.complete(req, model)

    try:
        before = engine.submit(held, request())
        assert entered.wait(20)
        old, new, _ = engine.swap_model(models["2.0.0"])
        assert engine.ready
        after = engine.submit(engine.complete, request())  # admitted after the swap
        release.set()
        first, second = before.result(20), after.result(20)
    finally:
        release.set()
        engine.shutdown(5)
    assert (old.version, new.version, engine.model.ref()["version"]) == ("1.0.0", "2.0.0", "2.0.0")
    assert first.model["version"] == "1.0.0" and np.all(first.depth == 1.0)
    assert second.model["version"] == "2.0.0" and np.all(second.depth == 2.0)


def _rest_load(live: Live, n: int, out: list[tuple[str, str, float]]) -> None:
    """n REST completions; (header version, body version, depth value) of each."""
    with DepthClient(live.http_url, token=TOKEN, retries=0) as client:
        for _ in range(n):
            r = client.complete(make_image(), CONTACTS)
            assert np.ptp(r.depth) == 0.0
            out.append((r.model["version"], r.model["version"], float(r.depth[0, 0])))  # no header
    headers = {**AUTH, "Accept": "application/json"}
    files = {"image": ("i.png", png(make_image())), "contacts": ("c.json", contacts_json())}
    with httpx.Client(base_url=live.http_url, headers=headers, timeout=30) as raw:
        for _ in range(n):
            resp = raw.post("/v1/complete", files=files)
            assert resp.status_code == 200, resp.text
            body = resp.json()
            depth = np.frombuffer(base64.b64decode(body["depth_b64"]), "<f4")
            out.append((resp.headers["x-model-version"], body["model"]["version"], depth[0]))


def _grpc_load(live: Live, n: int, out: list[tuple[str, str, float]]) -> None:
    """n gRPC completions; (initial-metadata version, body version, depth value) of each."""
    contacts = [pb2.Contact(x=c["x"], y=c["y"], height_um=c["height_um"]) for c in CONTACTS]
    req = pb2.CompleteRequest(image=png(make_image()), contacts=contacts)
    with grpc.insecure_channel(live.grpc_target) as channel:
        stub = pb2_grpc.DepthCompletionStub(channel)
        for _ in range(n):
            answer, call = stub.Complete.with_call(
                req, timeout=30, metadata=(("authorization", f"Bearer {TOKEN}"),)
            )
            depth = np.frombuffer(answer.depth, "<f4")
            meta = dict(call.initial_metadata())
            out.append((meta["x-model-version"], answer.model.version, float(depth[0])))


def _poll(live: Live, stop: threading.Event, out: list[tuple[int, str, str]]) -> None:
    """Until stop (at most 5000 polls): (/readyz status, /v1/model header, body version)."""
    with httpx.Client(base_url=live.http_url, headers=AUTH, timeout=30) as client:
        for _ in range(5000):
            if stop.is_set():
                return
            ready = client.get("/readyz").status_code
            card = client.get("/v1/model")
            out.append((ready, card.headers["x-model-version"], card.json()["version"]))


def test_swaps_under_load_lose_no_request(
    live_factory: Callable[..., Live], models: dict[str, Path]
) -> None:
    """4 clients × 30 requests (REST and gRPC) while the model is swapped back and forth:
    every request succeeds, names one of the two models, its header/metadata and body agree
    with each other and with the map it got; readiness never drops."""
    live = live_factory(model=models["1.0.0"], api_token=TOKEN, workers=2, queue_size=16)
    answers: list[tuple[str, str, float]] = []
    polls: list[tuple[int, str, str]] = []
    errors: list[BaseException] = []

    def guarded(fn: Callable[..., None], *args: Any) -> Callable[[], None]:
        def run() -> None:
            try:
                fn(*args)
            except BaseException as exc:  # reported below: a failed request fails the test
                errors.append(exc)

        return run

    stop = threading.Event()
    poller = threading.Thread(target=guarded(_poll, live, stop, polls))
    workers = [threading.Thread(target=guarded(_rest_load, live, 15, answers)) for _ in range(2)]
    workers += [threading.Thread(target=guarded(_grpc_load, live, 30, answers)) for _ in range(2)]
    poller.start()
    for t in workers:
        t.start()
    swaps = 0
    with DepthClient(live.http_url, token=TOKEN, retries=0) as admin:
        while any(t.is_alive() for t in workers) and swaps < 500:
            swapped = admin.swap_model(str(models["2.0.0" if swaps % 2 == 0 else "1.0.0"]))
            assert swapped["previous"]["version"] != swapped["model"]["version"]
            swaps += 1
    for t in workers:
        t.join(60)
    stop.set()
    poller.join(60)
    assert not errors, errors[:3]
    assert len(answers) == 4 * 30 and swaps >= 3
    assert all(head == body and VALUE[body] == value for head, body, value in answers)
    assert {body for _, body, _ in answers} == set(VALUE)  # the load saw both models
    assert polls and all(ready == 200 and head == body for ready, head, body in polls)
    text = httpx.get(live.http_url + "/metrics").text
    assert f'celldepth_model_swaps_total{{result="ok"}} {float(swaps)}' in text


@pytest.mark.parametrize(
    ("kind", "reason"),
    [
        ("garbage", "cannot load ONNX model"),
        ("wrong-inputs", "lack ['fill']"),
        ("wrong-output-shape", "warm-up"),
        ("missing", "no such file"),
    ],
)
def test_a_broken_model_leaves_the_old_one_serving(
    live_factory: Callable[..., Live],
    models: dict[str, Path],
    tmp_path: Path,
    kind: str,
    reason: str,
) -> None:
    live = live_factory(model=models["1.0.0"], api_token=TOKEN)
    bad = tmp_path / f"{kind}.onnx"
    if kind == "garbage":
        bad.write_bytes(b"\x00not an onnx file" * 64)
    elif kind == "wrong-inputs":
        write_tiny_model(bad, drop_input="fill")
    elif kind == "wrong-output-shape":
        write_tiny_model(bad, transpose=True)
    with httpx.Client(base_url=live.http_url, headers=AUTH, timeout=30) as client:
        resp = client.post("/v1/admin/model", json={"path": str(bad)})
        assert resp.status_code == 422, resp.text
        assert resp.headers["content-type"] == "application/problem+json"
        problem = resp.json()
        assert [e["field"] for e in problem["errors"]] == ["path"]
        assert reason in problem["errors"][0]["reason"] and "still serving" in problem["detail"]
        assert client.get("/v1/model").json()["version"] == "1.0.0"
        assert client.get("/readyz").status_code == 200
        metrics = client.get("/metrics").text
    assert 'celldepth_model_swaps_total{result="failed"} 1.0' in metrics
    assert 'version="1.0.0"' in metrics.split("celldepth_model_info{", 1)[1].split("}", 1)[0]
    with DepthClient(live.grpc_target, transport="grpc", token=TOKEN) as client:
        assert client.complete(make_image(), CONTACTS).model["version"] == "1.0.0"


def test_a_swap_changes_rest_grpc_and_metrics_together(
    live_factory: Callable[..., Live], models: dict[str, Path]
) -> None:
    live = live_factory(model=models["1.0.0"], api_token=TOKEN)
    with DepthClient(live.http_url, token=TOKEN) as rest:
        answer = rest.swap_model(str(models["2.0.0"]))
        assert answer["model"]["version"] == "2.0.0" and answer["previous"]["version"] == "1.0.0"
        assert answer["model"]["sha256"] != answer["previous"]["sha256"]
        assert rest.model()["version"] == "2.0.0"
    with DepthClient(live.grpc_target, transport="grpc", token=TOKEN) as remote:
        card = remote.model()
        assert (card["version"], card["name"]) == ("2.0.0", "const-test")
        with pytest.raises(ValueError, match="REST"):
            remote.swap_model(str(models["1.0.0"]))
    text = httpx.get(live.http_url + "/metrics").text
    sha = answer["model"]["sha256"]
    assert f'celldepth_model_info{{name="const-test",sha256="{sha}",version="2.0.0"}} 1.0' in text


def test_admin_needs_the_token(live_factory: Callable[..., Live], models: dict[str, Path]) -> None:
    body = {"path": str(models["2.0.0"])}
    open_server = live_factory(model=models["1.0.0"])  # no token: the admin route is off
    resp = httpx.post(open_server.http_url + "/v1/admin/model", json=body)
    assert resp.status_code == 403 and resp.json()["detail"] == "admin needs CELLDEPTH_API_TOKEN"
    assert [e["field"] for e in resp.json()["errors"]] == ["Authorization"]
    locked = live_factory(model=models["1.0.0"], api_token=TOKEN)
    for headers in ({}, {"Authorization": "Bearer wrong"}):
        resp = httpx.post(locked.http_url + "/v1/admin/model", json=body, headers=headers)
        assert resp.status_code == 401, resp.text
    with DepthClient(locked.http_url) as anonymous, pytest.raises(Unauthorized):
        anonymous.swap_model(str(models["2.0.0"]))
    for live in (open_server, locked):
        assert httpx.get(live.http_url + "/v1/model", headers=AUTH).json()["version"] == "1.0.0"


def test_one_swap_at_a_time(live_factory: Callable[..., Live], models: dict[str, Path]) -> None:
    """While a swap (here: the warm-up, which holds the same lock) runs, POST answers 409."""
    live = live_factory(model=models["1.0.0"], api_token=TOKEN)
    entered, release = threading.Event(), threading.Event()

    def slow_check(_model: Any) -> None:
        entered.set()
        assert release.wait(20)

    holder = threading.Thread(target=live.engine.serving.warm, args=(slow_check,))
    holder.start()
    try:
        assert entered.wait(20)
        resp = httpx.post(
            live.http_url + "/v1/admin/model", json={"path": str(models["2.0.0"])}, headers=AUTH
        )
    finally:
        release.set()
        holder.join(20)
    assert resp.status_code == 409 and resp.json()["type"].endswith("swap-in-progress")
    resp = httpx.post(
        live.http_url + "/v1/admin/model", json={"path": str(models["2.0.0"])}, headers=AUTH
    )
    assert resp.status_code == 200 and resp.headers["x-model-version"] == "2.0.0"


def test_bad_request_body_names_path(
    live_factory: Callable[..., Live], models: dict[str, Path]
) -> None:
    live = live_factory(model=models["1.0.0"], api_token=TOKEN)
    for body in ({}, {"path": ""}, {"path": 3}):
        resp = httpx.post(live.http_url + "/v1/admin/model", json=body, headers=AUTH)
        assert resp.status_code == 422 and resp.json()["errors"][0]["field"] == "path", resp.text
    resp = httpx.post(live.http_url + "/v1/admin/model", content=b"path=x", headers=AUTH)
    assert resp.status_code == 400 and resp.json()["errors"][0]["field"] == "body", resp.text
    extra = {"path": str(models["2.0.0"]), "force": True}
    resp = httpx.post(live.http_url + "/v1/admin/model", json=extra, headers=AUTH)
    assert resp.status_code == 422 and resp.json()["errors"][0]["field"] == "force", resp.text
    assert live.engine.model.ref()["version"] == "1.0.0"
