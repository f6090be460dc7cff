"""Explicit contract tests of POST /v1/plan, GET /v1/model (short, ?full=true, /v1/model/card),
/healthz, /readyz, /metrics and /openapi.json (DESIGN.md)."""

from __future__ import annotations

import json
from typing import Any

import httpx
import numpy as np
import pytest

from tests.contract import payloads as P
from tests.contract.calls import bundled_model, post_complete

# GET /v1/model without ?full: exactly these fields
SUMMARY = {
    "name",
    "version",
    "sha256",
    "pixel_size_um",
    "tip_diameter_um",
    "methods",
    "default_method",
    "network_available",
    "default_tta",
    "headline_metrics",
}
FULL_ONLY = {"pad_multiple", "inputs", "outputs", "metrics", "metadata"}


@pytest.fixture(scope="module")
def rng() -> np.random.Generator:
    return np.random.default_rng(20240514)


# ----------------------------------------------------------------------------- /v1/plan
@pytest.mark.parametrize("strategy", ["regions", "uniform", "ellipse5"])
def test_plan_targets_inside_image(
    client: httpx.Client, rng: np.random.Generator, strategy: str
) -> None:
    shape = (120, 160)
    image = P.png_bytes(rng, shape)
    resp = client.post(
        "/v1/plan",
        files={"image": ("dish.png", image)},
        data={"count": "25", "strategy": strategy},
    )
    assert resp.status_code == 200, resp.text
    body = resp.json()
    assert body["strategy"] == strategy
    targets = body["targets"]
    assert 1 <= len(targets) <= 25 and body["count"] == len(targets)
    for t in targets:
        assert set(t) >= {"x", "y", "region"}
        assert 0 <= t["x"] < shape[1] and 0 <= t["y"] < shape[0]
        assert all(isinstance(t[k], int) for k in ("x", "y", "region"))
    assert len({(t["x"], t["y"]) for t in targets}) == len(targets)


def test_plan_is_deterministic_under_a_seed(client: httpx.Client, rng: np.random.Generator) -> None:
    image = P.png_bytes(rng, (96, 128))

    def ask() -> list[dict[str, int]]:
        resp = client.post(
            "/v1/plan",
            files={"image": ("dish.png", image)},
            data={"count": "12", "strategy": "uniform", "seed": "3"},
        )
        assert resp.status_code == 200, resp.text
        return list(resp.json()["targets"])

    assert ask() == ask()


def test_plan_application_json(client: httpx.Client, rng: np.random.Generator) -> None:
    image = P.png_bytes(rng, (96, 128))
    resp = client.post(
        "/v1/plan", json={"image_b64": P.b64(image), "count": 10, "strategy": "uniform"}
    )
    assert resp.status_code == 200, resp.text
    assert 1 <= len(resp.json()["targets"]) <= 10


# ----------------------------------------------------------------------------- /v1/model
def test_model_is_the_bundled_one_in_short(client: httpx.Client) -> None:
    resp = client.get("/v1/model")
    assert resp.status_code == 200
    card = resp.json()
    bundled = bundled_model()
    assert set(card) == SUMMARY
    assert (card["name"], card["version"], card["sha256"]) == (
        bundled["name"],
        bundled["version"],
        bundled["sha256"],
    )
    assert card["network_available"] is True
    assert card["methods"] == ["auto", "network", *P.CLASSICAL]
    assert card["default_method"] == "auto"
    assert card["pixel_size_um"] == pytest.approx(bundled["pixel_size_um"])
    assert card["tip_diameter_um"] == pytest.approx(bundled["tip_diameter_um"])
    assert resp.headers["x-model-version"] == card["version"]
    # the headline: the card's test-set MAE of the network, and its ratio to Delaunay
    tests = bundled["test_metrics"]["main"]
    headline = {m["contacts"]: m for m in card["headline_metrics"]}
    assert set(headline) == {int(n) for n in tests} and {50, 300} <= set(headline)
    for count, m in headline.items():
        network = tests[str(count)]["network"]
        assert m["test_set"] == "main"
        assert m["mae_um"] == pytest.approx(network["mae"])
        assert m["mae_vs_delaunay"] == pytest.approx(network["mae_vs_delaunay"])


def test_model_full_card(client: httpx.Client) -> None:
    short = client.get("/v1/model").json()
    full = client.get("/v1/model", params={"full": "true"})
    card = client.get("/v1/model/card")
    assert full.status_code == card.status_code == 200
    assert full.json() == card.json()
    body = card.json()
    assert set(body) == SUMMARY | FULL_ONLY
    assert {k: body[k] for k in SUMMARY} == short
    assert body["inputs"] == ["image", "sparse", "weight", "fill"]
    assert body["outputs"] == ["depth", "uncertainty"]  # the bundled model has the σ head
    assert body["metadata"]["test_metrics"] == bundled_model()["test_metrics"]
    assert body["metrics"]  # the training run's validation metrics
    assert client.get("/v1/model", params={"full": "false"}).json() == short


def test_model_refuses_an_unknown_query_parameter(client: httpx.Client) -> None:
    """A misspelt ?ful=true is an error naming it, not silently the short answer."""
    r = client.get("/v1/model", params={"ful": "true"})
    assert r.status_code == 422
    assert r.headers["content-type"].startswith("application/problem+json")
    assert [e["field"] for e in r.json()["errors"]] == ["ful"]


# ----------------------------------------------------------------------------- probes, metrics
def test_healthz_and_readyz_need_no_token(anon_client: httpx.Client) -> None:
    for path in ("/healthz", "/readyz"):
        resp = anon_client.get(path)
        assert resp.status_code == 200, path
        assert resp.json()["status"] in ("ok", "ready")
    assert anon_client.get("/readyz").json()["status"] == "ready"


def test_metrics_are_prometheus_text(
    client: httpx.Client, anon_client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    image, contacts = scene
    assert (
        post_complete(client, image, P.contacts_json(contacts), method="delaunay").status_code
        == 200
    )
    resp = anon_client.get("/metrics")
    assert resp.status_code == 200
    assert resp.headers["content-type"].startswith("text/plain")
    text = resp.text
    assert "# TYPE celldepth_request_duration_seconds histogram" in text
    requests = [ln for ln in text.splitlines() if ln.startswith("celldepth_requests_total{")]
    assert any('endpoint="/v1/complete"' in ln and 'status="200"' in ln for ln in requests)
    assert "celldepth_stage_duration_seconds_bucket" in text


def test_openapi_documents_every_endpoint_and_error(client: httpx.Client) -> None:
    resp = client.get("/openapi.json")
    assert resp.status_code == 200
    doc = resp.json()
    paths = doc["paths"]
    for path, verb in [
        ("/v1/complete", "post"),
        ("/v1/plan", "post"),
        ("/v1/model", "get"),
        ("/v1/model/card", "get"),
        ("/healthz", "get"),
        ("/readyz", "get"),
        ("/metrics", "get"),
    ]:
        assert verb in paths.get(path, {}), f"{verb.upper()} {path} missing from OpenAPI"
    codes = set(paths["/v1/complete"]["post"]["responses"])
    assert {"200", "400", "401", "406", "408", "413", "415", "422", "429", "503"} <= codes
    codes = set(paths["/v1/plan"]["post"]["responses"])
    assert {"200", "400", "401", "408", "413", "415", "422", "429", "503"} <= codes
    assert {"200", "401", "422"} <= set(paths["/v1/model"]["get"]["responses"])
    assert {"200", "401"} <= set(paths["/v1/model/card"]["get"]["responses"])
    headers = paths["/v1/complete"]["post"]["responses"]["200"]["headers"]
    assert {"X-Pixel-Size-Um", "X-Warnings"} <= set(headers)
    assert {"200", "503"} <= set(paths["/readyz"]["get"]["responses"])
    content = paths["/v1/complete"]["post"]["requestBody"]["content"]
    assert {"multipart/form-data", "application/json"} <= set(content)
    assert json.dumps(doc)  # serializable
