"""Issue 3 §8 through the REST app and gRPC: each bad input is a clear 4xx naming the field,
never a 500, and the server keeps answering."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterator
from typing import Any

import grpc
import pytest
from fastapi.testclient import TestClient
from google.rpc import error_details_pb2
from grpc_status import rpc_status

from service.api.grpc.build import load
from tests.service.badinput import ACCEPTED, CASES, GOOD, GOOD_CONTACTS
from tests.service.conftest import Live

pb2, pb2_grpc = load()
GRPC_CODES = {400: grpc.StatusCode.INVALID_ARGUMENT, 413: grpc.StatusCode.INVALID_ARGUMENT}


@pytest.fixture(scope="module")
def client() -> Iterator[TestClient]:
    from service.api.rest.app import create_app
    from tests.service.conftest import make_engine

    engine = make_engine(max_body_bytes=4 * 1024 * 1024)
    yield TestClient(create_app(engine), raise_server_exceptions=False)
    engine.shutdown(5)


@pytest.fixture(scope="module")
def stub() -> Iterator[Any]:
    from service.api.grpc.server import create_server
    from tests.service.conftest import make_engine

    engine = make_engine()
    server, port = create_server(engine, engine.settings)
    server.start()
    server.set_serving()
    with grpc.insecure_channel(f"127.0.0.1:{port}") as channel:
        yield pb2_grpc.DepthCompletionStub(channel)
    server.stop(0)
    engine.shutdown(5)


def _post(client: TestClient, image: bytes, contacts: bytes, method: str = "delaunay"):
    files = {"image": ("upload", image), "contacts": ("contacts", contacts)}
    return client.post("/v1/complete", files=files, data={"method": method})


@pytest.mark.parametrize("name", list(CASES))
def test_rest_bad_input_is_a_clear_4xx(client: TestClient, name: str) -> None:
    image, contacts, method, status, field = CASES[name]
    r = _post(client, image, contacts, method)
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == "application/problem+json"
    body = r.json()
    assert body["status"] == status and body["detail"] and body["errors"]
    assert body["errors"][0]["field"] == field
    assert client.get("/healthz").status_code == 200


@pytest.mark.parametrize("name", list(ACCEPTED))
def test_rest_accepts_unusual_but_valid_input(client: TestClient, name: str) -> None:
    image, contacts = ACCEPTED[name]
    r = _post(client, image, contacts)
    assert r.status_code == 200, r.text
    if name == "duplicate contacts":
        assert r.json()["contacts_merged"] == 1


def test_rest_wrong_content_type(client: TestClient) -> None:
    r = client.post("/v1/complete", content=GOOD, headers={"Content-Type": "image/png"})
    assert r.status_code == 415 and r.json()["errors"][0]["field"] == "Content-Type"
    r = client.post("/v1/complete", content=b"{", headers={"Content-Type": "application/json"})
    assert r.status_code == 400 and r.json()["errors"][0]["field"] == "body"
    r = client.post("/v1/complete", files={"contacts": ("c", GOOD_CONTACTS)})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "image"


def test_rest_oversize_body_declared_and_streamed(client: TestClient) -> None:
    big = b"\0" * (5 * 1024 * 1024)
    r = client.post(
        "/v1/complete", content=big, headers={"Content-Type": "multipart/form-data; boundary=x"}
    )
    assert r.status_code == 413 and r.json()["title"] == "Payload too large"

    def chunks() -> Iterator[bytes]:  # no Content-Length: the limit must hold while streaming
        for _ in range(6):
            yield b"\0" * (1024 * 1024)

    r = client.post(
        "/v1/complete",
        content=chunks(),
        headers={"Content-Type": "multipart/form-data; boundary=x"},
    )
    assert r.status_code == 413
    assert client.get("/healthz").status_code == 200


@pytest.mark.parametrize("name", list(CASES))
def test_grpc_bad_input_is_invalid_argument_with_field(stub: Any, name: str) -> None:
    image, contacts, method, _status, field = CASES[name]
    req = pb2.CompleteRequest(image=image, contacts_text=contacts.decode(), method=method)
    with pytest.raises(grpc.RpcError) as info:
        stub.Complete(req, timeout=30)
    assert info.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    status = rpc_status.from_call(info.value)
    assert status is not None and status.details
    bad = error_details_pb2.BadRequest()
    assert status.details[0].Unpack(bad)
    head = bad.field_violations[0].field
    assert head.split("[")[0] == field.split(".")[0] and bad.field_violations[0].description


def _raw_http(live: Live, request: bytes, wait: float, close_early: bool = False) -> bytes:
    host, port = live.http_url.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=10) as sock:
        sock.sendall(request)
        if close_early:
            return b""
        time.sleep(wait)
        return sock.recv(65536)


HEAD = (
    b"POST /v1/complete HTTP/1.1\r\nHost: x\r\nContent-Type: multipart/form-data; boundary=b\r\n"
    b'Content-Length: 100000\r\n\r\n--b\r\nContent-Disposition: form-data; name="image"; '
    b'filename="a.png"\r\n\r\n'
)


def test_slow_and_aborted_uploads_leave_the_server_answering(
    live_factory: Callable[..., Live],
) -> None:
    import httpx

    live = live_factory(body_timeout_s=0.5)
    answer = _raw_http(live, HEAD + GOOD[:100], wait=2.0)
    assert answer.startswith(b"HTTP/1.1 408"), answer[:200]
    assert b"application/problem+json" in answer
    for _ in range(3):
        _raw_http(live, HEAD + GOOD[:100], wait=0, close_early=True)
    assert httpx.get(live.http_url + "/healthz").status_code == 200
    metrics = httpx.get(live.http_url + "/metrics").text
    assert 'status="500"' not in metrics
