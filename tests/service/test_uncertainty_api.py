"""Uncertainty and next-best contacts through every transport: REST JSON and npz, gRPC, the
SDK, the CLI; classical methods say "none"; the answer-size bound; strategy next."""

from __future__ import annotations

import argparse
import base64
import io
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tifffile
from fastapi.testclient import TestClient
from scipy.spatial.distance import cdist, pdist

from celldepth.client import DepthClient
from celldepth.client.cli_complete import add_arguments as complete_args
from celldepth.client.cli_complete import run as complete_run
from celldepth.client.cli_plan import add_arguments as plan_args
from celldepth.client.cli_plan import run as plan_run
from celldepth.core import planner
from tests.service.conftest import CONTACTS, Live, complete_request, make_image, pb2, png

Rest = Callable[..., TestClient]
IMAGE = make_image(96, 128, seed=2)
TAKEN = [
    {"x": 5.0, "y": 5.0, "height_um": 0.0},
    {"x": 120.0, "y": 10.0, "height_um": 1.0},
    {"x": 60.0, "y": 50.0, "height_um": 3.0},
    {"x": 10.0, "y": 90.0, "height_um": 0.5},
]


def post(client: TestClient, method: str, accept: str = "application/json") -> Any:
    files = {
        "image": ("a.png", png(make_image()), "image/png"),
        "contacts": ("c.json", json.dumps(CONTACTS).encode(), "application/json"),
    }
    return client.post(
        "/v1/complete", files=files, data={"method": method}, headers={"Accept": accept}
    )


def b64_map(text: str, body: dict[str, Any]) -> np.ndarray:
    return np.frombuffer(base64.b64decode(text), "<f4").reshape(body["height"], body["width"])


def test_rest_json_carries_uncertainty_for_the_network_only(rest: Rest, tiny_model: Path) -> None:
    client = rest(model=tiny_model)
    r = post(client, "network")
    assert r.status_code == 200, r.text
    body = r.json()
    sigma = b64_map(body["uncertainty_b64"], body)
    assert body["uncertainty_source"] == "ensemble-spread" == r.headers["x-uncertainty-source"]
    assert body["expected_mae_um"] == pytest.approx(float(sigma.mean()), rel=1e-5)
    assert float(r.headers["x-expected-mae-um"]) == pytest.approx(body["expected_mae_um"], 1e-5)
    at_contact = sigma[int(CONTACTS[0]["y"]), int(CONTACTS[0]["x"])]
    assert at_contact < 0.01 < float(sigma[47, 0])  # pinned at a contact, larger far away
    classical = post(client, "delaunay").json()
    assert classical["uncertainty_b64"] is None and classical["uncertainty_source"] == "none"
    assert classical["expected_mae_um"] is None
    assert post(client, "delaunay").headers["x-uncertainty-source"] == "none"


def test_npz_answer_has_depth_and_uncertainty(rest: Rest, tiny_model: Path) -> None:
    client = rest(model=tiny_model)
    body = post(client, "network").json()
    r = post(client, "network", "application/x-npz")
    assert r.status_code == 200 and r.headers["content-type"] == "application/x-npz"
    with np.load(io.BytesIO(r.content)) as npz:
        assert sorted(npz.files) == ["depth", "uncertainty"]
        assert npz["depth"].dtype == np.float32 and npz["depth"].shape == (48, 64)
        np.testing.assert_array_equal(npz["depth"], b64_map(body["depth_b64"], body))
        np.testing.assert_array_equal(npz["uncertainty"], b64_map(body["uncertainty_b64"], body))
    with np.load(io.BytesIO(post(client, "nearest", "application/x-npz").content)) as npz:
        assert npz.files == ["depth"]


def test_uncertainty_is_omitted_when_two_maps_exceed_the_answer_limit(
    rest: Rest, tiny_model: Path
) -> None:
    body = post(rest(model=tiny_model, grpc_max_message_bytes=16384), "network").json()
    assert body["uncertainty_b64"] is None and body["uncertainty_source"] == "none"
    assert "uncertainty_omitted" in [w["code"] for w in body["warnings"]]
    assert body["depth_b64"]


def test_grpc_complete_carries_the_new_fields(running: Any, tiny_model: Path) -> None:
    r = running(model=tiny_model)
    answer = r.stub.Complete(complete_request(), timeout=30)
    sigma = np.frombuffer(answer.uncertainty, "<f4").reshape(answer.height, answer.width)
    assert answer.uncertainty_source == "ensemble-spread" and answer.HasField("expected_mae_um")
    assert answer.expected_mae_um == pytest.approx(float(sigma.mean()), rel=1e-5)
    classical = r.stub.Complete(complete_request(method="delaunay"), timeout=30)
    assert classical.uncertainty == b"" and classical.uncertainty_source == "none"
    assert not classical.HasField("expected_mae_um")


def test_sdk_and_cli_carry_uncertainty_on_both_transports(
    live_factory: Callable[..., Live], tiny_model: Path, tmp_path: Path
) -> None:
    live = live_factory(model=tiny_model)
    results = []
    for url, transport in ((live.http_url, "rest"), (live.grpc_target, "grpc")):
        with DepthClient(url, transport=transport) as client:  # type: ignore[arg-type]
            results.append(client.complete(make_image(), CONTACTS))
            classical = client.complete(make_image(), CONTACTS, method="bilinear")
            assert classical.uncertainty is None and classical.expected_mae_um is None
    rest_r, grpc_r = results
    assert rest_r.uncertainty is not None and grpc_r.uncertainty is not None
    np.testing.assert_array_equal(rest_r.uncertainty, grpc_r.uncertainty)
    assert rest_r.uncertainty_source == grpc_r.uncertainty_source == "ensemble-spread"
    assert rest_r.expected_mae_um == pytest.approx(grpc_r.expected_mae_um, rel=1e-6)
    image, contacts = tmp_path / "a.png", tmp_path / "c.json"
    image.write_bytes(png(make_image()))
    contacts.write_text(json.dumps(CONTACTS))
    parser = argparse.ArgumentParser()
    complete_args(parser)
    out, unc = tmp_path / "d.tif", tmp_path / "u.tif"
    argv = [str(image), str(contacts), "--url", live.http_url, "-o", str(out)]
    assert complete_run(parser.parse_args([*argv, "--uncertainty", str(unc)])) == 0
    np.testing.assert_array_equal(tifffile.imread(unc), rest_r.uncertainty)
    again = [str(image), str(contacts), "--url", live.http_url, "-o", str(tmp_path / "e.tif")]
    classical_args = [*again, "--method", "nearest", "--uncertainty", str(tmp_path / "v.tif")]
    assert complete_run(parser.parse_args(classical_args)) == 1  # depth written, σ cannot be
    assert (tmp_path / "e.tif").exists() and not (tmp_path / "v.tif").exists()


def _check_next(targets: list[Any], count: int) -> None:
    pts = np.array([[t.x, t.y] for t in targets], float)
    taken = np.array([[c["x"], c["y"]] for c in TAKEN])
    spacing = planner.min_spacing_px(tip_diameter_um=0.5, pixel_size_um=0.293)  # the card's
    assert len(pts) == count and pdist(pts).min() >= spacing
    assert cdist(pts, taken).min() >= spacing


def test_rest_plan_next_needs_contacts_and_respects_the_spacing(
    rest: Rest, tiny_model: Path
) -> None:
    client = rest(model=tiny_model)
    files = {"image": ("a.png", png(IMAGE), "image/png")}
    data = {"strategy": "next", "count": "6"}
    missing = client.post("/v1/plan", files=files, data=data)
    assert missing.status_code == 422 and missing.json()["errors"][0]["field"] == "contacts"
    files["contacts"] = ("c.json", json.dumps(TAKEN).encode(), "application/json")
    r = client.post("/v1/plan", files=files, data=data)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["strategy"] == "next" and body["count"] == 6 and body["expected_mae_um"] > 0
    _check_next([argparse.Namespace(**t) for t in body["targets"]], 6)
    payload = {"image_b64": base64.b64encode(png(IMAGE)).decode(), "strategy": "next"}
    as_json = client.post("/v1/plan", json={**payload, "count": 6, "contacts": TAKEN})
    assert as_json.json()["targets"] == body["targets"]
    no_model = rest().post("/v1/plan", files=files, data=data)
    assert no_model.status_code == 503 and no_model.json()["errors"][0]["field"] == "strategy"
    regions = client.post("/v1/plan", files=files, data={"strategy": "regions", "count": "6"})
    assert regions.status_code == 200 and regions.json()["expected_mae_um"] is None


def test_grpc_sdk_and_cli_plan_next(
    live_factory: Callable[..., Live], tiny_model: Path, tmp_path: Path
) -> None:
    live = live_factory(model=tiny_model)
    with DepthClient(live.grpc_target, transport="grpc") as client:
        grpc_targets = client.plan_next(IMAGE, TAKEN, 5)
    with DepthClient(live.http_url) as client:
        rest_targets = client.plan_next(IMAGE, TAKEN, 5)
    _check_next(grpc_targets, 5)
    assert grpc_targets == rest_targets
    image, taken = tmp_path / "a.png", tmp_path / "taken.csv"
    image.write_bytes(png(IMAGE))
    taken.write_text(
        "x,y,height_um\n" + "".join(f"{c['x']},{c['y']},{c['height_um']}\n" for c in TAKEN)
    )
    parser = argparse.ArgumentParser()
    plan_args(parser)
    out = tmp_path / "next.csv"
    argv = [
        str(image),
        "--next",
        str(taken),
        "--count",
        "5",
        "--url",
        live.http_url,
        "-o",
        str(out),
    ]
    assert plan_run(parser.parse_args(argv)) == 0
    rows = out.read_text().strip().splitlines()
    assert rows[0] == "x,y,region"
    assert rows[1:] == [f"{t.x},{t.y},{t.region}" for t in rest_targets]


def test_grpc_plan_next_without_contacts_names_the_field(running: Any, tiny_model: Path) -> None:
    import grpc

    r = running(model=tiny_model)
    req = pb2.PlanRequest(image=png(IMAGE), count=4, strategy="next")
    with pytest.raises(grpc.RpcError) as info:
        r.stub.Plan(req, timeout=30)
    assert info.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "contacts" in info.value.details()
    req.contacts.extend(pb2.Contact(x=c["x"], y=c["y"], height_um=c["height_um"]) for c in TAKEN)
    answer = r.stub.Plan(req, timeout=30)
    assert len(answer.targets) == 4 and answer.HasField("expected_mae_um")
