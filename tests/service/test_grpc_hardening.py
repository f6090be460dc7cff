"""gRPC against hostile or careless input: numbers out of range, bytes that are no message,
unbounded strings, request ids, and the contact kind rule shared with REST."""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Callable
from typing import Any

import grpc
import pytest
from fastapi.testclient import TestClient
from google.rpc import error_details_pb2
from grpc_status import rpc_status

from tests.service.conftest import CONTACTS, complete_request, contacts_json, make_image, pb2, png

COMPLETE = "/celldepth.v1.DepthCompletion/Complete"


def violations(err: grpc.RpcError) -> dict[str, str]:
    """BadRequest field -> description of an error answer."""
    status = rpc_status.from_call(err)
    assert status is not None, "no google.rpc.Status in the trailers"
    out: dict[str, str] = {}
    for detail in status.details:
        bad = error_details_pb2.BadRequest()
        if detail.Unpack(bad):
            out.update({v.field: v.description for v in bad.field_violations})
    return out


def grpc_log(caplog: pytest.LogCaptureFixture) -> list[dict[str, Any]]:
    """The ``fields`` of each per-call log line of the gRPC interceptor."""
    return [rec.__dict__["fields"] for rec in caplog.records if rec.name == "celldepth.grpc"]


def refused(call: Callable[[], Any]) -> grpc.RpcError:
    with pytest.raises(grpc.RpcError) as info:
        call()
    return info.value


def plan_request(**kw: Any) -> Any:
    base: dict[str, Any] = {"count": 5, "strategy": "uniform"}
    return pb2.PlanRequest(image=png(make_image(96, 128)), **{**base, **kw})


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"seed": -1}, "seed"),
        ({"seed": -(2**63)}, "seed"),
        ({"tip_diameter_um": 0.0}, "tip_diameter_um"),
        ({"tip_diameter_um": -0.5}, "tip_diameter_um"),
        ({"tip_diameter_um": math.nan}, "tip_diameter_um"),
        ({"tip_diameter_um": 1e9}, "tip_diameter_um"),
        ({"pixel_size_um": math.inf}, "pixel_size_um"),
        ({"pixel_size_um": 0.0}, "pixel_size_um"),
        ({"count": 2**32 - 1}, "count"),
    ],
)
def test_plan_numbers_out_of_range_name_the_field(
    running: Any, overrides: dict[str, Any], field: str
) -> None:
    r = running()
    err = refused(lambda: r.stub.Plan(plan_request(**overrides), timeout=30))
    assert err.code() == grpc.StatusCode.INVALID_ARGUMENT, err.details()
    assert field in violations(err), violations(err)


def test_plan_seed_bounds_are_accepted(running: Any) -> None:
    r = running()
    low = r.stub.Plan(plan_request(seed=0), timeout=30)
    high = r.stub.Plan(plan_request(seed=2**63 - 1), timeout=30)
    assert 0 < len(low.targets) <= 5 and 0 < len(high.targets) <= 5


@pytest.mark.parametrize(
    ("index", "name", "value", "field"),
    [
        (0, "x", math.nan, "contacts[0].x"),
        (1, "y", -math.inf, "contacts[1].y"),
        (2, "height_um", math.inf, "contacts[2].height_um"),
        (3, "height_um", 1e300, "contacts[3].height_um"),
    ],
)
def test_complete_contact_values_must_be_finite(
    running: Any, index: int, name: str, value: float, field: str
) -> None:
    r = running()
    req = complete_request(method="delaunay")
    setattr(req.contacts[index], name, value)
    err = refused(lambda: r.stub.Complete(req, timeout=30))
    assert err.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert field in violations(err), violations(err)


def test_complete_pixel_size_must_be_finite(running: Any) -> None:
    r = running()
    err = refused(
        lambda: r.stub.Complete(complete_request(method="delaunay", pixel_size_um=math.nan))
    )
    assert err.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "pixel_size_um" in violations(err)


@pytest.mark.parametrize(
    "payload",
    [
        b"\xff\xff\xff\xff",  # not protobuf at all
        b"\x0a\x10abc",  # image: 16 bytes announced, 3 sent
        b"\x2a\x02\xff\xfe",  # method (field 5): invalid UTF-8
        b"\x12\x04\x22\x02\xc3\x28",  # contacts[0].kind (field 2 -> 4): invalid UTF-8
    ],
)
def test_bytes_that_are_no_message_are_invalid_argument(running: Any, payload: bytes) -> None:
    r = running()
    raw = r.channel.unary_unary(
        COMPLETE, request_serializer=lambda b: b, response_deserializer=lambda b: b
    )
    err = refused(lambda: raw(payload, timeout=30))
    assert err.code() == grpc.StatusCode.INVALID_ARGUMENT, err.details()
    assert "body" in violations(err)


def test_a_huge_request_id_is_refused_and_not_logged(
    running: Any, caplog: pytest.LogCaptureFixture
) -> None:
    r = running()
    caplog.set_level(logging.INFO, logger="celldepth.grpc")
    req = complete_request(method="delaunay", request_id="r" * (1 << 20))
    err = refused(lambda: r.stub.Complete(req, timeout=30))
    assert err.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "request_id" in violations(err)
    logged = grpc_log(caplog)
    assert [f["status"] for f in logged] == ["INVALID_ARGUMENT"]
    assert 1 <= len(logged[0]["request_id"]) <= 128


@pytest.mark.parametrize("rid", ["has space", "ünï", "a/b", "x" * 129])
def test_request_id_field_must_follow_the_rule(running: Any, rid: str) -> None:
    r = running()
    err = refused(lambda: r.stub.Complete(complete_request(method="delaunay", request_id=rid)))
    assert err.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "request_id" in violations(err)


def test_request_id_metadata_is_echoed_or_replaced(running: Any) -> None:
    r = running()
    req = complete_request(method="delaunay")
    ok = r.stub.Complete(req, timeout=30, metadata=(("x-request-id", "rig-7:run.42_a"),))
    assert ok.request_id == "rig-7:run.42_a"
    bad = "no spaces/slashes " * 200
    answer, call = r.stub.Complete.with_call(req, timeout=30, metadata=(("x-request-id", bad),))
    assert re.fullmatch(r"[A-Za-z0-9._:-]{1,128}", answer.request_id), answer.request_id
    assert dict(call.initial_metadata())["x-request-id"] == answer.request_id
    field = r.stub.Complete(complete_request(method="delaunay", request_id="mine-1"), timeout=30)
    assert field.request_id == "mine-1"


@pytest.mark.parametrize("field", ["method", "tta"])
def test_long_names_are_invalid_argument_naming_the_field(running: Any, field: str) -> None:
    r = running()
    req = complete_request(**{"method": "delaunay", field: "m" * 10_000})
    err = refused(lambda: r.stub.Complete(req, timeout=30))
    assert err.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert field in violations(err)
    assert len(err.details()) < 1000


def test_long_strategy_is_invalid_argument(running: Any) -> None:
    r = running()
    req = pb2.PlanRequest(image=png(make_image()), strategy="s" * 10_000)
    err = refused(lambda: r.stub.Plan(req, timeout=30))
    assert err.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "strategy" in violations(err)


def test_many_bad_contacts_fit_in_the_trailers(running: Any) -> None:
    r = running()
    far = [pb2.Contact(x=1e6 + i, y=1e6, height_um=1e3, kind="k" * 5000) for i in range(200)]
    req = pb2.CompleteRequest(image=png(make_image()), contacts=far, method="delaunay")
    err = refused(lambda: r.stub.Complete(req, timeout=30))
    assert err.code() == grpc.StatusCode.INVALID_ARGUMENT, err.details()
    assert any(f.startswith("contacts[0].") for f in violations(err))


def _with_kinds(kinds: list[str]) -> list[dict[str, Any]]:
    return [{**c, "kind": k} for c, k in zip(CONTACTS, kinds, strict=True)]


def _rest_answer(client: TestClient, items: list[dict[str, Any]]) -> tuple[int, list[Any]]:
    files = {
        "image": ("a.png", png(make_image()), "image/png"),
        "contacts": ("c.json", contacts_json(items), "application/json"),
    }
    r = client.post("/v1/complete", files=files, data={"method": "delaunay"})
    errors = [(e["field"], e["index"]) for e in r.json().get("errors", [])]
    return r.status_code, errors


@pytest.mark.parametrize(
    "kinds",
    [
        ["CELL", " Substrate ", "", "unknown"],
        ["cell", "substrate", "bogus", "unknown"],
        ["cell", "Cells", "cell", "substrate"],
    ],
)
def test_contact_kind_follows_the_rest_rule(
    running: Any, rest: Callable[..., TestClient], kinds: list[str]
) -> None:
    """The same kinds give the same answer over gRPC and REST multipart, with the same field."""
    r = running()
    status, rest_errors = _rest_answer(rest(), _with_kinds(kinds))
    req = complete_request(method="delaunay")
    for contact, kind in zip(req.contacts, kinds, strict=True):
        contact.kind = kind
    try:
        answer = r.stub.Complete(req, timeout=30)
    except grpc.RpcError as err:
        assert err.code() == grpc.StatusCode.INVALID_ARGUMENT
        expected = {f"contacts[{index}].kind" for field, index in rest_errors}
        assert status == 422 and set(violations(err)) == expected, (rest_errors, violations(err))
        assert [f for f, _ in rest_errors] == ["contacts.kind"]
        return
    assert status == 200 and answer.contacts_used == 4
