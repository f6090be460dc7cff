"""The viewer's routes without a browser: the page, its assets, the examples folder's limits."""

from __future__ import annotations

import fnmatch
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from celldepth.api.rest import errors, routes_viewer

ROOT = Path(__file__).resolve().parents[2]
IMPORT = re.compile(r'from "\./([\w.-]+)"')


@pytest.fixture()
def client() -> Iterator[TestClient]:
    app = FastAPI()
    errors.install(app)
    app.include_router(routes_viewer.router)
    with TestClient(app) as c:
        yield c


def test_page_is_served_with_a_strict_policy(client: TestClient) -> None:
    res = client.get("/")
    assert res.status_code == 200
    assert res.headers["content-type"].startswith("text/html")
    assert "script-src 'self'" in res.headers["content-security-policy"]
    assert '<script type="module" src="/viewer/viewer.js">' in res.text


def test_every_module_the_page_imports_is_served(client: TestClient) -> None:
    pending, seen = ["viewer.js", "viewer.css"], set()
    while pending:
        name = pending.pop()
        if name in seen:
            continue
        seen.add(name)
        res = client.get(f"/viewer/{name}")
        assert res.status_code == 200, name
        assert "://" not in res.text, f"{name} refers to another origin"
        pending += IMPORT.findall(res.text)
    assert {
        "api.js",
        "colormaps.js",
        "tiff.js",
        "maps.js",
        "plots.js",
        "surface.js",
        "results.js",
    } <= seen


def test_assets_are_package_data() -> None:
    text = (ROOT / "setup.py").read_text(encoding="utf-8")
    namespace: dict[str, Any] = {"__file__": str(ROOT / "setup.py")}
    exec(compile(text.split("\nsetup(", 1)[0], "setup.py", "exec"), namespace)
    globs = namespace["PACKAGE_DATA"]["celldepth.api.rest.viewer"]
    for path in routes_viewer.ASSETS.iterdir():
        assert any(fnmatch.fnmatch(path.name, g) for g in globs), f"{path.name}: not package data"


def test_examples_are_listed_and_only_they_are_served(client: TestClient) -> None:
    listing = client.get("/viewer/examples").json()
    names = {e["name"]: e for e in listing["examples"]}
    assert "brightfield" in names and listing["pixel_size_um"] > 0
    bright = names["brightfield"]
    res = client.get(f"/viewer/examples/{bright['image']}")
    assert res.status_code == 200 and res.headers["content-type"] == "image/png"
    assert res.content == (ROOT / "examples" / bright["image"]).read_bytes()
    for name in ("make_examples.py", "manifest.json", "..%2Fpyproject.toml", "%2E%2E"):
        res = client.get(f"/viewer/examples/{name}")
        assert res.status_code == 404, name
        assert res.headers["content-type"] == "application/problem+json"
    assert client.get("/viewer/..%2Froutes_viewer.py").status_code == 404


def test_without_a_checkout_there_are_no_examples(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(routes_viewer, "examples_dir", lambda: None)
    assert client.get("/viewer/examples").json() == {"examples": [], "pixel_size_um": None}
    assert client.get("/viewer/examples/brightfield.png").status_code == 404
