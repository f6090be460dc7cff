"""Every REST case of the hostile suite against the one live server: never a 5xx; every 4xx an
RFC 9457 problem with a detail, naming the field at fault, echoing no huge value."""

from __future__ import annotations

from typing import Any

import httpx
import pytest

from tests.hostile.cases_http import http_cases
from tests.hostile.cases_rest import RestCase, rest_cases

CASES: dict[str, RestCase] = {**rest_cases(), **http_cases()}
MAX_ANSWER_ON_ERROR = 16_000  # bytes: a problem answer echoes no 10 kB value


def send(client: httpx.Client, case: RestCase) -> httpx.Response:
    kw: dict[str, Any] = {"headers": case.headers}
    if case.files is not None or case.data is not None:
        kw.update(files=case.files, data=case.data)
    elif case.content is not None:
        kw["content"] = case.content
    return client.request(case.verb, case.path, **kw)


def check(r: httpx.Response, case: RestCase) -> None:
    assert r.status_code < 500, r.text[:1000]
    assert r.status_code in case.status, f"{r.status_code}, expected {case.status}: {r.text[:600]}"
    if r.status_code < 400:
        return
    assert r.headers["content-type"].split(";")[0] == "application/problem+json", r.headers
    body = r.json()
    assert body["status"] == r.status_code and body["detail"] and body["title"], body
    assert len(r.content) < MAX_ANSWER_ON_ERROR, f"{len(r.content)} bytes of problem"
    if case.field is not None:
        named = [e["field"] for e in body["errors"]]
        assert any(f == case.field or f.startswith(case.field + ".") for f in named), body


@pytest.mark.parametrize("name", list(CASES))
def test_rest_case(rest: httpx.Client, anon: httpx.Client, name: str) -> None:
    case = CASES[name]
    check(send(rest if case.auth else anon, case), case)
