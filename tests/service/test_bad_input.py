"""Bad inputs through the REST app and gRPC: each is a clear 4xx naming the field,
never a 500, and the server keeps answering."""

from __future__ import annotations

import base64
import json
import socket
import time
from collections.abc import Callable, Iterator
from typing import Any

import cv2
import grpc
import pytest
from fastapi.testclient import TestClient
from google.rpc import error_details_pb2
from grpc_status import rpc_status

from celldepth.api.grpc.build import load
from tests.service.badinput import ACCEPTED, CASES, GOOD, GOOD_CONTACTS
from tests.service.conftest import CONTACTS, Live, make_image

pb2, pb2_grpc = load()
GRPC_CODES = {400: grpc.StatusCode.INVALID_ARGUMENT, 413: grpc.StatusCode.INVALID_ARGUMENT}


@pytest.fixture(scope="module")
def client() -> Iterator[TestClient]:
    from celldepth.api.rest.app import create_app
    from tests.service.conftest import make_engine

    engine = make_engine(max_body_bytes=4 * 1024 * 1024)
    yield TestClient(create_app(engine), raise_server_exceptions=False)
    engine.shutdown(5)


@pytest.fixture(scope="module")
def stub() -> Iterator[Any]:
    from tests.service.conftest import Running

    served = Running()
    yield served.stub
    served.close()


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


# --- REST parsing: one rule per field, no 500, no echo of huge values --------------------------
def _json(client: TestClient, path: str, body: object) -> Any:
    return client.post(path, content=json.dumps(body), headers={"Content-Type": "application/json"})


def _problem(r: Any, status: int, field: str, index: int | None = None) -> dict[str, Any]:
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == "application/problem+json"
    body = r.json()
    assert body["detail"] and len(body["detail"]) < 400
    assert any(e["field"] == field and e["index"] == index for e in body["errors"]), body
    return dict(body)


B64 = base64.b64encode(GOOD).decode()


@pytest.mark.parametrize("path", ["/v1/complete", "/v1/plan"])
def test_deeply_nested_json_body_is_400(client: TestClient, path: str) -> None:
    deep = "[" * 10_000 + "]" * 10_000
    r = client.post(path, content=deep, headers={"Content-Type": "application/json"})
    _problem(r, 400, "body")


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("seed", "-1"),
        ("seed", str(2**64)),
        ("count", "0"),
        ("count", "2.5"),
        ("pixel_size_um", "0"),
        ("pixel_size_um", "inf"),
        ("tip_diameter_um", "-1"),
        ("tip_diameter_um", "1_0"),
    ],
)
def test_multipart_plan_numbers_out_of_range_are_422(
    client: TestClient, name: str, value: str
) -> None:
    r = client.post("/v1/plan", files={"image": ("i", GOOD)}, data={name: value})
    _problem(r, 422, name)


@pytest.mark.parametrize(("path", "name"), [("/v1/plan", "seed"), ("/v1/plan", "count")])
@pytest.mark.parametrize("value", [True, "12", 2.5, -1])
def test_json_plan_numbers_are_json_numbers_in_range(
    client: TestClient, path: str, name: str, value: object
) -> None:
    _problem(_json(client, path, {"image_b64": B64, name: value}), 422, name)


@pytest.mark.parametrize("value", [True, "12"])
def test_json_contact_numbers_follow_the_multipart_rule(client: TestClient, value: object) -> None:
    contacts = [dict(c) for c in CONTACTS]
    contacts[1]["x"] = value
    body = {"image_b64": B64, "contacts": contacts, "method": "delaunay"}
    _problem(_json(client, "/v1/complete", body), 422, "contacts.x", 1)
    r = _post(client, GOOD, json.dumps(contacts).encode())
    _problem(r, 422, "contacts.x", 1)


@pytest.mark.parametrize("kind", ["CELL", "", " substrate "])
def test_contact_kind_rule_is_the_same_over_json_and_multipart(
    client: TestClient, kind: str
) -> None:
    contacts = [dict(c) for c in CONTACTS]
    contacts[3]["kind"] = kind
    body = {"image_b64": B64, "contacts": contacts, "method": "delaunay"}
    assert _json(client, "/v1/complete", body).status_code == 200
    assert _post(client, GOOD, json.dumps(contacts).encode()).status_code == 200


def test_json_contact_errors_use_the_core_field_names(client: TestClient) -> None:
    contacts = [dict(c) for c in CONTACTS]
    contacts[3]["kind"] = "nucleus"
    body: dict[str, Any] = {"image_b64": B64, "contacts": contacts, "method": "delaunay"}
    _problem(_json(client, "/v1/complete", body), 422, "contacts.kind", 3)
    body["contacts"] = {"x": 1}
    _problem(_json(client, "/v1/complete", body), 422, "contacts")


@pytest.mark.parametrize(
    ("text", "status"),
    [
        (base64.encodebytes(GOOD).decode(), 200),  # RFC 2045: 76-character lines, \n
        (base64.encodebytes(GOOD).decode().replace("\n", "\r\n"), 200),
        (" " + B64[:40] + "\t" + B64[40:] + " ", 200),
        (B64[:40] + "*" + B64[40:], 400),
        ("data:image/png;base64," + B64, 400),
        (B64[:40] + "\u00e9" + B64[40:], 400),
    ],
)
def test_image_b64_accepts_mime_wrapping_only(client: TestClient, text: str, status: int) -> None:
    body = {"image_b64": text, "contacts": CONTACTS, "method": "delaunay"}
    r = _json(client, "/v1/complete", body)
    if status == 200:
        assert r.status_code == 200, r.text
    else:
        _problem(r, status, "image_b64")


def test_truncated_multipart_body_is_400(client: TestClient) -> None:
    head = (
        b'--b\r\nContent-Disposition: form-data; name="method"\r\n\r\ndelaunay\r\n--b\r\n'
        b'Content-Disposition: form-data; name="image"; filename="a.png"\r\n\r\n'
    )
    for body in (head + GOOD[:300], head + GOOD + b"\r\n--b\r\n", head + GOOD + b"\r\n--b"):
        r = client.post(
            "/v1/complete",
            content=body,
            headers={"Content-Type": "multipart/form-data; boundary=b"},
        )
        _problem(r, 400, "body")


@pytest.mark.parametrize(
    ("path", "name"),
    [("/v1/complete", "method"), ("/v1/complete", "tta"), ("/v1/plan", "strategy")],
)
def test_long_names_are_refused_without_echo(client: TestClient, path: str, name: str) -> None:
    huge = "m" * 10_000
    data = {name: huge} if name != "tta" else {"method": "network", "tta": huge}
    files: dict[str, Any] = {"image": ("i", GOOD)}
    if path == "/v1/complete":
        files["contacts"] = ("c", GOOD_CONTACTS)
    r = client.post(path, files=files, data=data)
    body = _problem(r, 422, name)
    assert "mmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmm" not in r.text, body
    json_body: dict[str, Any] = {"image_b64": B64, **data}
    if path == "/v1/complete":
        json_body["contacts"] = CONTACTS
    r = _json(client, path, json_body)
    _problem(r, 422, name)
    assert "mmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmmm" not in r.text


def test_insane_request_id_is_replaced_not_echoed(client: TestClient) -> None:
    for sent in ("r" * 10_000, "bad id\twith spaces", "é"):
        r = client.get("/healthz", headers={"X-Request-ID": sent.encode()})
        assert r.status_code == 200
        rid = r.headers["x-request-id"]
        assert rid != sent and len(rid) <= 128 and sent not in r.text
    assert (
        client.get("/healthz", headers={"X-Request-ID": "run-7.a:b_c"}).headers["x-request-id"]
        == "run-7.a:b_c"
    )


def test_png_with_trailing_bytes_and_jpeg_with_corrupt_scan(client: TestClient) -> None:
    assert _post(client, GOOD + b"\0" * 100, GOOD_CONTACTS).status_code == 200
    _, buf = cv2.imencode(".jpg", make_image())
    jpg = bytearray(buf.tobytes())
    start = jpg.find(b"\xff\xda") + 20
    jpg[start : start + 200] = bytes(200)
    _problem(_post(client, bytes(jpg), GOOD_CONTACTS), 400, "image")


def test_pydantic_locations_map_to_core_field_names() -> None:
    from celldepth.api.rest.errors import field_of

    assert field_of(("body", "contacts", "list[ContactIn]", 3, "kind")) == ("contacts.kind", 3)
    assert field_of(("contacts", "str")) == ("contacts", None)
    assert field_of(("query", "full")) == ("full", None)
    assert field_of(("body",)) == ("body", None)
    assert field_of(("count", "function-after[check(), int]")) == ("count", None)


def test_integral_json_numbers_are_integers(client: TestClient) -> None:
    """JSON Schema's integer (the OpenAPI contract): 5.0 is an integer, 5.5 is not."""
    assert (
        _json(client, "/v1/plan", {"image_b64": B64, "count": 5.0, "seed": 1e1}).status_code == 200
    )
    r = client.post("/v1/plan", files={"image": ("i", GOOD)}, data={"count": "5.0"})
    assert r.status_code == 200, r.text
    _problem(_json(client, "/v1/plan", {"image_b64": B64, "count": 5.5}), 422, "count")
