"""A server started without its model (``CELLDEPTH_MODEL`` names a missing file): method=network
answers the documented 503 (permanent, no Retry-After, naming ``method``), the classical methods
answer 200, and /v1/model and /readyz say which methods there are.

This starts its own ``celldepth serve`` subprocess (never the server under test, which must have
the bundled model), so it is not part of the ``contract`` run against a container.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import httpx
import numpy as np
import pytest

from tests.contract import payloads as P
from tests.contract.calls import assert_problem, complete_ok, depth_of, plane_map, post_complete
from tests.contract.conftest import subprocess_server


@pytest.fixture(scope="module")
def bare(tmp_path_factory: pytest.TempPathFactory) -> Iterator[httpx.Client]:
    """An authenticated client of a subprocess server whose model file does not exist."""
    missing = tmp_path_factory.mktemp("no-model") / "missing.onnx"
    with (
        subprocess_server({"CELLDEPTH_MODEL": str(missing)}) as started,
        httpx.Client(base_url=started.base_url, headers=started.auth_headers, timeout=60.0) as c,
    ):
        yield c


@pytest.fixture(scope="module")
def scene() -> tuple[bytes, list[dict[str, Any]]]:
    rng = np.random.default_rng(20240602)
    return P.png_bytes(rng), P.plane_contacts(rng)


def test_network_is_a_documented_permanent_503(
    bare: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    image, contacts = scene
    resp = post_complete(bare, image, P.contacts_json(contacts), method="network")
    problem = assert_problem(resp, 503, "method")
    assert problem["title"] == "No network model"
    assert "retry-after" not in resp.headers  # permanent here: clients must not retry


@pytest.mark.parametrize("method", P.CLASSICAL)
def test_classical_methods_answer(
    bare: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]], method: str
) -> None:
    resp = complete_ok(bare, scene, method=method)
    depth = depth_of(resp)
    assert depth.shape == P.SHAPE and np.isfinite(depth).all()
    if method == "delaunay":
        np.testing.assert_allclose(depth, plane_map(), atol=1e-3)
    assert resp.json()["model"]["name"] == "none"


def test_the_default_compares_the_fills(
    bare: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    body = complete_ok(bare, scene).json()  # method=auto without the network: Delaunay's
    assert body["method"] == "delaunay" and body["self_check"]["status"] == "measured"
    assert list(body["self_check"]["candidates"]) == ["delaunay"]


def test_model_and_readiness_say_there_is_no_network(bare: httpx.Client) -> None:
    card = bare.get("/v1/model").json()
    assert card["network_available"] is False and card["name"] == "none"
    assert card["methods"] == ["auto", *P.CLASSICAL] and card["headline_metrics"] == []
    assert card["default_method"] == "auto"
    assert bare.get("/v1/model/card").json()["metadata"] == {}
    ready = bare.get("/readyz")
    assert ready.status_code == 200
    assert ready.json()["network_available"] is False
