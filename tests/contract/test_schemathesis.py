"""Schemathesis against the live server's /openapi.json: every operation, every built-in check,
positive and negative mode, a bounded number of examples per operation.

A schema can only say that ``image`` is "binary" and ``contacts`` is text, so positive cases get
real uploads (tests.contract.uploads): an encoded image (PNG 8/16-bit, TIFF, JPEG, BMP; grey, RGB
or RGBA; 8–64 px a side), contacts inside it and, where the case sends one, an objective's pixel
size. Negative mode keeps schemathesis' own invalid data. test_schemathesis_cli runs the stock
CLI against servers with and without a token. The server has its bundled model, so
method=network is held to the schema like every other method (and the default, method=auto):
a 503 fails.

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

from tests.contract.conftest import Server
from tests.contract.uploads import real_body, real_upload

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
UPLOADS = st.integers(0, 2**32 - 1).map(lambda seed: real_upload(np.random.default_rng(seed)))


@pytest.fixture(scope="session")
def api_schema(server: Server) -> Any:
    """The server's OpenAPI document, loaded by schemathesis."""
    return schemathesis.openapi.from_url(
        f"{server.base_url}/openapi.json", headers=server.auth_headers, timeout=30
    )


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
    @given(case=operation.as_strategy(generation_mode=mode), upload=UPLOADS)
    def check(case: Any, upload: dict[str, Any]) -> None:
        if mode is GenerationMode.POSITIVE and isinstance(case.body, dict):
            # in place: a body set anew is revalidated, and one with binary parts counts as invalid
            case.body.update(real_body(case.body, upload))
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
