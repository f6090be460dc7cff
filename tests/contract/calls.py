"""REST calls and answer decoding shared by the contract tests: multipart uploads, the depth map
of a 200 answer in any representation, warnings, the bundled model's identity and the RFC 9457
problem assertion."""

from __future__ import annotations

import hashlib
import io
import json
from functools import cache
from pathlib import Path
from typing import Any

import cv2
import httpx
import numpy as np
import tifffile

from tests.contract import payloads as P

DELAUNAY = {"method": "delaunay"}
# The model the product ships (the container bundles the same file): what the server must load.
BUNDLED_ONNX = Path(__file__).resolve().parents[2] / "service" / "models" / "celldepth-default.onnx"
PROBLEM_KEYS = {"type", "title", "status", "detail", "instance", "errors"}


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


def complete_ok(
    client: httpx.Client, scene: tuple[bytes, list[dict[str, Any]]], **options: Any
) -> httpx.Response:
    """:func:`post_complete` of ``scene`` (PNG bytes, contacts sent as a JSON file part) with
    ``options`` (``accept``, ``form``, form fields); asserts a 200 answer and returns it."""
    image, contacts = scene
    resp = post_complete(client, image, P.contacts_json(contacts), **options)
    assert resp.status_code == 200, resp.text
    return resp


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


@cache
def bundled_model() -> dict[str, Any]:
    """The bundled model's card (its JSON sidecar) with the file's own sha256."""
    card = json.loads(BUNDLED_ONNX.with_suffix(".json").read_text(encoding="utf-8"))
    card["sha256"] = hashlib.sha256(BUNDLED_ONNX.read_bytes()).hexdigest()
    return dict(card)


def warning_codes(resp: httpx.Response) -> list[str]:
    """The warning codes of a 200 answer: X-Warnings (every representation), checked against
    X-Warning-Messages (every representation: the same codes, each with its message) and the
    JSON body's ``warnings`` when the answer is JSON."""
    from celldepth.client.rest import warnings_from_headers

    header = resp.headers.get("x-warnings", "")
    codes = [c.strip() for c in header.split(",") if c.strip()]
    sent = warnings_from_headers(resp.headers)
    assert [w.code for w in sent] == codes and all(w.message for w in sent), resp.headers
    assert ("x-warning-messages" in resp.headers) == bool(codes)
    if resp.headers["content-type"].startswith("application/json"):
        body = resp.json()["warnings"]
        assert [w["code"] for w in body] == codes, (body, header)
        assert [w["message"] for w in body] == [w.message for w in sent], (body, sent)
    return codes
