"""Warnings of POST /v1/complete: likely rig-user mistakes answered with the map and a warning
(JSON ``warnings``, header ``X-Warnings`` in every representation), and the pixel size used in
``X-Pixel-Size-Um``. The rules are celldepth.core.warnings'."""

from __future__ import annotations

from typing import Any

import httpx
import numpy as np
import pytest

from celldepth.client.rest import warnings_from_headers
from tests.contract import payloads as P
from tests.contract.calls import complete_ok, depth_of, post_complete, warning_codes

ACCEPTS = ("application/json", "application/x-npy", "image/tiff", "image/png")
PX = 0.293  # µm per pixel of a 20× objective


@pytest.fixture(scope="module")
def rng() -> np.random.Generator:
    return np.random.default_rng(20240601)


def in_um(contacts: list[dict[str, Any]], px: float) -> list[dict[str, Any]]:
    """The contacts with x, y in µm: the mistake of a rig that forgets to divide by px."""
    return [{**c, "x": c["x"] * px, "y": c["y"] * px} for c in contacts]


@pytest.mark.parametrize("accept", ACCEPTS)
def test_a_good_request_has_no_warnings(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]], accept: str
) -> None:
    resp = complete_ok(client, scene, method="delaunay", pixel_size_um=str(PX), accept=accept)
    assert warning_codes(resp) == [] and "x-warnings" not in resp.headers
    assert float(resp.headers["x-pixel-size-um"]) == pytest.approx(PX)


@pytest.mark.parametrize("accept", ACCEPTS)
@pytest.mark.parametrize("method", ["delaunay", "network"])
def test_contacts_in_um_are_warned_about(
    client: httpx.Client,
    scene: tuple[bytes, list[dict[str, Any]]],
    method: str,
    accept: str,
) -> None:
    image, contacts = scene
    resp = post_complete(
        client,
        image,
        P.contacts_json(in_um(contacts, PX)),
        method=method,
        pixel_size_um=str(PX),
        accept=accept,
    )
    assert resp.status_code == 200, resp.text  # a warning, not a refusal
    assert warning_codes(resp) == ["contacts_look_like_um"]
    assert depth_of(resp).shape == P.SHAPE
    message = warnings_from_headers(resp.headers)[0].message  # also on binary answers
    assert "pixels" in message and f"{PX:g} µm/px" in message
    assert "x-expected-mae-um" not in resp.headers  # the input is in doubt
    if accept == "application/json":
        assert resp.json()["warnings"][0]["message"] == message
        assert resp.json()["expected_mae_um"] is None


def test_clustered_contacts_are_warned_about(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    image, _ = scene
    # a 7 × 5 px patch in the middle of the 64 × 48 frame: 1.1 % of its area
    patch: list[dict[str, float | str]] = [
        {"x": float(x), "y": float(y), "height_um": 1.0 + 0.1 * x}
        for x in range(30, 37, 2)
        for y in range(20, 25, 2)
    ]
    resp = post_complete(  # folds=0: 8 contacts are too few for the self-check (its warning)
        client, image, P.contacts_json(patch), method="delaunay", pixel_size_um=str(PX), folds="0"
    )
    assert resp.status_code == 200, resp.text
    assert warning_codes(resp) == ["contacts_clustered"]
    assert "1.1 %" in resp.json()["warnings"][0]["message"]


@pytest.mark.parametrize("accept", ["application/json", "image/tiff"])
def test_missing_pixel_size_is_warned_and_the_default_is_said(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]], accept: str
) -> None:
    default = client.get("/v1/model").json()["pixel_size_um"]
    resp = complete_ok(client, scene, method="delaunay", accept=accept)
    assert warning_codes(resp) == ["pixel_size_default"]
    assert float(resp.headers["x-pixel-size-um"]) == pytest.approx(default)


def test_json_request_warnings_match_multipart(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]]
) -> None:
    image, contacts = scene
    body = {"image_b64": P.b64(image), "contacts": in_um(contacts, PX), "method": "delaunay"}
    resp = client.post("/v1/complete", json=body)
    assert resp.status_code == 200, resp.text
    assert warning_codes(resp) == ["contacts_look_like_um", "pixel_size_default"]
