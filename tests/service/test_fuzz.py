"""Hypothesis fuzzing of the REST adapter: whatever the bytes, headers or fields, the answer is
a 2xx or a 4xx problem, never a 5xx, and the Accept parser only ever raises NotAcceptable."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from celldepth.api.rest.representations import OFFERED, choose
from celldepth.core.errors import NotAcceptable
from tests.service.badinput import GOOD, GOOD_CONTACTS

FUZZ = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@pytest.fixture(scope="module")
def client(tiny_model: Path) -> Iterator[TestClient]:
    from celldepth.api.rest.app import create_app
    from tests.service.conftest import make_engine

    engine = make_engine(max_body_bytes=1024 * 1024, model=tiny_model)
    yield TestClient(create_app(engine), raise_server_exceptions=False)
    engine.shutdown(5)


def _is_problem_or_ok(r: object) -> None:
    status = r.status_code  # type: ignore[attr-defined]
    assert status < 500, r.text  # type: ignore[attr-defined]
    if status >= 400:
        assert r.headers["content-type"] == "application/problem+json"  # type: ignore[attr-defined]


@given(accept=st.text(max_size=80))
def test_accept_parser_never_crashes(accept: str) -> None:
    try:
        assert choose(accept) in OFFERED
    except NotAcceptable as exc:
        assert exc.errors[0].field == "Accept"


@FUZZ
@given(
    image=st.one_of(st.binary(max_size=512), st.just(GOOD), st.just(GOOD[:-20])),
    contacts=st.one_of(st.binary(max_size=256), st.just(GOOD_CONTACTS)),
    method=st.one_of(st.none(), st.sampled_from(["delaunay", "nearest", "x", ""])),
    pixel=st.one_of(st.none(), st.text(max_size=8), st.floats().map(repr)),
)
def test_multipart_fuzz(
    client: TestClient, image: bytes, contacts: bytes, method: str | None, pixel: str | None
) -> None:
    data = {k: v for k, v in (("method", method), ("pixel_size_um", pixel)) if v is not None}
    files = {"image": ("i", image), "contacts": ("c", contacts)}
    _is_problem_or_ok(client.post("/v1/complete", files=files, data=data))


json_values = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=10),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner, max_size=4)
    ),
    max_leaves=12,
)


@FUZZ
@given(
    body=st.dictionaries(
        st.sampled_from(["image_b64", "contacts", "method", "pixel_size_um", "x"]), json_values
    ),
    contacts=st.lists(
        st.fixed_dictionaries(
            {"x": st.floats(-5, 70), "y": st.floats(-5, 50), "height_um": st.floats(-3, 60)}
        ),
        max_size=6,
    ),
)
def test_json_body_fuzz(
    client: TestClient, body: dict[str, object], contacts: list[object]
) -> None:
    import base64

    if "image_b64" not in body:
        body["image_b64"] = base64.b64encode(GOOD).decode()
    body.setdefault("contacts", contacts)
    content = json.dumps(body).encode()
    r = client.post("/v1/complete", content=content, headers={"Content-Type": "application/json"})
    _is_problem_or_ok(r)
