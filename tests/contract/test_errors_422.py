"""422: semantically invalid requests, in RFC 9457 problem+json whose errors[] name the field,
the index (contact number) and the reason (docs/api.md#errors)."""

from __future__ import annotations

import json
from typing import Any

import httpx
import numpy as np
import pytest

from tests.contract import payloads as P
from tests.contract.calls import DELAUNAY, assert_problem, post

# ----------------------------------------------------------------------------- 422
CONTACT_CASES = (
    "nan",
    "outside",
    "negative",
    "height-bounds",
    "string",
    "kind",
    "two",
    "zero",
    "colinear",
)


def _contact_cases(good: list[dict[str, Any]]) -> dict[str, tuple[str, str, int | None]]:
    """name -> (contacts JSON text, field, index) of semantically invalid contacts."""
    nan = [dict(c) for c in good]
    nan[3]["height_um"] = float("nan")
    outside = [dict(c) for c in good]
    outside[4]["x"] = float(P.SHAPE[1] + 10)
    negative = [dict(c) for c in good]
    negative[2]["y"] = -5.0
    too_high = [dict(c) for c in good]
    too_high[6]["height_um"] = 1000.0
    string = [dict(c) for c in good]
    string[1]["x"] = "left"
    kind = [dict(c) for c in good]
    kind[0]["kind"] = "nucleus"
    colinear = [{"x": float(i), "y": float(i), "height_um": 1.0} for i in range(10)]
    return {
        "nan": (json.dumps(nan), "contacts", 3),
        "outside": (json.dumps(outside), "contacts", 4),
        "negative": (json.dumps(negative), "contacts", 2),
        "height-bounds": (json.dumps(too_high), "contacts", 6),
        "string": (json.dumps(string), "contacts", 1),
        "kind": (json.dumps(kind), "contacts", 0),
        "two": (json.dumps(good[:2]), "contacts", None),
        "zero": ("[]", "contacts", None),
        "colinear": (json.dumps(colinear), "contacts", None),
    }


@pytest.mark.parametrize("case", CONTACT_CASES)
def test_422_invalid_contacts(
    client: httpx.Client, image: bytes, good_contacts: list[dict[str, Any]], case: str
) -> None:
    text, field, index = _contact_cases(good_contacts)[case]
    resp = post(client, image, text, DELAUNAY)
    assert_problem(resp, 422, field, index)


@pytest.mark.parametrize(
    ("fields", "name"),
    [
        ({"method": "magic"}, "method"),
        ({"method": "delaunay", "pixel_size_um": "-1"}, "pixel_size_um"),
        ({"method": "delaunay", "pixel_size_um": "abc"}, "pixel_size_um"),
        ({"method": "delaunay", "pixel_size_um": "nan"}, "pixel_size_um"),
    ],
)
def test_422_bad_fields(
    client: httpx.Client,
    image: bytes,
    good_contacts: list[dict[str, Any]],
    fields: dict[str, str],
    name: str,
) -> None:
    assert_problem(post(client, image, P.contacts_json(good_contacts), fields), 422, name)


def test_422_pixel_size_too_large_for_the_network(
    client: httpx.Client, rng: np.random.Generator
) -> None:
    """Resampled to the model's scale the image would exceed max_pixels: 422 on pixel_size_um."""
    if not client.get("/v1/model").json()["network_available"]:
        pytest.skip("no network model on this server")
    shape = (256, 256)
    image = P.png_bytes(rng, shape)
    contacts = P.contacts_json(P.plane_contacts(rng, shape, 20))
    resp = post(client, image, contacts, {"method": "network", "pixel_size_um": "10"})
    assert_problem(resp, 422, "pixel_size_um")


def test_422_missing_parts(
    client: httpx.Client, image: bytes, good_contacts: list[dict[str, Any]]
) -> None:
    resp = client.post(
        "/v1/complete", files={"image": ("a.png", image)}, data={"method": "delaunay"}
    )
    assert_problem(resp, 422, "contacts")
    resp = client.post(
        "/v1/complete", files={"contacts": ("c.json", P.contacts_json(good_contacts))}, data={}
    )
    assert_problem(resp, 422, "image")
    resp = client.post("/v1/complete", json={"contacts": good_contacts})
    assert_problem(resp, 422, "image_b64")


def test_422_one_pixel_image(client: httpx.Client) -> None:
    """A 1×1 image cannot hold 3 distinct contacts: refused for the image or for the contacts."""
    tiny = P.encode(np.zeros((1, 1), np.uint8))
    contacts = [{"x": 0.0, "y": 0.0, "height_um": 1.0}] * 3
    body = assert_problem(post(client, tiny, json.dumps(contacts), DELAUNAY), 422)
    assert {e["field"].split(".")[0] for e in body["errors"]} & {"image", "contacts"}, body


def test_422_plan_bad_fields(client: httpx.Client, image: bytes) -> None:
    files = {"image": ("a.png", image)}
    for data, name in [
        ({"count": "0"}, "count"),
        ({"count": "many"}, "count"),
        ({"count": "5", "strategy": "random-walk"}, "strategy"),
    ]:
        assert_problem(client.post("/v1/plan", files=files, data=data), 422, name)
