"""Schemathesis against the live server's /openapi.json: every operation, every built-in check,
positive and negative mode, a bounded number of examples per operation.

A schema can only say that ``image`` is "binary" and ``contacts`` is text, so positive cases get
real uploads from custom strategies: an encoded image (PNG 8/16-bit, TIFF, JPEG, BMP; grey, RGB or
RGBA; 8–64 px a side), contacts inside it and, where the case sends one, an objective's pixel
size. Negative mode keeps schemathesis' own invalid data. The server has its bundled model, so
method=network (the default) is held to the schema like every other method: a 503 fails.

``CELLDEPTH_SCHEMATHESIS_EXAMPLES`` sets the examples per operation and mode (default 25);
``CELLDEPTH_SCHEMATHESIS_SHRINK=1`` shrinks a failing example (more requests, a smaller case).

Schemathesis' own pytest loader (``schemathesis.pytest.from_fixture``) does not run under
pytest 9 (it sets ``Function._nodeid``), so each operation's schemathesis strategy is driven by
Hypothesis here, one test per operation and mode; a separate test keeps the operation list in
step with the schema.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from schemathesis import GenerationMode
from schemathesis.specs.openapi.checks import positive_data_acceptance

from service.settings import BUNDLED_MODEL
from tests.contract import payloads as P
from tests.contract.conftest import Server

MAX_EXAMPLES = int(os.environ.get("CELLDEPTH_SCHEMATHESIS_EXAMPLES", "25"))
SHRINK = os.environ.get("CELLDEPTH_SCHEMATHESIS_SHRINK", "") == "1"
OPERATIONS = [
    ("POST", "/v1/complete"),
    ("POST", "/v1/plan"),
    ("GET", "/v1/model"),
    ("GET", "/v1/model/card"),
    ("POST", "/v1/admin/model"),
    ("GET", "/healthz"),
    ("GET", "/readyz"),
    ("GET", "/metrics"),
]
MODES = [GenerationMode.POSITIVE, GenerationMode.NEGATIVE]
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
    # 10x, 20x, 40x objectives: the network resamples to its own scale, and an extreme pixel size
    # times the image size may exceed max_pixels (a documented 422 the schema cannot express)
    pixel_size = draw(st.sampled_from([0.586, 0.293, 0.1465]))
    return {"image": image, "contacts": text, "contact_list": contacts, "pixel_size_um": pixel_size}


@pytest.fixture(scope="session")
def api_schema(server: Server) -> Any:
    """The server's OpenAPI document, loaded by schemathesis."""
    return schemathesis.openapi.from_url(
        f"{server.base_url}/openapi.json", headers=server.auth_headers, timeout=30
    )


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
    if body.get("strategy") == "next":  # next needs the contacts taken so far: a documented
        # 422 the schema cannot express (contacts are optional for every other strategy)
        if "image" in body:
            body["contacts"] = upload["contacts"]
        if "image_b64" in body:
            body["contacts"] = upload["contact_list"]
    if body.get("pixel_size_um") is not None:
        body["pixel_size_um"] = upload["pixel_size_um"]
    if "path" in body:  # POST /v1/admin/model: swap to the model the server already serves
        body["path"] = str(BUNDLED_MODEL)


def test_schema_has_the_contract_operations(api_schema: Any) -> None:
    labels = {op.ok().label for op in api_schema.get_all_operations()}
    assert labels == {f"{m} {p}" for m, p in OPERATIONS}


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.value)
@pytest.mark.parametrize(("verb", "path"), OPERATIONS, ids=[f"{m} {p}" for m, p in OPERATIONS])
def test_operation(api_schema: Any, server: Server, verb: str, path: str, mode: Any) -> None:
    """Every built-in check on up to MAX_EXAMPLES cases: documented status, content type,
    headers and body schema; positive data accepted, negative data rejected; never a 5xx."""
    operation = api_schema[path][verb]
    if mode is GenerationMode.NEGATIVE and not _has_inputs(operation):
        pytest.skip(f"{verb} {path} takes no input that could be invalid")
    sent = {"headers": server.auth_headers, "timeout": 60}
    phases = [Phase.explicit, Phase.generate] + ([Phase.shrink] if SHRINK else [])

    @settings(
        max_examples=MAX_EXAMPLES,
        deadline=None,
        derandomize=True,
        database=None,
        phases=phases,
        suppress_health_check=list(HealthCheck),
    )
    @given(case=operation.as_strategy(generation_mode=mode), upload=uploads())
    def check(case: Any, upload: dict[str, Any]) -> None:
        if mode is GenerationMode.POSITIVE:
            _use_real_upload(case, upload)
        response = case.call(**sent)
        # a swap's path is a file on the server's disk: an external server may lack this one (422)
        skip = [positive_data_acceptance] if path == "/v1/admin/model" else []
        case.validate_response(
            response, headers=server.auth_headers, transport_kwargs=sent, excluded_checks=skip
        )

    check()


def _has_inputs(operation: Any) -> bool:
    """Whether the operation has parameters, a body or a security scheme to get wrong."""
    definition = operation.definition.raw
    return bool(
        definition.get("parameters") or definition.get("requestBody") or definition.get("security")
    )
