"""Warnings in every answer: a warning that doubts the input (contacts in µm sent as pixels)
withholds the expected MAE on every transport, and binary REST answers carry the warnings'
messages (X-Warning-Messages), which the SDK reads back into the JSON answer's objects."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from celldepth.client import DepthClient, RequestWarning
from celldepth.client.rest import warnings_from_headers
from tests.service.conftest import CONTACTS, Live, make_image, pb2, png

Rest = Callable[..., TestClient]
PX = 0.293  # µm per pixel, the tiny model's
IN_UM = [{**c, "x": c["x"] * PX, "y": c["y"] * PX} for c in CONTACTS]  # the rig's mistake
BINARY = ("application/x-npy", "image/tiff", "image/png", "application/x-npz")
# folds=0 throughout: these answers are about the input's warnings; the self-check's own
# (self_check_skipped, 4 contacts here) is tests/service/test_self_check_api.py's


def post(client: TestClient, contacts: list[dict[str, Any]], accept: str, **data: str) -> Any:
    data.setdefault("folds", "0")
    files = {"image": ("a.png", png(make_image())), "contacts": ("c", json.dumps(contacts))}
    r = client.post("/v1/complete", files=files, data=data, headers={"Accept": accept})
    assert r.status_code == 200, r.text
    return r


def json_warnings(r: Any) -> list[RequestWarning]:
    return [RequestWarning(w["code"], w["message"]) for w in r.json()["warnings"]]


@pytest.mark.parametrize("accept", ["application/json", *BINARY])
def test_rest_withholds_the_expected_mae_when_the_input_is_in_doubt(
    rest: Rest, tiny_model: Path, accept: str
) -> None:
    client = rest(model=tiny_model)
    good = post(client, CONTACTS, accept, method="network", pixel_size_um=str(PX))
    assert "x-warnings" not in good.headers and float(good.headers["x-expected-mae-um"]) > 0
    bad = post(client, IN_UM, accept, method="network", pixel_size_um=str(PX))
    assert bad.headers["x-warnings"] == "contacts_look_like_um"
    assert "x-expected-mae-um" not in bad.headers
    assert bad.headers["x-uncertainty-source"] == "ensemble-spread"  # σ itself is still sent
    if accept == "application/json":
        body = bad.json()
        assert body["expected_mae_um"] is None and body["uncertainty_b64"]
        assert good.json()["expected_mae_um"] > 0


def test_warnings_that_do_not_doubt_the_input_keep_the_expected_mae(
    rest: Rest, tiny_model: Path
) -> None:
    r = post(rest(model=tiny_model), CONTACTS, "application/json", method="network")
    assert [w["code"] for w in r.json()["warnings"]] == ["pixel_size_default"]
    assert r.json()["expected_mae_um"] > 0 and "x-expected-mae-um" in r.headers


@pytest.mark.parametrize("accept", BINARY)
def test_binary_answers_carry_the_messages_the_json_answer_has(
    rest: Rest, tiny_model: Path, accept: str
) -> None:
    client = rest(model=tiny_model)
    as_json = post(client, IN_UM, "application/json", method="delaunay")
    binary = post(client, IN_UM, accept, method="delaunay")
    expected = json_warnings(as_json)
    assert [w.code for w in expected] == ["contacts_look_like_um", "pixel_size_default"]
    assert "µm" in expected[0].message and "," in expected[0].message
    value = binary.headers["x-warning-messages"]
    assert value.isascii() and "%C2%B5m" in value
    assert warnings_from_headers(binary.headers) == expected
    assert warnings_from_headers(as_json.headers) == expected  # JSON answers carry it too


def test_sdk_reads_warnings_of_a_server_that_sends_codes_only() -> None:
    headers = httpx.Headers({"X-Warnings": "contacts_clustered, pixel_size_default"})
    assert warnings_from_headers(headers) == [
        RequestWarning("contacts_clustered", ""),
        RequestWarning("pixel_size_default", ""),
    ]
    assert warnings_from_headers(httpx.Headers()) == []


def test_grpc_withholds_the_expected_mae_and_sends_the_messages(
    running: Any, tiny_model: Path, rest: Rest
) -> None:
    r = running(model=tiny_model)
    contacts = [pb2.Contact(x=c["x"], y=c["y"], height_um=c["height_um"]) for c in IN_UM]
    req = pb2.CompleteRequest(
        image=png(make_image()), contacts=contacts, pixel_size_um=PX, method="network", folds=0
    )
    answer = r.stub.Complete(req, timeout=30)
    assert [w.code for w in answer.warnings] == ["contacts_look_like_um"]
    assert not answer.HasField("expected_mae_um") and answer.uncertainty
    rest_answer = post(
        rest(model=tiny_model), IN_UM, "application/json", pixel_size_um=str(PX), method="network"
    )
    assert [RequestWarning(w.code, w.message) for w in answer.warnings] == json_warnings(
        rest_answer
    )


def test_sdk_says_none_on_both_transports(
    live_factory: Callable[..., Live], tiny_model: Path
) -> None:
    live = live_factory(model=tiny_model)
    for url, transport in ((live.http_url, "rest"), (live.grpc_target, "grpc")):
        with DepthClient(url, transport=transport) as client:  # type: ignore[arg-type]
            doubted = client.complete(make_image(), IN_UM, pixel_size_um=PX, folds=0)
            good = client.complete(make_image(), CONTACTS, pixel_size_um=PX, folds=0)
        assert [w.code for w in doubted.warnings] == ["contacts_look_like_um"], transport
        assert doubted.warnings[0].doubts_input and "µm" in doubted.warnings[0].message
        assert doubted.expected_mae_um is None and doubted.uncertainty is not None
        assert good.expected_mae_um is not None and good.expected_mae_um > 0
