"""Schemathesis against the live server's /openapi.json: every operation, every built-in check,
positive and negative mode, a bounded number of examples per operation.

A schema can only say that ``image`` is "binary" and ``contacts`` is text, so positive cases get
real uploads from custom strategies: an encoded image (PNG 8/16-bit, TIFF, JPEG, BMP; grey, RGB or
RGBA; 8–64 px a side) and contacts inside it. Negative mode keeps schemathesis' own invalid data.

``CELLDEPTH_SCHEMATHESIS_EXAMPLES`` sets the examples per operation and mode (default 25).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import pytest
import schemathesis
from hypothesis import strategies as st
from schemathesis import GenerationMode

from tests.contract import payloads as P
from tests.contract.conftest import Server

MAX_EXAMPLES = int(os.environ.get("CELLDEPTH_SCHEMATHESIS_EXAMPLES", "25"))
FORMATS = [
    (".png", np.uint8, 0),
    (".png", np.uint16, 0),
    (".png", np.uint8, 3),
    (".png", np.uint8, 4),
    (".tif", np.uint16, 0),
    (".jpg", np.uint8, 0),
    (".bmp", np.uint8, 3),
]


@st.composite
def uploads(draw: st.DrawFn) -> dict[str, Any]:
    """A real image file and contacts inside it: {"image": bytes, "contacts": JSON or CSV}."""
    h, w = draw(st.integers(8, 64)), draw(st.integers(8, 64))
    ext, dtype, channels = draw(st.sampled_from(FORMATS))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    image = P.encode(P.make_image(rng, (h, w), dtype, channels), ext)
    contacts = P.plane_contacts(rng, (h, w), draw(st.integers(4, min(60, h * w // 2))))
    text = draw(st.sampled_from([P.contacts_json, P.contacts_csv]))(contacts)
    return {"image": image, "contacts": text, "contact_list": contacts}


def _schema_for(server: Server, mode: GenerationMode) -> Any:
    schema = schemathesis.openapi.from_url(
        f"{server.base_url}/openapi.json", headers=server.auth_headers, timeout=30
    )
    schema.config.generation.update(modes=[mode], max_examples=MAX_EXAMPLES, deterministic=True)
    return schema


@pytest.fixture(scope="session")
def positive_schema(server: Server) -> Any:
    return _schema_for(server, GenerationMode.POSITIVE)


@pytest.fixture(scope="session")
def negative_schema(server: Server) -> Any:
    return _schema_for(server, GenerationMode.NEGATIVE)


positive = schemathesis.pytest.from_fixture("positive_schema")
negative = schemathesis.pytest.from_fixture("negative_schema")


def _use_real_upload(case: Any, upload: dict[str, Any]) -> None:
    """Put a real image (and fitting contacts) into a positive case's body, in its own shape."""
    body = case.body
    if not isinstance(body, dict):
        return
    if "image" in body:
        body["image"] = upload["image"]
        if "contacts" in body:
            body["contacts"] = upload["contacts"]
    if "image_b64" in body:
        body["image_b64"] = P.b64(upload["image"])
        if "contacts" in body:
            body["contacts"] = upload["contact_list"]


@positive.parametrize()
@positive.given(upload=uploads())
def test_api_positive(case: Any, upload: dict[str, Any], server: Server) -> None:
    """Valid requests: documented status, content type, headers and body schema; never a 5xx."""
    _use_real_upload(case, upload)
    case.call_and_validate(headers=server.auth_headers, timeout=60)


@negative.parametrize()
def test_api_negative(case: Any, server: Server) -> None:
    """Invalid requests: rejected with a documented 4xx problem, never accepted, never a 5xx."""
    case.call_and_validate(headers=server.auth_headers, timeout=60)
