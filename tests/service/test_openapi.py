"""/openapi.json describes the server as configured: bearer security (and 401) only with a
token; without one the admin route is described as switched off (403)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
from fastapi.testclient import TestClient

Rest = Callable[..., TestClient]
GUARDED = [
    ("/v1/complete", "post"),
    ("/v1/plan", "post"),
    ("/v1/model", "get"),
    ("/v1/model/card", "get"),
    ("/v1/admin/model", "post"),
]
OPEN = [("/healthz", "get"), ("/readyz", "get"), ("/metrics", "get")]
ADMIN_BODY = {"path": "/nonexistent/model.onnx"}


def spec_of(client: TestClient) -> dict[str, Any]:
    resp = client.get("/openapi.json")
    assert resp.status_code == 200
    spec: dict[str, Any] = resp.json()
    return spec


def test_with_a_token_every_v1_route_declares_bearer_security(rest: Rest) -> None:
    spec = spec_of(rest(api_token="s3cret"))
    schemes = spec["components"]["securitySchemes"]
    assert [s["scheme"] for s in schemes.values()] == ["bearer"]
    for path, verb in GUARDED:
        operation = spec["paths"][path][verb]
        assert operation["security"] == [{name: []} for name in schemes], path
        assert "401" in operation["responses"], path
    for path, verb in OPEN:
        assert "security" not in spec["paths"][path][verb], path
    admin = spec["paths"]["/v1/admin/model"]["post"]["responses"]
    assert {"200", "401", "403", "409", "422"} <= set(admin)


def test_without_a_token_no_route_declares_security_or_401(rest: Rest) -> None:
    client = rest()
    spec = spec_of(client)
    assert "securitySchemes" not in spec.get("components", {})
    for path, verb in GUARDED + OPEN:
        operation = spec["paths"][path][verb]
        assert "security" not in operation and "401" not in operation["responses"], path
    assert client.get("/v1/model").status_code == 200  # as the schema says


@pytest.mark.parametrize("headers", [{}, {"Authorization": "Bearer anything"}])
def test_without_a_token_the_admin_route_is_described_as_off(
    rest: Rest, headers: dict[str, str]
) -> None:
    client = rest()
    operation = spec_of(client)["paths"]["/v1/admin/model"]["post"]
    assert set(operation["responses"]) == {"403", "413", "421"}
    assert "CELLDEPTH_API_TOKEN" in operation["description"]
    resp = client.post("/v1/admin/model", json=ADMIN_BODY, headers=headers)
    assert resp.status_code == 403 and resp.headers["content-type"] == "application/problem+json"


def test_plan_schemas_state_what_the_server_checks(rest: Rest) -> None:
    """Both plan forms: strategy next requires contacts; seed < 2**63 as exclusiveMaximum (a
    validator comparing doubles lets 2**63 pass ``maximum: 2**63 - 1``); part types named."""
    spec = spec_of(rest())
    multipart = spec["paths"]["/v1/plan"]["post"]["requestBody"]["content"]["multipart/form-data"]
    forms = [multipart["schema"], spec["components"]["schemas"]["PlanJSONRequest"]]
    for form in forms:
        assert form["then"] == {"required": ["contacts"]}, form
        assert form["if"]["properties"]["strategy"] == {"const": "next"}, form
        seed = form["properties"]["seed"]
        assert seed["exclusiveMaximum"] == 2**63 and "maximum" not in seed, seed
        assert float(seed["exclusiveMaximum"]) == seed["exclusiveMaximum"]
    assert forms[0]["properties"]["count"]["maximum"] == 20_000
    assert "image/png" in multipart["encoding"]["image"]["contentType"]
    complete = spec["paths"]["/v1/complete"]["post"]["requestBody"]["content"]
    assert "text/csv" in complete["multipart/form-data"]["encoding"]["contacts"]["contentType"]
