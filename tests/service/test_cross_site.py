"""Host (DNS rebinding) and Origin (cross-site POST) checks and the CORS policy of the REST app,
as ``celldepth serve`` builds it (allowed hosts from the settings), through TestClient."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
from fastapi.testclient import TestClient

from celldepth.api.rest.app import create_app
from celldepth.api.rest.origin import allowed_hosts, normal_origin, same_origin, split_host
from celldepth.engine import Engine
from tests.service.conftest import contacts_json, make_image, png

LOCAL = "http://127.0.0.1:8080"


@pytest.fixture
def served(engine_factory: Callable[..., Engine]) -> Callable[..., TestClient]:
    """served(**settings) -> TestClient of the app with the Host check celldepth serve uses."""

    def factory(**overrides: Any) -> TestClient:
        engine = engine_factory(**overrides)
        app = create_app(engine, engine.settings, allowed_hosts=allowed_hosts(engine.settings))
        return TestClient(app, base_url=LOCAL, raise_server_exceptions=False)

    return factory


def complete(client: TestClient, **headers: str) -> Any:
    files = {"image": ("a.png", png(make_image())), "contacts": ("c.json", contacts_json())}
    return client.post("/v1/complete", files=files, data={"method": "nearest"}, headers=headers)


def assert_problem(resp: Any, status: int, field: str) -> None:
    assert resp.status_code == status, resp.text
    assert resp.headers["content-type"] == "application/problem+json"
    assert [e["field"] for e in resp.json()["errors"]] == [field], resp.json()
    assert resp.headers["x-request-id"]


@pytest.mark.parametrize("host", ["127.0.0.1:8080", "localhost:8080", "[::1]:9000", "LOCALHOST"])
def test_loopback_hosts_are_served(served: Callable[..., TestClient], host: str) -> None:
    assert served().get("/v1/model", headers={"Host": host}).status_code == 200


@pytest.mark.parametrize("host", ["evil.example:8080", "10.0.0.5:8080", "127.0.0.1.evil.example"])
def test_foreign_host_is_refused_421_except_on_the_probes(
    served: Callable[..., TestClient], host: str
) -> None:
    """A DNS-rebound page sends its own name as Host; kubelet probes send the pod IP."""
    client = served()
    assert_problem(client.get("/v1/model", headers={"Host": host}), 421, "Host")
    assert_problem(complete(client, Host=host), 421, "Host")
    for probe in ("/healthz", "/readyz", "/metrics"):
        assert client.get(probe, headers={"Host": host}).status_code == 200, probe


def test_bind_address_and_configured_names_are_allowed(served: Callable[..., TestClient]) -> None:
    client = served(http_host="192.168.1.20", allowed_hosts="celldepth, rig-pc.lab")
    for host in ("192.168.1.20:8080", "celldepth", "rig-pc.lab:80", "RIG-PC.LAB."):
        assert client.get("/v1/model", headers={"Host": host}).status_code == 200, host
    assert_problem(client.get("/v1/model", headers={"Host": "localhost"}), 421, "Host")
    star = served(allowed_hosts="*")
    assert star.get("/v1/model", headers={"Host": "anything.example"}).status_code == 200


def test_in_process_app_has_no_host_check(rest: Callable[..., TestClient]) -> None:
    assert rest().get("/v1/model").status_code == 200  # TestClient's Host is "testserver"


def test_cross_site_post_is_refused_403_naming_origin(served: Callable[..., TestClient]) -> None:
    client = served()
    for origin in ("https://evil.example", "null", "http://127.0.0.1:9999"):
        resp = complete(client, Origin=origin)
        assert_problem(resp, 403, "Origin")
        assert "access-control-allow-origin" not in resp.headers
    assert complete(client, Origin=LOCAL).status_code == 200  # same origin (the viewer)
    assert complete(client).status_code == 200  # no Origin: curl, the SDK, rig software
    resp = client.get("/v1/model", headers={"Origin": "https://evil.example"})
    assert resp.status_code == 200 and "access-control-allow-origin" not in resp.headers


def test_preflight_is_refused_unless_the_origin_is_configured(
    served: Callable[..., TestClient],
) -> None:
    preflight = {"Origin": "https://lab.example", "Access-Control-Request-Method": "POST"}
    assert_problem(served().options("/v1/complete", headers=preflight), 403, "Origin")
    client = served(allowed_origins="https://lab.example, http://10.1.1.1:3000")
    resp = client.options("/v1/complete", headers=preflight)
    assert resp.status_code == 204
    assert resp.headers["access-control-allow-origin"] == "https://lab.example"
    assert "POST" in resp.headers["access-control-allow-methods"]
    assert "authorization" in resp.headers["access-control-allow-headers"].lower()
    resp = complete(client, Origin="https://lab.example")
    assert resp.status_code == 200
    assert resp.headers["access-control-allow-origin"] == "https://lab.example"
    assert "x-request-id" in resp.headers["access-control-expose-headers"].lower()
    assert_problem(complete(client, Origin="https://evil.example"), 403, "Origin")


def test_host_and_origin_parsing() -> None:
    assert split_host("[::1]:8080") == ("::1", 8080)
    assert split_host("LocalHost.:80") == ("localhost", 80)
    assert split_host("a:b:c") is None and split_host("x:99999") is None and split_host("") is None
    assert normal_origin("HTTP://Lab.Example") == "http://lab.example:80"
    assert normal_origin("null") is None and normal_origin("ftp://x") is None
    assert same_origin("https://lab.example", "lab.example")
    assert same_origin("http://[::1]:8080", "[::1]:8080")
    assert not same_origin("http://evil.example:8080", "127.0.0.1:8080")


@pytest.mark.parametrize(
    "port",
    ["\u00b2", "\u0661", "9" * 5000, "1" + "0" * 5, "-1", "8_080"],
    ids=lambda p: repr(p)[:10],
)
def test_host_ports_are_ascii_digits_or_refused(
    served: Callable[..., TestClient], port: str
) -> None:
    """int() takes Arabic-Indic digits and refuses superscripts and 5000 digits: neither may
    decide whether a Host is served (nor crash the check)."""
    host = f"127.0.0.1:{port}"
    assert split_host(host) is None and split_host("x:" + "0" * 5000 + "80") == ("x", 80)
    raw = host.encode("latin-1" if port != "\u0661" else "utf-8")  # as a server decodes it
    r = served().get("/v1/model", headers={"Host": raw})
    assert_problem(r, 421, "Host")


def test_cors_exposes_the_answer_headers(served: Callable[..., TestClient]) -> None:
    client = served(allowed_origins="https://lab.example")
    resp = complete(client, Origin="https://lab.example")
    exposed = {h.strip().lower() for h in resp.headers["access-control-expose-headers"].split(",")}
    assert {"x-warnings", "x-warning-messages", "x-expected-mae-um", "x-pixel-size-um"} <= exposed
