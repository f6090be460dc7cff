"""REST: formats, negotiation, headers, auth, overload, model card, plan, OpenAPI, metrics."""

from __future__ import annotations

import base64
import io
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tifffile
from fastapi.testclient import TestClient

from celldepth.core import baselines, imageio
from tests.service.conftest import cell_scene, contacts_json, make_image, png

Rest = Callable[..., TestClient]


def post(client: TestClient, image: bytes | None = None, contacts: bytes | None = None, **kw: Any):
    files = {
        "image": ("a.png", png(make_image()) if image is None else image, "image/png"),
        "contacts": (
            "c.json",
            contacts_json() if contacts is None else contacts,
            "application/json",
        ),
    }
    data = kw.pop("data", {"method": "delaunay"})
    return client.post("/v1/complete", files=files, data=data, **kw)


def decode_json_depth(body: dict[str, Any]) -> np.ndarray:
    raw = base64.b64decode(body["depth_b64"])
    return np.frombuffer(raw, "<f4").reshape(body["height"], body["width"])


def test_json_answer_has_the_documented_fields(rest: Rest) -> None:
    r = post(rest(), headers={"X-Request-ID": "rig-42"})
    assert r.status_code == 200, r.text
    body = r.json()
    assert (body["width"], body["height"], body["units"], body["dtype"]) == (
        64,
        48,
        "um",
        "float32",
    )
    assert body["request_id"] == "rig-42" == r.headers["x-request-id"]
    assert r.headers["x-model-version"] == "none"
    assert set(body["model"]) == {"name", "version", "sha256"}
    assert body["contacts_used"] == 4 and body["contacts_merged"] == 0
    assert body["method"] == "delaunay" and "fill" in body["timings_ms"]
    depth = decode_json_depth(body)
    assert depth.shape == (48, 64) and np.isfinite(depth).all()


@pytest.mark.parametrize(
    ("accept", "decode"),
    [
        ("application/x-npy", imageio.decode_npy),
        ("image/tiff", lambda b: tifffile.imread(io.BytesIO(b))),
        ("image/png", imageio.decode_png16),
    ],
)
def test_binary_representations_agree_with_json(rest: Rest, accept: str, decode: Any) -> None:
    client = rest()
    reference = decode_json_depth(post(client).json())
    r = post(client, headers={"Accept": accept})
    assert r.status_code == 200 and r.headers["content-type"].startswith(accept)
    depth = np.asarray(decode(r.content), np.float32)
    atol = 1e-3 if accept == "image/png" else 0.0  # PNG is in whole nanometres
    np.testing.assert_allclose(depth, reference, atol=atol)


def test_accept_wildcards_and_406(rest: Rest) -> None:
    client = rest()
    assert post(client, headers={"Accept": "*/*"}).headers["content-type"] == "application/json"
    got = post(client, headers={"Accept": "text/html;q=1, image/*;q=0.5"}).headers["content-type"]
    assert got == "image/tiff"
    r = post(client, headers={"Accept": "text/html"})
    assert r.status_code == 406 and r.headers["content-type"] == "application/problem+json"
    assert r.json()["errors"][0]["field"] == "Accept"


@pytest.mark.parametrize("q", ["nan", "inf", "-inf", "1e400", "1" * 5000])
def test_accept_q_that_is_no_finite_number_counts_as_zero(rest: Rest, q: str) -> None:
    from celldepth.api.rest.representations import choose

    assert choose(f"image/tiff;q={q}, application/x-npy;q=0.5") == "application/x-npy"
    r = post(rest(), headers={"Accept": f"image/png;q={q}"})
    assert r.status_code == 406 and r.json()["errors"][0]["field"] == "Accept"


def test_json_body_with_image_b64_and_csv_contacts(rest: Rest) -> None:
    csv = "x,y,height_um\n3,4,0\n60,5,2\n30,40,4\n"
    body: dict[str, Any] = {
        "image_b64": base64.b64encode(png(make_image())).decode(),
        "contacts": csv,
        "method": "nearest",
    }
    r = rest().post("/v1/complete", json=body)
    assert r.status_code == 200, r.text
    assert r.json()["method"] == "nearest" and r.json()["contacts_used"] == 3
    body["contacts"] = [{"x": 3, "y": 4, "height_um": 0}, {"x": 60, "y": 5, "height_um": 2}]
    r = rest().post("/v1/complete", json=body)
    assert r.status_code == 422  # two contacts are not enough
    assert r.json()["errors"][0]["field"].startswith("contacts")


def test_ellipse_segments_cells_at_the_form_pixel_size(rest: Rest) -> None:
    """pixel_size_um reaches the ellipse fill's segmentation: the answers for 0.15 and
    0.6 µm/px are the core fill at each scale, and differ."""
    client = rest()
    image, items = cell_scene()
    pts = np.array([[c["x"], c["y"], c["height_um"]] for c in items])
    maps = {}
    for px in (0.15, 0.6):
        data = {"method": "ellipse", "pixel_size_um": str(px)}
        r = post(client, png(image), contacts_json(items), data=data)
        assert r.status_code == 200, r.text
        assert r.json()["pixel_size_um"] == px
        maps[px] = decode_json_depth(r.json())
        expected = baselines.fill("ellipse", pts, image.shape, image, pixel_size_um=px)
        np.testing.assert_allclose(maps[px], expected, atol=1e-6)
    assert not np.allclose(maps[0.15], maps[0.6])


def test_contacts_as_form_field(rest: Rest) -> None:
    files = {"image": ("a.png", png(make_image()), "image/png")}
    data = {"contacts": contacts_json().decode(), "method": "bilinear", "pixel_size_um": "0.293"}
    r = rest().post("/v1/complete", files=files, data=data)
    assert r.status_code == 200, r.text


def test_fastapi_validation_errors_are_problems(rest: Rest) -> None:
    r = rest().post("/v1/complete", json={"image_b64": 5, "contacts": "x"})
    assert r.status_code == 422 and r.headers["content-type"] == "application/problem+json"
    body = r.json()
    assert body["type"].startswith("urn:celldepth:problem:") and body["instance"]
    assert any(e["field"] == "image_b64" for e in body["errors"])


def test_token_required_except_health(rest: Rest) -> None:
    client = rest(api_token="s3cret")
    r = post(client)
    assert r.status_code == 401 and r.headers["www-authenticate"].startswith("Bearer")
    assert post(client, headers={"Authorization": "Bearer wrong"}).status_code == 401
    assert post(client, headers={"Authorization": "Bearer s3cret"}).status_code == 200
    assert client.get("/v1/model").status_code == 401
    for path in ("/healthz", "/readyz", "/metrics"):
        assert client.get(path).status_code == 200


def test_full_queue_answers_429_with_retry_after(rest: Rest) -> None:
    client = rest(queue_size=1, retry_after_s=2.5)
    engine = client.app.state.engine  # type: ignore[attr-defined]
    gate = threading.Event()
    held = engine.submit(lambda timeout, _model: gate.wait(timeout), 10)
    try:
        r = post(client)
        assert r.status_code == 429 and r.headers["retry-after"] == "3"
        assert r.json()["title"] == "Overloaded"
    finally:
        gate.set()
        held.result(5)
    assert post(client).status_code == 200
    rejected = engine.metrics.registry.get_sample_value(
        "celldepth_rejected_total", {"reason": "overloaded"}
    )
    assert rejected == 1  # the refusal before reading the body counts, as gRPC's does


def test_model_card_and_readiness(rest: Rest, tiny_model: Path) -> None:
    client = rest(model=tiny_model)
    card = client.get("/v1/model").json()
    assert card["name"] == "tiny-test" and card["network_available"] is True
    assert card["methods"][:2] == ["auto", "network"] and card["headline_metrics"] == []
    assert card["default_method"] == "auto"
    assert client.get("/v1/model/card").json()["metrics"] == {"mae": 0.1}
    ready = client.get("/readyz").json()
    assert ready["status"] == "ready" and "network" in ready["methods"]
    r = post(client, data={})  # 4 contacts: too few for the self-check, so auto's default
    assert r.status_code == 200 and r.json()["method"] == "network"
    assert r.headers["x-model-version"] == "0.0.1"


def test_no_network_model_is_a_permanent_503(rest: Rest) -> None:
    r = post(rest(), data={"method": "network"})
    assert r.status_code == 503 and "retry-after" not in r.headers
    assert r.json()["title"] == "No network model" and r.json()["errors"][0]["field"] == "method"


def test_readyz_503_while_draining(rest: Rest) -> None:
    client = rest()
    client.app.state.engine.begin_drain()  # type: ignore[attr-defined]
    r = client.get("/readyz")
    assert r.status_code == 503 and r.headers["retry-after"] == "1"


def test_plan_multipart_and_json(rest: Rest) -> None:
    client = rest()
    image = png(make_image(96, 128))
    r = client.post(
        "/v1/plan", files={"image": ("a.png", image)}, data={"count": "12", "strategy": "uniform"}
    )
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["count"] == len(body["targets"]) and 0 < body["count"] <= 12
    r = client.post("/v1/plan", json={"image_b64": base64.b64encode(image).decode(), "count": 0})
    assert r.status_code == 422


def test_openapi_documents_every_error(rest: Rest) -> None:
    spec = rest(api_token="s3cret").get("/openapi.json").json()  # 401 exists with a token
    complete = spec["paths"]["/v1/complete"]["post"]
    assert {"400", "401", "406", "413", "415", "422", "429", "503"} <= set(complete["responses"])
    assert "application/problem+json" in complete["responses"]["422"]["content"]
    assert set(complete["requestBody"]["content"]) == {"multipart/form-data", "application/json"}
    ok = complete["responses"]["200"]["content"]
    assert {"application/json", "application/x-npy", "image/tiff", "image/png"} <= set(ok)
    assert "CompleteJSONRequest" in spec["components"]["schemas"]
    posts = [("/v1/complete", "post"), ("/v1/plan", "post"), ("/v1/admin/model", "post")]
    for path, verb in [*posts, ("/v1/model", "get"), ("/v1/model/card", "get")]:
        codes = set(spec["paths"][path][verb]["responses"])
        assert "421" in codes and ("403" in codes) == (verb == "post"), (path, codes)
    for path in ("/healthz", "/readyz"):  # the probes accept any Host
        assert "421" not in spec["paths"][path]["get"]["responses"]


def test_metrics_count_outcomes_and_stages(rest: Rest) -> None:
    client = rest()
    post(client)
    post(client, image=b"junk")
    text = client.get("/metrics").text
    ok = 'endpoint="/v1/complete",outcome="ok",status="200",transport="rest"} 1.0'
    assert "celldepth_requests_total{" + ok in text
    assert 'outcome="client_error",status="415"' in text
    assert 'celldepth_stage_duration_seconds_count{method="delaunay",stage="fill"} 1.0' in text
