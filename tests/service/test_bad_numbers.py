"""Absurd numbers in every number field, transport and encoding: digit strings past Python's
4300-digit int() limit, ints beyond float range, 1e400, NaN, ±Infinity. Each is a 4xx naming
the field (gRPC: INVALID_ARGUMENT naming it), never a 500, and no value is echoed whole."""

from __future__ import annotations

import base64
import json
from collections.abc import Iterator
from typing import Any

import grpc
import pytest
from fastapi.testclient import TestClient
from google.protobuf import json_format
from google.rpc import error_details_pb2
from grpc_status import rpc_status

from celldepth.api.grpc.build import load
from tests.service.conftest import CONTACTS, make_image, png

pb2, pb2_grpc = load()
GOOD = png(make_image())
B64 = base64.b64encode(GOOD).decode()
HUGE = "1" * 5000  # past Python's int() limit of 4300 digits
BEYOND_FLOAT = "9" * 400  # an int float() overflows on
# JSON literals of numbers no field admits (NaN and Infinity: Python's JSON extension)
JSON_LITERALS = [HUGE, "-" + HUGE, BEYOND_FLOAT, "1e400", "-1e400", "NaN", "Infinity", "-Infinity"]
FORM_TEXTS = [HUGE, "-" + HUGE, BEYOND_FLOAT, "1e400", "1e" + HUGE, "1e-400", "nan", "-inf"]
PLAN_NUMBERS = ["count", "seed", "pixel_size_um", "tip_diameter_um"]
MARKER = "@@"  # replaced by a raw literal in a JSON text


@pytest.fixture(scope="module")
def client() -> Iterator[TestClient]:
    from celldepth.api.rest.app import create_app
    from tests.service.conftest import make_engine

    engine = make_engine()
    yield TestClient(create_app(engine), raise_server_exceptions=False)
    engine.shutdown(5)


@pytest.fixture(scope="module")
def stub() -> Iterator[Any]:
    from tests.service.conftest import Running

    served = Running()
    yield served.stub
    served.close()


def _problem(r: Any, field: str, index: int | None = None) -> None:
    assert 400 <= r.status_code < 500, r.text[:500]
    assert r.headers["content-type"] == "application/problem+json"
    body = r.json()
    assert body["detail"] and len(r.content) < 4000, body
    assert any(e["field"] == field and e["index"] == index for e in body["errors"]), body


def _raw(template: dict[str, Any], literal: str) -> bytes:
    """``template`` as JSON with the string MARKER replaced by ``literal`` as it is."""
    return json.dumps(template).replace(json.dumps(MARKER), literal).encode()


def _contacts_with(literal: str, index: int = 1, name: str = "x") -> str:
    """The JSON text of CONTACTS with contact ``index``'s ``name`` spelled ``literal``."""
    items: list[dict[str, Any]] = [dict(c) for c in CONTACTS]
    items[index][name] = MARKER
    return json.dumps(items).replace(json.dumps(MARKER), literal)


@pytest.mark.parametrize("name", PLAN_NUMBERS)
@pytest.mark.parametrize("text", FORM_TEXTS, ids=lambda t: t[:12])
def test_form_plan_numbers(client: TestClient, name: str, text: str) -> None:
    r = client.post("/v1/plan", files={"image": ("i", GOOD)}, data={name: text})
    _problem(r, name)
    assert HUGE[:100] not in r.text


@pytest.mark.parametrize("text", FORM_TEXTS, ids=lambda t: t[:12])
def test_form_complete_pixel_size(client: TestClient, text: str) -> None:
    files = {"image": ("i", GOOD), "contacts": ("c", json.dumps(CONTACTS).encode())}
    r = client.post("/v1/complete", files=files, data={"pixel_size_um": text, "method": "nearest"})
    _problem(r, "pixel_size_um")


@pytest.mark.parametrize("name", PLAN_NUMBERS)
@pytest.mark.parametrize("literal", JSON_LITERALS, ids=lambda t: t[:12])
def test_json_plan_numbers(client: TestClient, name: str, literal: str) -> None:
    body = _raw({"image_b64": B64, name: MARKER}, literal)
    r = client.post("/v1/plan", content=body, headers={"Content-Type": "application/json"})
    _problem(r, name)
    assert HUGE[:100] not in r.text


@pytest.mark.parametrize("literal", JSON_LITERALS, ids=lambda t: t[:12])
def test_json_complete_pixel_size(client: TestClient, literal: str) -> None:
    template = {"image_b64": B64, "contacts": CONTACTS, "pixel_size_um": MARKER}
    r = client.post(
        "/v1/complete",
        content=_raw(template, literal),
        headers={"Content-Type": "application/json"},
    )
    _problem(r, "pixel_size_um")


@pytest.mark.parametrize("name", ["x", "y", "height_um"])
@pytest.mark.parametrize("literal", [HUGE, "-" + HUGE, BEYOND_FLOAT, "1e400"], ids=lambda t: t[:8])
def test_contact_numbers_in_every_encoding(client: TestClient, name: str, literal: str) -> None:
    text = _contacts_with(literal, 2, name)
    json_body = _raw({"image_b64": B64, "contacts": MARKER, "method": "nearest"}, text)
    as_text = json.dumps({"image_b64": B64, "contacts": text, "method": "nearest"}).encode()
    rows = [[str(c["x"]), str(c["y"]), str(c["height_um"])] for c in CONTACTS]
    rows[2][["x", "y", "height_um"].index(name)] = literal
    csv_rows = "".join(",".join(r) + "\n" for r in rows)
    for body in (json_body, as_text):  # a JSON list, and its text in the JSON body
        r = client.post("/v1/complete", content=body, headers={"Content-Type": "application/json"})
        _problem(r, f"contacts.{name}", 2)
    for contacts in (text, "x,y,height_um\n" + csv_rows, csv_rows):  # JSON, CSV, headerless
        files = {"image": ("i", GOOD), "contacts": ("c", contacts.encode())}
        r = client.post("/v1/complete", files=files, data={"method": "nearest"})
        _problem(r, f"contacts.{name}", 2)


def _violation(err: grpc.RpcError) -> str:
    assert err.code() == grpc.StatusCode.INVALID_ARGUMENT, err.details()
    status = rpc_status.from_call(err)
    assert status is not None
    bad = error_details_pb2.BadRequest()
    assert status.details[0].Unpack(bad)
    return str(bad.field_violations[0].field)


@pytest.mark.parametrize("literal", [HUGE, BEYOND_FLOAT, "1e400", "NaN"], ids=lambda t: t[:8])
def test_grpc_contacts_text_numbers(stub: Any, literal: str) -> None:
    for text in (_contacts_with(literal), f"1,1,1\n60,5,2\n{literal},40,4\n"):
        req = pb2.CompleteRequest(image=GOOD, contacts_text=text, method="nearest")
        with pytest.raises(grpc.RpcError) as info:
            stub.Complete(req, timeout=30)
        assert _violation(info.value) in ("contacts[1].x", "contacts[2].x")


GRPC_JSON = [
    ("Plan", "count", HUGE),
    ("Plan", "count", "1e400"),
    ("Plan", "count", "4294967296"),
    ("Plan", "seed", "-" + HUGE),
    ("Plan", "seed", "9223372036854775808"),
    ("Plan", "seed", "-1"),
    ("Plan", "pixel_size_um", HUGE),
    ("Plan", "pixel_size_um", "1e400"),
    ("Plan", "pixel_size_um", "NaN"),
    ("Plan", "tip_diameter_um", BEYOND_FLOAT),
    ("Plan", "tip_diameter_um", "-Infinity"),
    ("Complete", "pixel_size_um", HUGE),
    ("Complete", "pixel_size_um", "Infinity"),
]


@pytest.mark.parametrize(("rpc", "field", "value"), GRPC_JSON, ids=lambda v: str(v)[:12])
@pytest.mark.parametrize("quoted", [False, True])
def test_grpc_protobuf_json_numbers(
    stub: Any, rpc: str, field: str, value: str, quoted: bool
) -> None:
    """As grpcurl sends them: protobuf JSON, a number as a JSON number or a string. The
    client's parser refuses a value its integer type cannot hold, or a double JSON cannot;
    every value it takes reaches the server, which answers INVALID_ARGUMENT naming the field."""
    number = value.lstrip("-")[:1].isdigit() and not quoted
    text = json.dumps({"image": B64, field: MARKER}).replace(
        json.dumps(MARKER), value if number else json.dumps(value)
    )
    message = getattr(pb2, f"{rpc}Request")()
    try:
        json_format.Parse(text, message)
    except json_format.ParseError:
        assert field in ("count", "seed") or not quoted, "a quoted double always parses"
        return
    if rpc == "Complete":
        message.contacts_text, message.method = json.dumps(CONTACTS), "nearest"
    with pytest.raises(grpc.RpcError) as info:
        getattr(stub, rpc)(message, timeout=30)
    assert _violation(info.value) == field
