"""``method=edge-aware`` through the transports: the REST endpoint (multipart and JSON) and
gRPC answer the core fill (celldepth.core.edge_fill) of the request's image and contacts."""

from __future__ import annotations

import base64
from collections.abc import Callable
from typing import Any

import numpy as np
from fastapi.testclient import TestClient

from celldepth.core import augment, baselines
from tests.service.conftest import cell_scene, contacts_json, pb2, png

PX = 0.293


def _depth(body: dict[str, Any]) -> np.ndarray:
    raw = base64.b64decode(body["depth_b64"])
    return np.frombuffer(raw, "<f4").reshape(body["height"], body["width"])


def _expected() -> tuple[np.ndarray, np.ndarray, list[dict[str, Any]]]:
    """(the core edge-aware fill of the cell scene, its image, its contacts)."""
    image, items = cell_scene()
    pts = np.array([[c["x"], c["y"], c["height_um"]] for c in items])
    return baselines.fill("edge-aware", pts, image.shape, image, pixel_size_um=PX), image, items


def test_rest_multipart_answers_the_core_fill(rest: Callable[..., TestClient]) -> None:
    expected, image, items = _expected()
    files = {
        "image": ("a.png", png(image), "image/png"),
        "contacts": ("c.json", contacts_json(items), "application/json"),
    }
    data = {"method": "Edge-Aware", "pixel_size_um": str(PX)}  # names are case-insensitive
    r = rest().post("/v1/complete", files=files, data=data)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["method"] == "edge-aware" and "fill" in body["timings_ms"]
    assert body["uncertainty_b64"] is None and body["tta"] == "none"
    depth = _depth(body)
    np.testing.assert_allclose(depth, expected, atol=1e-6)
    pts = np.array([[c["x"], c["y"], c["height_um"]] for c in items])
    assert not np.allclose(depth, augment.global_fill(pts, image.shape), atol=0.05)


def test_rest_json_body_and_the_model_card(rest: Callable[..., TestClient]) -> None:
    expected, image, items = _expected()
    client = rest()
    body = {"image_b64": base64.b64encode(png(image)).decode(), "contacts": items}
    r = client.post("/v1/complete", json={**body, "method": "edge-aware"})
    assert r.status_code == 200, r.text
    np.testing.assert_allclose(_depth(r.json()), expected, atol=1e-6)
    assert "edge-aware" in client.get("/v1/model").json()["methods"]


def test_grpc_answers_the_core_fill(running: Any) -> None:
    r = running()
    image, items = cell_scene()
    contacts = [pb2.Contact(x=c["x"], y=c["y"], height_um=c["height_um"]) for c in items]
    req = pb2.CompleteRequest(image=png(image), contacts=contacts, method="edge-aware")
    answer = r.stub.Complete(req, timeout=60)
    assert answer.method == "edge-aware"
    depth = np.frombuffer(answer.depth, "<f4").reshape(answer.height, answer.width)
    np.testing.assert_allclose(depth, _expected()[0], atol=1e-6)
