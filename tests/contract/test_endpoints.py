"""Explicit contract tests of POST /v1/complete: every method, input form and response format
(DESIGN.md). The other endpoints are in test_endpoints_meta.py, warnings in test_warnings.py,
errors in test_errors*.py, a server without a model in test_no_model.py. The classical methods
are checked against an exact answer: contacts on a plane, whose linear interpolation is the plane
itself. The server must answer method=network with the bundled model.
"""

from __future__ import annotations

import io
from typing import Any

import httpx
import numpy as np
import pytest
import tifffile

from tests.contract import payloads as P
from tests.contract.calls import bundled_model, complete_ok, depth_of, plane_map, post_complete

ACCEPTS = ("application/json", "application/x-npy", "image/tiff", "image/png")


@pytest.fixture(scope="module")
def rng() -> np.random.Generator:
    return np.random.default_rng(20240513)


# ----------------------------------------------------------------------------- /v1/complete
@pytest.mark.parametrize("method", ["delaunay", "bilinear"])
def test_complete_linear_methods_reproduce_a_plane(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]], method: str
) -> None:
    depth = depth_of(complete_ok(client, scene, method=method))
    assert depth.shape == P.SHAPE and depth.dtype == np.float32
    # delaunay is exact for a plane; "bilinear" of sparse depth is at least exact at the contacts
    if method == "delaunay":
        np.testing.assert_allclose(depth, plane_map(), atol=1e-3)
    pts = np.array([[c["x"], c["y"], c["height_um"]] for c in scene[1]])
    at = depth[pts[:, 1].astype(int), pts[:, 0].astype(int)]
    np.testing.assert_allclose(at, pts[:, 2], atol=2e-2)


def test_complete_nearest_is_exact_at_contacts(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    contacts = scene[1]
    depth = depth_of(complete_ok(client, scene, method="nearest"))
    for c in contacts:
        assert depth[int(c["y"]), int(c["x"])] == pytest.approx(c["height_um"], abs=1e-4)
    # a nearest fill only takes contact values
    heights = np.array([c["height_um"] for c in contacts], np.float32)
    assert np.isin(np.round(depth, 4), np.round(heights, 4)).mean() > 0.99


def test_complete_ellipse_is_finite_and_in_range(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    depth = depth_of(complete_ok(client, scene, method="ellipse"))
    assert depth.shape == P.SHAPE and np.isfinite(depth).all()
    assert depth.min() >= -1.0 and depth.max() <= 50.0


def test_complete_json_answer_fields(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    resp = complete_ok(client, scene, method="delaunay")
    assert resp.headers["content-type"].startswith("application/json")
    body = resp.json()
    assert (body["width"], body["height"]) == (P.SHAPE[1], P.SHAPE[0])
    assert body["units"] == "um" and body["dtype"] == "float32"
    assert body["method"] == "delaunay"
    assert body["contacts_used"] == len(scene[1])
    assert body["contacts_merged"] == 0
    assert set(body["model"]) >= {"name", "version", "sha256"}
    assert body["request_id"] == resp.headers["x-request-id"]
    assert isinstance(body["timings_ms"], dict) and body["timings_ms"]
    assert all(v >= 0 for v in body["timings_ms"].values())
    assert resp.headers["x-model-version"] == bundled_model()["version"]
    # no pixel size sent: the model's was used, said in the header and warned about
    assert float(resp.headers["x-pixel-size-um"]) == body["pixel_size_um"] > 0
    assert [w["code"] for w in body["warnings"]] == ["pixel_size_default"]


@pytest.mark.parametrize("accept", ACCEPTS)
def test_complete_every_representation_gives_the_same_map(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]], accept: str
) -> None:
    resp = complete_ok(client, scene, method="delaunay", accept=accept)
    assert resp.headers["content-type"].split(";")[0] == accept
    # PNG is uint16 nanometres: 0.5 nm rounding
    tol = 6e-4 if accept == "image/png" else 1e-3
    np.testing.assert_allclose(depth_of(resp), plane_map(), atol=tol)


def test_complete_tiff_and_npy_are_float32(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    for accept in ("image/tiff", "application/x-npy"):
        resp = complete_ok(client, scene, method="delaunay", accept=accept)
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
    resp = complete_ok(client, scene, method="delaunay", pixel_size_um="0.1465")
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


@pytest.mark.parametrize("fields", [{"method": "network"}, {"method": "network", "tta": "none"}])
def test_complete_network_answers_with_the_bundled_model(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]], fields: dict[str, str]
) -> None:
    """method=network answers 200 with the bundled model's map (the default, method=auto, is
    test_self_check.py's)."""
    bundled = bundled_model()
    resp = complete_ok(client, scene, form=fields)
    body = resp.json()
    assert body["method"] == "network" == resp.headers["x-method"]
    assert body["model"] == {k: bundled[k] for k in ("name", "version", "sha256")}
    assert resp.headers["x-model-version"] == bundled["version"]
    default_tta = client.get("/v1/model").json()["default_tta"]
    assert body["tta"] == resp.headers["x-tta"] == fields.get("tta", default_tta)
    depth = P.decode_depth_json(body)
    assert depth.shape == P.SHAPE and depth.dtype == np.float32 and np.isfinite(depth).all()
    assert depth.min() >= 0
    # the network keeps the contacts and stays near their plane (a broken model would not)
    pts = np.array([[c["x"], c["y"], c["height_um"]] for c in scene[1]])
    at = depth[pts[:, 1].astype(int), pts[:, 0].astype(int)]
    np.testing.assert_allclose(at, pts[:, 2], atol=0.05)
    assert float(np.abs(depth - plane_map()).mean()) < 1.0


def test_complete_tiff_is_calibrated_in_um(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    """Accept: image/tiff gives an ImageJ TIFF whose pixel size Fiji reads in µm."""
    resp = complete_ok(
        client, scene, method="delaunay", accept="image/tiff", pixel_size_um="0.1465"
    )
    assert resp.headers["x-pixel-size-um"] == "0.1465"
    with tifffile.TiffFile(io.BytesIO(resp.content)) as tif:
        assert tif.is_imagej and tif.imagej_metadata is not None
        assert tif.imagej_metadata["unit"] == "um"
        tags = tif.pages.first.tags
        for name in ("XResolution", "YResolution"):
            pixels, per_um = tags[name].value  # rational: pixels per unit
            assert per_um / pixels == pytest.approx(0.1465)
        assert int(tags["ResolutionUnit"].value) == 1  # NONE: the unit is ImageJ's "um"
        depth = tif.asarray()
    assert depth.dtype == np.float32
    np.testing.assert_allclose(depth, plane_map(), atol=1e-3)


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
