"""Contract of the self-check on a live server with its model: the default answer (method=auto)
measures its own error on held-out contacts and says so in JSON, in the binary answers'
headers, over gRPC and in the SDK; folds=0 answers without it; bad folds are a 4xx naming the
field. The contacts lie on a plane, which Delaunay interpolates exactly, so on them Delaunay
measures better than the network by far, and auto must answer with it."""

from __future__ import annotations

from typing import Any

import httpx
import pytest

from celldepth.client import DepthClient, InvalidInput
from tests.contract import payloads as P
from tests.contract.calls import assert_problem, complete_ok, post_complete
from tests.contract.conftest import Server


def test_the_default_answer_checks_itself_and_picks_the_better_method(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    resp = complete_ok(client, scene, pixel_size_um="0.293")
    body = resp.json()
    check = body["self_check"]
    assert check["status"] == "measured" and check["chosen_by"] == "auto"
    assert check["folds"] == 5 and check["contacts_scored"] == len(scene[1])
    candidates = check["candidates"]
    assert set(candidates) >= {"network", "delaunay"}
    assert candidates["delaunay"] < candidates["network"]  # a plane: Delaunay is exact
    assert body["method"] == "delaunay" == resp.headers["x-method"]
    assert body["heldout_mae_um"] == pytest.approx(candidates["delaunay"])
    low, high = body["heldout_mae_ci_um"]
    assert low <= body["heldout_mae_um"] <= high
    assert "folds" in body["timings_ms"] and "folds;dur=" in resp.headers["server-timing"]


@pytest.mark.parametrize("accept", ["application/x-npy", "image/tiff", "application/x-npz"])
def test_binary_answers_carry_the_held_out_error(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]], accept: str
) -> None:
    body = complete_ok(client, scene, method="network", pixel_size_um="0.293").json()
    resp = complete_ok(client, scene, method="network", pixel_size_um="0.293", accept=accept)
    assert float(resp.headers["x-heldout-mae-um"]) == pytest.approx(body["heldout_mae_um"], 1e-5)
    low, high = (float(v) for v in resp.headers["x-heldout-mae-ci-um"].split(","))
    assert (low, high) == pytest.approx(tuple(body["heldout_mae_ci_um"]), rel=1e-5)
    assert resp.headers["x-self-check"] == "measured" and resp.headers["x-method"] == "network"
    assert resp.headers["x-heldout-candidates"].startswith("network=")


def test_grpc_and_the_sdk_carry_the_check(
    server: Server, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    image, contacts = scene
    results = {}
    for url, transport in ((server.base_url, "rest"), (server.grpc_target, "grpc")):
        with DepthClient(url, transport=transport, token=server.token) as sdk:  # type: ignore[arg-type]
            results[transport] = sdk.complete(image, contacts, pixel_size_um=0.293)
    rest, grpc = results["rest"], results["grpc"]
    assert rest.heldout_mae_um is not None and grpc.heldout_mae_um is not None
    assert grpc.heldout_mae_um == pytest.approx(rest.heldout_mae_um)
    assert grpc.heldout_mae_ci_um == pytest.approx(rest.heldout_mae_ci_um)
    assert grpc.self_check == rest.self_check and rest.self_check.status == "measured"
    assert grpc.method == rest.method == "delaunay"


def test_folds_zero_answers_without_the_check(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    resp = complete_ok(client, scene, method="network", folds="0", pixel_size_um="0.293")
    body = resp.json()
    assert body["self_check"]["status"] == "off" and body["heldout_mae_um"] is None
    assert "x-heldout-mae-um" not in resp.headers and resp.headers["x-self-check"] == "off"
    assert body["expected_mae_um"] > 0  # the mean of σ, as without the check


def test_bad_folds_are_refused_naming_the_field(
    client: httpx.Client, server: Server, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    image, contacts = scene
    for value in ("1", "11", "x"):
        resp = post_complete(client, image, P.contacts_json(contacts), folds=value)
        assert_problem(resp, 422, "folds")
    sdk = DepthClient(server.grpc_target, transport="grpc", token=server.token, retries=0)
    with sdk, pytest.raises(InvalidInput) as info:
        sdk.complete(image, contacts, folds=1)
    assert info.value.errors[0].field == "folds"


def test_the_schema_documents_the_check(client: httpx.Client) -> None:
    spec = client.get("/openapi.json").json()
    answer = spec["components"]["schemas"]["CompleteResponse"]["properties"]
    assert {"heldout_mae_um", "heldout_mae_ci_um", "self_check"} <= set(answer)
    headers = spec["paths"]["/v1/complete"]["post"]["responses"]["200"]["headers"]
    assert {"X-Heldout-MAE-Um", "X-Self-Check"} <= set(headers)
