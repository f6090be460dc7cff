"""Every documented error code of the REST API, in RFC 9457 problem+json with errors[] naming
field, index and reason (issue 3 §2 and §8). Each bad request is followed by a good one elsewhere
in the run, so a server that falls over shows up as later failures."""

from __future__ import annotations

import concurrent.futures
import json
import socket
from typing import Any
from urllib.parse import urlsplit

import httpx
import numpy as np
import pytest

from tests.contract import payloads as P
from tests.contract.conftest import Server

DELAUNAY = {"method": "delaunay"}
PROBLEM_KEYS = {"type", "title", "status", "detail", "instance", "errors"}


def assert_problem(
    resp: httpx.Response, status: int, field: str | None = None, index: int | None = None
) -> dict[str, Any]:
    """Assert an RFC 9457 answer of ``status``; if given, an error naming ``field`` (and index)."""
    assert resp.status_code == status, (
        f"expected {status}, got {resp.status_code}: {resp.text[:500]}"
    )
    assert resp.headers["content-type"].split(";")[0] == "application/problem+json"
    body = resp.json()
    assert set(body) >= PROBLEM_KEYS, body
    assert body["status"] == status
    assert body["type"] and body["title"] and body["detail"]
    assert resp.headers.get("x-request-id")
    for err in body["errors"]:
        assert set(err) >= {"field", "index", "reason"} and err["reason"]
    if field is not None:
        named = [
            e for e in body["errors"] if e["field"] == field or e["field"].startswith(field + ".")
        ]
        assert named, f"no error names {field!r}: {body['errors']}"
        if index is not None:
            assert any(e["index"] == index for e in named), body["errors"]
    return dict(body)


@pytest.fixture(scope="module")
def rng() -> np.random.Generator:
    return np.random.default_rng(7)


@pytest.fixture(scope="module")
def image(rng: np.random.Generator) -> bytes:
    return P.png_bytes(rng)


@pytest.fixture(scope="module")
def good_contacts(rng: np.random.Generator) -> list[dict[str, Any]]:
    return P.plane_contacts(rng)


def post(
    client: httpx.Client,
    image: bytes,
    contacts: str | bytes,
    fields: dict[str, str] | None = None,
    headers: dict[str, str] | None = None,
) -> httpx.Response:
    """Multipart POST /v1/complete with the image and contacts as file parts."""
    files = {"image": ("dish.png", image), "contacts": ("contacts.json", contacts)}
    return client.post("/v1/complete", files=files, data=fields or {}, headers=headers or {})


# ----------------------------------------------------------------------------- 400
@pytest.mark.parametrize(
    "bad_image",
    [b"", b"not an image at all", b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", "truncated"],
    ids=["empty", "garbage", "png-signature-only", "truncated"],
)
def test_400_corrupt_image(
    client: httpx.Client, image: bytes, good_contacts: list[dict[str, Any]], bad_image: bytes | str
) -> None:
    data = image[: len(image) // 2] if bad_image == "truncated" else bad_image
    assert isinstance(data, bytes)
    resp = post(client, data, P.contacts_json(good_contacts), DELAUNAY)
    assert resp.status_code in (400, 415), resp.text
    assert_problem(resp, resp.status_code, "image")


@pytest.mark.parametrize(
    "text",
    ['[{"x": 1', '{"x": 1}', "x,y\n1,2\n", "\xff\xfe"],
    ids=["json", "object", "csv", "bytes"],
)
def test_400_malformed_contacts(client: httpx.Client, image: bytes, text: str) -> None:
    raw = text.encode("latin-1")
    resp = post(client, image, raw, DELAUNAY)
    assert_problem(resp, 400, "contacts")


def test_400_json_body_not_json(client: httpx.Client) -> None:
    resp = client.post(
        "/v1/complete", content=b"{not json", headers={"Content-Type": "application/json"}
    )
    assert_problem(resp, 400)


def test_400_image_b64_not_base64(
    client: httpx.Client, good_contacts: list[dict[str, Any]]
) -> None:
    body = {"image_b64": "***", "contacts": good_contacts, "method": "delaunay"}
    assert_problem(client.post("/v1/complete", json=body), 400, "image_b64")


# ----------------------------------------------------------------------------- 401
def test_401_without_or_with_wrong_token(
    server: Server, anon_client: httpx.Client, image: bytes, good_contacts: list[dict[str, Any]]
) -> None:
    if server.token is None:
        pytest.skip("server runs without CELLDEPTH_API_TOKEN")
    for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": "Basic dXNlcjpwdw=="}):
        resp = post(anon_client, image, P.contacts_json(good_contacts), DELAUNAY, headers)
        assert_problem(resp, 401)
        assert resp.headers["www-authenticate"].lower().startswith("bearer")
        assert_problem(anon_client.get("/v1/model", headers=headers), 401)
        assert_problem(
            anon_client.post("/v1/plan", files={"image": ("a.png", image)}, headers=headers), 401
        )
    assert anon_client.get("/metrics").status_code == 200


# ----------------------------------------------------------------------------- 406, 415
def test_406_unsupported_accept(
    client: httpx.Client, image: bytes, good_contacts: list[dict[str, Any]]
) -> None:
    resp = post(client, image, P.contacts_json(good_contacts), DELAUNAY, {"Accept": "text/html"})
    assert_problem(resp, 406, "Accept")


def test_415_wrong_content_type(client: httpx.Client, image: bytes) -> None:
    for ctype in ("text/plain", "image/png", "application/x-www-form-urlencoded"):
        resp = client.post("/v1/complete", content=image, headers={"Content-Type": ctype})
        assert_problem(resp, 415)
    resp = client.post("/v1/plan", content=image, headers={"Content-Type": "image/png"})
    assert_problem(resp, 415)


def test_415_or_400_unsupported_image_format(
    client: httpx.Client, good_contacts: list[dict[str, Any]]
) -> None:
    gif = (
        b"GIF89a\x01\x00\x01\x00\x80\x00\x00\x00\x00\x00\xff\xff\xff!\xf9\x04\x01\x00\x00\x00\x00,"
    )
    gif += b"\x00\x00\x00\x00\x01\x00\x01\x00\x00\x02\x02D\x01\x00;"
    resp = post(client, gif, P.contacts_json(good_contacts), DELAUNAY)
    assert resp.status_code in (400, 415), resp.text
    assert_problem(resp, resp.status_code, "image")


# ----------------------------------------------------------------------------- 408
def test_408_stalled_upload(server: Server) -> None:
    """A client that stops sending mid-body gets 408 after the body timeout, not a hung worker."""
    if server.body_timeout_s > 5:
        pytest.skip("body timeout too long to wait for (set CELLDEPTH_BODY_TIMEOUT_S <= 5)")
    url = urlsplit(server.base_url)
    auth = "".join(f"{k}: {v}\r\n" for k, v in server.auth_headers.items())
    head = (
        f"POST /v1/complete HTTP/1.1\r\nHost: {url.netloc}\r\n{auth}"
        "Content-Type: application/json\r\nContent-Length: 100000\r\n\r\n"
    )
    with socket.create_connection(
        (url.hostname, url.port or 80), timeout=server.body_timeout_s + 20
    ) as sock:
        sock.sendall(head.encode() + b'{"image_b64": "')
        answer = b""
        while b"\r\n\r\n" not in answer or len(answer) < 64:
            chunk = sock.recv(65536)
            if not chunk:
                break
            answer += chunk
    status_line, _, rest = answer.partition(b"\r\n")
    assert status_line.split()[1] == b"408", answer[:300]
    assert b"application/problem+json" in rest.lower()


# ----------------------------------------------------------------------------- 413
def test_413_body_over_limit(
    server: Server, client: httpx.Client, good_contacts: list[dict[str, Any]]
) -> None:
    big = b"\x00" * (server.max_body_bytes + 1024)
    # declared by Content-Length
    resp = post(client, big, P.contacts_json(good_contacts), DELAUNAY)
    assert_problem(resp, 413)

    # streamed without Content-Length (chunked): the limit must hold while reading
    def chunks() -> Any:
        step = 256 * 1024
        for start in range(0, len(big), step):
            yield big[start : start + step]

    try:
        resp = client.post(
            "/v1/complete",
            content=chunks(),
            headers={"Content-Type": "application/json"},
        )
    except httpx.TransportError:
        pytest.fail("server dropped the connection instead of answering 413")
    assert_problem(resp, 413)


def test_413_image_header_claims_too_many_pixels(
    client: httpx.Client, good_contacts: list[dict[str, Any]]
) -> None:
    resp = post(client, P.huge_png_header(), P.contacts_json(good_contacts), DELAUNAY)
    assert_problem(resp, 413, "image")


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


# ----------------------------------------------------------------------------- 429
def test_429_overload_answers_at_once_with_retry_after(
    server: Server, client: httpx.Client, rng: np.random.Generator
) -> None:
    """With a small admission limit, a burst of slow requests gets some 429s, never a 5xx."""
    if server.queue_size is None or server.queue_size > 4:
        pytest.skip("admission limit unknown or large (set CELLDEPTH_QUEUE_SIZE <= 4)")
    shape = (480, 640)
    image = P.png_bytes(rng, shape)
    contacts = P.contacts_json(P.plane_contacts(rng, shape, 300))
    burst = 4 * server.queue_size + 4
    codes: list[int] = []
    for _attempt in range(3):
        with concurrent.futures.ThreadPoolExecutor(burst) as pool:
            futures = [
                pool.submit(post, client, image, contacts, {"method": "ellipse"})
                for _ in range(burst)
            ]
            answers = [f.result() for f in futures]
        codes = [r.status_code for r in answers]
        assert set(codes) <= {200, 429}, codes
        for resp in answers:
            if resp.status_code == 429:
                assert_problem(resp, 429)
                assert int(resp.headers["retry-after"]) >= 1
        if 429 in codes:
            break
    assert 429 in codes and 200 in codes, codes
