"""Every documented REST error except 422 (test_errors_422.py): 400, 401, 406, 408, 413, 415, 429,
in RFC 9457 problem+json with errors[] naming field, index and reason (docs/api.md). Bad
requests alternate with good ones in the run, so a server that falls over shows up as failures."""

from __future__ import annotations

import concurrent.futures
import socket
from typing import Any
from urllib.parse import urlsplit

import httpx
import numpy as np
import pytest

from tests.contract import payloads as P
from tests.contract.calls import DELAUNAY, assert_problem, post
from tests.contract.conftest import Server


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
