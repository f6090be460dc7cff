"""Every answer checks itself against its own held-out contacts (celldepth.engine_selfcheck):
the numbers on every wire (REST JSON and binary headers, gRPC, the SDK), method=auto as the
default, the answers without a check (folds=0, too few contacts, a doubted input), the folds
field's bad values and the OpenAPI schema. The tiny model is Delaunay with the contacts put
back, so on held-out contacts it ties with the Delaunay fill and auto keeps the network."""

from __future__ import annotations

import base64
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import grpc
import pytest
from fastapi.testclient import TestClient

from celldepth.client import DepthClient
from celldepth.engine_selfcheck import auto_candidates
from tests.service.conftest import (
    Live,
    cell_scene,
    complete_request,
    pb2,
    pb2_grpc,
    png,
    write_tiny_model,
)

Rest = Callable[..., TestClient]
PX = "0.293"


def post(client: TestClient, accept: str = "application/json", **data: str) -> Any:
    image, items = cell_scene()
    contacts = data.pop("contacts", None) or json.dumps(items)
    files = {"image": ("a.png", png(image)), "contacts": ("c.json", contacts)}
    return client.post("/v1/complete", files=files, data=data, headers={"Accept": accept})


def test_the_default_answer_is_auto_and_carries_its_held_out_error(
    rest: Rest, tiny_model: Path
) -> None:
    r = post(rest(model=tiny_model), pixel_size_um=PX)
    assert r.status_code == 200, r.text
    body = r.json()
    check = body["self_check"]
    assert check["status"] == "measured" and check["chosen_by"] == "auto"
    assert list(check["candidates"]) == auto_candidates(True)
    assert body["method"] == "network" == r.headers["x-method"]  # a tie keeps the default
    assert check["folds"] == 5 and check["contacts_scored"] == len(cell_scene()[1])
    low, high = body["heldout_mae_ci_um"]
    assert 0 < low <= body["heldout_mae_um"] <= high
    assert body["heldout_mae_um"] == pytest.approx(check["candidates"]["network"])
    assert body["expected_mae_um"] == pytest.approx(body["heldout_mae_um"], rel=1e-6)
    assert check["sigma_scale"] > 0 and body["uncertainty_b64"]
    assert check["distance_factor"] > 0 and check["raw_mae_um"] > 0
    assert "folds" in body["timings_ms"] and "folds;dur=" in r.headers["server-timing"]
    assert body["warnings"] == []


@pytest.mark.parametrize("accept", ["application/x-npy", "image/tiff", "application/x-npz"])
def test_binary_answers_carry_the_numbers_in_headers(
    rest: Rest, tiny_model: Path, accept: str
) -> None:
    client = rest(model=tiny_model)
    body = post(client, pixel_size_um=PX).json()
    r = post(client, accept, pixel_size_um=PX)
    assert r.status_code == 200 and r.headers["content-type"].startswith(accept)
    assert float(r.headers["x-heldout-mae-um"]) == pytest.approx(body["heldout_mae_um"], 1e-5)
    low, high = (float(v) for v in r.headers["x-heldout-mae-ci-um"].split(","))
    assert (low, high) == pytest.approx(tuple(body["heldout_mae_ci_um"]), rel=1e-5)
    pairs = dict(p.split("=") for p in r.headers["x-heldout-candidates"].split(", "))
    assert {k: float(v) for k, v in pairs.items()} == pytest.approx(
        body["self_check"]["candidates"], rel=1e-5
    )
    assert r.headers["x-self-check"] == "measured" and r.headers["x-method"] == body["method"]


def test_grpc_and_the_sdk_carry_what_rest_does(
    live_factory: Callable[..., Live], tiny_model: Path
) -> None:
    live = live_factory(model=tiny_model)
    image, items = cell_scene()
    answers = {}
    for url, transport in ((live.http_url, "rest"), (live.grpc_target, "grpc")):
        with DepthClient(url, transport=transport) as client:  # type: ignore[arg-type]
            answers[transport] = client.complete(image, items, pixel_size_um=0.293)
    rest_r, grpc_r = answers["rest"], answers["grpc"]
    assert rest_r.heldout_mae_um is not None and rest_r.heldout_mae_ci_um is not None
    assert grpc_r.heldout_mae_um == pytest.approx(rest_r.heldout_mae_um)
    assert grpc_r.heldout_mae_ci_um == pytest.approx(rest_r.heldout_mae_ci_um)
    assert grpc_r.self_check == rest_r.self_check
    assert rest_r.self_check.status == "measured" and rest_r.self_check.chosen_by == "auto"
    contacts = [pb2.Contact(x=c["x"], y=c["y"], height_um=c["height_um"]) for c in items]
    checked = pb2.CompleteRequest(image=png(image), contacts=contacts, pixel_size_um=0.293)
    off = pb2.CompleteRequest(
        image=png(image), contacts=contacts, pixel_size_um=0.293, method="delaunay", folds=0
    )
    with grpc.insecure_channel(live.grpc_target) as channel:
        stub = pb2_grpc.DepthCompletionStub(channel)
        measured, plain = stub.Complete(checked, timeout=60), stub.Complete(off, timeout=60)
    assert measured.self_check.status == "measured" and measured.HasField("heldout_mae_um")
    assert len(measured.heldout_mae_ci_um) == 2 and dict(measured.self_check.candidates)
    assert plain.self_check.status == "off" and not plain.HasField("heldout_mae_um")
    assert list(plain.heldout_mae_ci_um) == [] and plain.method == "delaunay"


def test_the_same_request_gets_the_same_numbers(rest: Rest, tiny_model: Path) -> None:
    client = rest(model=tiny_model)
    a, b = (post(client, pixel_size_um=PX).json() for _ in range(2))
    assert a["heldout_mae_um"] == b["heldout_mae_um"] and a["self_check"] == b["self_check"]


def test_folds_zero_answers_as_without_a_check(rest: Rest, tiny_model: Path) -> None:
    r = post(rest(model=tiny_model), pixel_size_um=PX, folds="0")
    body = r.json()
    assert body["self_check"]["status"] == "off" and body["heldout_mae_um"] is None
    assert body["method"] == "network" and body["warnings"] == []
    assert body["expected_mae_um"] > 0  # the mean of σ, as without the check
    assert "x-heldout-mae-um" not in r.headers and r.headers["x-self-check"] == "off"
    assert "folds" not in body["timings_ms"]


def test_too_few_contacts_warn_and_answer_as_without_a_check(rest: Rest, tiny_model: Path) -> None:
    few = cell_scene()[1][::9]  # 15 contacts over the frame
    r = post(rest(model=tiny_model), pixel_size_um=PX, contacts=json.dumps(few))
    body = r.json()
    assert [w["code"] for w in body["warnings"]] == ["self_check_skipped"]
    assert "20" in body["warnings"][0]["message"]
    check = body["self_check"]
    assert check["status"] == "skipped" and check["reason"] == "self_check_skipped"
    assert body["heldout_mae_um"] is None and body["method"] == "network"
    assert r.headers["x-warnings"] == "self_check_skipped"


def test_a_doubted_input_withholds_the_held_out_numbers(rest: Rest, tiny_model: Path) -> None:
    _, items = cell_scene()
    in_um = [{**c, "x": c["x"] * 0.293, "y": c["y"] * 0.293} for c in items]
    r = post(rest(model=tiny_model), pixel_size_um=PX, contacts=json.dumps(in_um))
    body = r.json()
    assert [w["code"] for w in body["warnings"]] == ["contacts_look_like_um"]
    check = body["self_check"]
    assert check["status"] == "withheld" and check["reason"] == "contacts_look_like_um"
    assert body["heldout_mae_um"] is None and body["heldout_mae_ci_um"] is None
    assert check["candidates"] == {} and check["raw_mae_um"] is None
    assert body["expected_mae_um"] is None and body["uncertainty_b64"]
    assert not {"x-heldout-mae-um", "x-heldout-candidates"} & set(r.headers)
    assert r.headers["x-self-check"] == "withheld"


def test_without_a_model_auto_compares_the_fills(rest: Rest) -> None:
    body = post(rest(), pixel_size_um=PX).json()
    assert body["method"] in auto_candidates(False) and body["uncertainty_b64"] is None
    assert list(body["self_check"]["candidates"]) == auto_candidates(False)
    assert body["heldout_mae_um"] == pytest.approx(body["self_check"]["candidates"][body["method"]])


def test_an_explicit_method_is_checked_alone(rest: Rest) -> None:
    body = post(rest(), pixel_size_um=PX, method="bilinear").json()
    assert body["method"] == "bilinear" and body["self_check"]["chosen_by"] == "request"
    assert list(body["self_check"]["candidates"]) == ["bilinear"]


def test_a_model_with_a_residual_correction_is_checked_fold_by_fold(
    rest: Rest, tmp_path: Path
) -> None:
    params = {"ring_inner_px": 2.0, "ring_outer_px": 4.0, "sigma_px": 3.0, "clip_um": 0.5}
    model = write_tiny_model(
        tmp_path / "post.onnx", extra_meta={"postprocess": {"residual_correction": params}}
    )
    body = post(rest(model=model), pixel_size_um=PX, method="network").json()
    assert body["self_check"]["status"] == "measured" and body["heldout_mae_um"] > 0


@pytest.mark.parametrize("value", ["1", "11", "-1", "2.5", "five", "1e400"])
def test_bad_folds_are_a_422_naming_the_field(rest: Rest, value: str) -> None:
    r = post(rest(), folds=value, method="delaunay")
    assert r.status_code == 422, r.text
    assert r.json()["errors"][0]["field"] == "folds"


@pytest.mark.parametrize("value", [1, 11, True, "5", 2.5])
def test_bad_folds_in_json_are_a_422_naming_the_field(rest: Rest, value: object) -> None:
    image, items = cell_scene()
    body = {"image_b64": base64.b64encode(png(image)).decode(), "contacts": items, "folds": value}
    r = rest().post("/v1/complete", json=body)
    assert r.status_code == 422, r.text
    assert "folds" in json.dumps(r.json()["errors"])


def test_grpc_refuses_bad_folds_naming_the_field(running: Any) -> None:
    r = running()
    for value in (1, 11):
        with pytest.raises(grpc.RpcError) as info:
            r.stub.Complete(complete_request(folds=value, method="delaunay"), timeout=30)
        assert info.value.code() == grpc.StatusCode.INVALID_ARGUMENT
        assert "folds" in info.value.details()


def test_openapi_documents_the_check(rest: Rest) -> None:
    spec = rest().get("/openapi.json").json()
    schemas = spec["components"]["schemas"]
    answer = schemas["CompleteResponse"]["properties"]
    assert {"heldout_mae_um", "heldout_mae_ci_um", "self_check"} <= set(answer)
    check = schemas["SelfCheckOut"]["properties"]
    assert check["status"]["enum"] == ["measured", "withheld", "skipped", "off"]
    assert {"candidates", "sigma_scale", "distance_factor", "chosen_by"} <= set(check)
    folds = schemas["CompleteJSONRequest"]["properties"]["folds"]["anyOf"][0]
    assert (folds["type"], folds["minimum"], folds["maximum"]) == ("integer", 0, 10)
    post_op = spec["paths"]["/v1/complete"]["post"]
    form = post_op["requestBody"]["content"]["multipart/form-data"]["schema"]["properties"]
    assert form["folds"]["type"] == "integer" and form["method"]["enum"][0] == "auto"
    headers = post_op["responses"]["200"]["headers"]
    assert {"X-Heldout-MAE-Um", "X-Heldout-MAE-CI-Um", "X-Heldout-Candidates"} <= set(headers)


def test_the_cli_says_what_the_check_measured(rest: Rest, tiny_model: Path) -> None:
    from celldepth.client.cli_complete import self_check_line
    from celldepth.client.types import DepthResult

    client = rest(model=tiny_model)
    measured = DepthResult.from_rest(post(client, pixel_size_um=PX).json())
    line = self_check_line(measured)
    assert line.startswith(f"held-out MAE {measured.heldout_mae_um:.3f} µm (95 % ")
    assert "method=auto compared network" in line and "delaunay" in line
    off = DepthResult.from_rest(post(client, pixel_size_um=PX, folds="0").json())
    assert self_check_line(off).startswith("no self-check (off); expected MAE")
