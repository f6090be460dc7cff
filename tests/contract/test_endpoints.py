"""Explicit contract tests of every REST endpoint and response format (DESIGN.md, issue 3 §2).

Errors have their own module (test_errors.py). The classical methods are checked against an exact
answer: contacts on a plane, whose linear interpolation is the plane itself.
"""

from __future__ import annotations

import io
import json
from typing import Any

import cv2
import httpx
import numpy as np
import pytest
import tifffile

from tests.contract import payloads as P

CLASSICAL = ("delaunay", "nearest", "bilinear", "ellipse")
ACCEPTS = ("application/json", "application/x-npy", "image/tiff", "image/png")


@pytest.fixture(scope="module")
def rng() -> np.random.Generator:
    return np.random.default_rng(20240513)


@pytest.fixture(scope="module")
def scene(rng: np.random.Generator) -> tuple[bytes, list[dict[str, Any]]]:
    """(PNG bytes, contacts on the reference plane) of SHAPE."""
    return P.png_bytes(rng), P.plane_contacts(rng)


def post_complete(
    client: httpx.Client,
    image: bytes,
    contacts: str,
    *,
    accept: str = "application/json",
    as_file: bool = True,
    filename: str = "contacts.json",
    form: dict[str, str] | None = None,
    **fields: str,
) -> httpx.Response:
    """Multipart POST /v1/complete: image file part; contacts as file part or form field."""
    files: dict[str, Any] = {"image": ("dish.png", image, "application/octet-stream")}
    data = {**(form or {}), **fields}
    if as_file:
        files["contacts"] = (filename, contacts.encode(), "application/octet-stream")
    else:
        data["contacts"] = contacts
    return client.post("/v1/complete", files=files, data=data, headers={"Accept": accept})


def depth_of(resp: httpx.Response) -> np.ndarray:
    """The float32 (H, W) µm map of a 200 answer, whatever its representation."""
    ctype = resp.headers["content-type"].split(";")[0].strip()
    if ctype == "application/json":
        return P.decode_depth_json(resp.json())
    if ctype == "application/x-npy":
        return P.decode_npy(resp.content)
    if ctype == "image/tiff":
        return np.asarray(tifffile.imread(io.BytesIO(resp.content)))
    if ctype == "image/png":
        nm = cv2.imdecode(np.frombuffer(resp.content, np.uint8), cv2.IMREAD_UNCHANGED)
        assert nm is not None and nm.dtype == np.uint16, "PNG answer must be 16-bit (nanometres)"
        return nm.astype(np.float32) / 1000.0
    raise AssertionError(f"unexpected content type {ctype!r}")


def plane_map(shape: tuple[int, int] = P.SHAPE) -> np.ndarray:
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]]
    return P.plane_height(xx, yy)


# ----------------------------------------------------------------------------- /v1/complete
@pytest.mark.parametrize("method", ["delaunay", "bilinear"])
def test_complete_linear_methods_reproduce_a_plane(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]], method: str
) -> None:
    image, contacts = scene
    resp = post_complete(client, image, P.contacts_json(contacts), method=method)
    assert resp.status_code == 200, resp.text
    depth = depth_of(resp)
    assert depth.shape == P.SHAPE and depth.dtype == np.float32
    # delaunay is exact for a plane; "bilinear" of sparse depth is at least exact at the contacts
    if method == "delaunay":
        np.testing.assert_allclose(depth, plane_map(), atol=1e-3)
    pts = np.array([[c["x"], c["y"], c["height_um"]] for c in contacts])
    at = depth[pts[:, 1].astype(int), pts[:, 0].astype(int)]
    np.testing.assert_allclose(at, pts[:, 2], atol=2e-2)


def test_complete_nearest_is_exact_at_contacts(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    image, contacts = scene
    resp = post_complete(client, image, P.contacts_json(contacts), method="nearest")
    assert resp.status_code == 200, resp.text
    depth = depth_of(resp)
    for c in contacts:
        assert depth[int(c["y"]), int(c["x"])] == pytest.approx(c["height_um"], abs=1e-4)
    # a nearest fill only takes contact values
    heights = np.array([c["height_um"] for c in contacts], np.float32)
    assert np.isin(np.round(depth, 4), np.round(heights, 4)).mean() > 0.99


def test_complete_ellipse_is_finite_and_in_range(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    image, contacts = scene
    resp = post_complete(client, image, P.contacts_json(contacts), method="ellipse")
    assert resp.status_code == 200, resp.text
    depth = depth_of(resp)
    assert depth.shape == P.SHAPE and np.isfinite(depth).all()
    assert depth.min() >= -1.0 and depth.max() <= 50.0


def test_complete_json_answer_fields(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    image, contacts = scene
    resp = post_complete(client, image, P.contacts_json(contacts), method="delaunay")
    assert resp.status_code == 200
    assert resp.headers["content-type"].startswith("application/json")
    body = resp.json()
    assert (body["width"], body["height"]) == (P.SHAPE[1], P.SHAPE[0])
    assert body["units"] == "um" and body["dtype"] == "float32"
    assert body["method"] == "delaunay"
    assert body["contacts_used"] == len(contacts)
    assert body["contacts_merged"] == 0
    assert set(body["model"]) >= {"name", "version", "sha256"}
    assert body["request_id"] == resp.headers["x-request-id"]
    assert isinstance(body["timings_ms"], dict) and body["timings_ms"]
    assert all(v >= 0 for v in body["timings_ms"].values())
    assert "x-model-version" in resp.headers


@pytest.mark.parametrize("accept", ACCEPTS)
def test_complete_every_representation_gives_the_same_map(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]], accept: str
) -> None:
    image, contacts = scene
    resp = post_complete(client, image, P.contacts_json(contacts), method="delaunay", accept=accept)
    assert resp.status_code == 200, resp.text
    assert resp.headers["content-type"].split(";")[0] == accept
    # PNG is uint16 nanometres: 0.5 nm rounding
    tol = 6e-4 if accept == "image/png" else 1e-3
    np.testing.assert_allclose(depth_of(resp), plane_map(), atol=tol)


def test_complete_tiff_and_npy_are_float32(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    image, contacts = scene
    for accept in ("image/tiff", "application/x-npy"):
        resp = post_complete(
            client, image, P.contacts_json(contacts), method="delaunay", accept=accept
        )
        assert depth_of(resp).dtype == np.float32, accept


@pytest.mark.parametrize(
    ("as_file", "fmt"), [(True, "json"), (False, "json"), (True, "csv"), (False, "csv")]
)
def test_complete_contacts_as_file_or_field_json_or_csv(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]], as_file: bool, fmt: str
) -> None:
    image, contacts = scene
    text = P.contacts_json(contacts) if fmt == "json" else P.contacts_csv(contacts)
    resp = post_complete(
        client, image, text, as_file=as_file, filename=f"contacts.{fmt}", method="delaunay"
    )
    assert resp.status_code == 200, resp.text
    np.testing.assert_allclose(depth_of(resp), plane_map(), atol=1e-3)


def test_complete_application_json_with_image_b64(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    image, contacts = scene
    for given in (contacts, P.contacts_json(contacts), P.contacts_csv(contacts)):
        body = {"image_b64": P.b64(image), "contacts": given, "method": "delaunay"}
        resp = client.post("/v1/complete", json=body, headers={"Accept": "application/x-npy"})
        assert resp.status_code == 200, resp.text
        np.testing.assert_allclose(depth_of(resp), plane_map(), atol=1e-3)


@pytest.mark.parametrize(
    ("ext", "dtype", "channels"),
    [
        (".png", np.uint8, 0),
        (".png", np.uint16, 0),
        (".png", np.uint8, 3),
        (".png", np.uint8, 4),
        (".tif", np.uint16, 0),
        (".tif", np.uint8, 3),
        (".tif-raw", np.uint16, 0),
        (".tif-raw", np.uint8, 3),
        (".jpg", np.uint8, 0),
        (".bmp", np.uint8, 3),
    ],
)
def test_complete_accepts_image_formats(
    client: httpx.Client, rng: np.random.Generator, ext: str, dtype: type, channels: int
) -> None:
    image = P.encode(P.make_image(rng, P.SHAPE, dtype, channels), ext)
    contacts = P.plane_contacts(rng)
    resp = post_complete(client, image, P.contacts_json(contacts), method="delaunay")
    assert resp.status_code == 200, f"{ext} {np.dtype(dtype)} c={channels}: {resp.text}"
    assert depth_of(resp).shape == P.SHAPE


def test_complete_pixel_size_is_echoed(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    image, contacts = scene
    resp = post_complete(
        client, image, P.contacts_json(contacts), method="delaunay", pixel_size_um="0.1465"
    )
    assert resp.status_code == 200, resp.text
    assert resp.json()["pixel_size_um"] == pytest.approx(0.1465)


def test_complete_duplicates_are_merged_and_reported(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    image, contacts = scene
    doubled = [*contacts, dict(contacts[5])]
    resp = post_complete(client, image, P.contacts_json(doubled), method="delaunay")
    assert resp.status_code == 200, resp.text
    body = resp.json()
    assert body["contacts_merged"] >= 1
    assert body["contacts_used"] == len(contacts)


def test_complete_default_method_is_network_or_documented_503(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    """Until the bundled model exists, method=network answers 503 with a problem naming it."""
    image, contacts = scene
    model = client.get("/v1/model").json()
    for fields in ({}, {"method": "network"}):
        resp = post_complete(client, image, P.contacts_json(contacts), form=fields)
        if model["network_available"]:
            assert resp.status_code == 200, resp.text
            body = resp.json()
            assert body["method"] == "network"
            depth = P.decode_depth_json(body)
            assert depth.shape == P.SHAPE and np.isfinite(depth).all() and depth.min() >= 0
            assert body["model"]["sha256"] == model["sha256"]
        else:
            assert resp.status_code == 503, resp.text
            problem = resp.json()
            assert any(e["field"] == "method" for e in problem["errors"])
            # permanent on this server: no Retry-After, so clients do not retry in vain
            assert "retry-after" not in resp.headers


def test_request_id_is_echoed_or_generated(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    image, contacts = scene
    resp = client.post(
        "/v1/complete",
        files={"image": ("a.png", image), "contacts": ("c.json", P.contacts_json(contacts))},
        data={"method": "delaunay"},
        headers={"X-Request-ID": "rig-7.run-42:0001"},
    )
    assert resp.headers["x-request-id"] == "rig-7.run-42:0001"
    assert resp.json()["request_id"] == "rig-7.run-42:0001"
    generated = client.get("/v1/model").headers["x-request-id"]
    assert generated and generated != "rig-7.run-42:0001"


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
def test_model_card(client: httpx.Client) -> None:
    resp = client.get("/v1/model")
    assert resp.status_code == 200
    card = resp.json()
    assert set(card) >= {
        "name",
        "version",
        "sha256",
        "pixel_size_um",
        "inputs",
        "metrics",
        "methods",
    }
    assert set(CLASSICAL) <= set(card["methods"])
    assert card["pixel_size_um"] > 0
    if card["network_available"]:
        assert "network" in card["methods"]
        assert len(card["sha256"]) == 64
        assert card["inputs"] == ["image", "sparse", "weight", "fill"]
        assert resp.headers["x-model-version"] == card["version"]
    else:
        assert "network" not in card["methods"]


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
        ("/healthz", "get"),
        ("/readyz", "get"),
        ("/metrics", "get"),
    ]:
        assert verb in paths.get(path, {}), f"{verb.upper()} {path} missing from OpenAPI"
    codes = set(paths["/v1/complete"]["post"]["responses"])
    assert {"200", "400", "401", "406", "408", "413", "415", "422", "429", "503"} <= codes
    codes = set(paths["/v1/plan"]["post"]["responses"])
    assert {"200", "400", "401", "408", "413", "415", "422", "429", "503"} <= codes
    assert {"200", "401"} <= set(paths["/v1/model"]["get"]["responses"])
    assert {"200", "503"} <= set(paths["/readyz"]["get"]["responses"])
    content = paths["/v1/complete"]["post"]["requestBody"]["content"]
    assert {"multipart/form-data", "application/json"} <= set(content)
    assert json.dumps(doc)  # serializable
