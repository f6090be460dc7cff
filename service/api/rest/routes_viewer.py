"""The browser viewer: GET / (the page), its static assets and the bundled examples.

Read-only and outside the OpenAPI schema: the page talks to the service through the public
REST API alone (POST /v1/complete, POST /v1/plan, GET /v1/model, GET /openapi.json). The
examples are served from a source checkout's ``examples/`` folder (listed by its
``manifest.json``); an installed wheel or container has none, and the listing is then empty.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from fastapi import APIRouter
from fastapi.responses import FileResponse, JSONResponse
from starlette.exceptions import HTTPException

ASSETS = Path(__file__).with_name("viewer")
MEDIA = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".svg": "image/svg+xml",
    ".png": "image/png",
    ".tif": "image/tiff",
    ".tiff": "image/tiff",
    ".json": "application/json",
    ".csv": "text/csv; charset=utf-8",
    ".npy": "application/x-npy",
}
# The page is same-origin only: its own scripts and styles, data: and blob: images.
CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
    "connect-src 'self'; object-src 'none'; base-uri 'none'; frame-ancestors 'none'"
)
HEADERS = {"Content-Security-Policy": CSP, "X-Content-Type-Options": "nosniff"}

router = APIRouter(include_in_schema=False)


def examples_dir() -> Path | None:
    """``examples/`` of the source checkout this module runs from, or None when installed."""
    root = Path(__file__).resolve().parents[3]
    folder = root / "examples"
    return folder if (root / "pyproject.toml").is_file() and folder.is_dir() else None


def _entry(name: str, item: object, folder: Path) -> dict[str, Any] | None:
    """One manifest item as {name, image, contacts, truth, pixel_size_um}, or None if unusable."""
    if not isinstance(item, dict) or not isinstance(item.get("image"), str):
        return None
    contacts = item.get("contacts")
    names = contacts if isinstance(contacts, list) else [contacts]
    found = [n for n in names if isinstance(n, str) and (folder / n).is_file()]
    truth = item.get("true_height")
    if not (folder / item["image"]).is_file() or not found:
        return None
    return {
        "name": name,
        "modality": item.get("modality", name),
        "image": item["image"],
        "contacts": found[0],
        "truth": truth if isinstance(truth, str) and (folder / truth).is_file() else None,
    }


def list_examples() -> dict[str, Any]:
    """{"examples": [...], "pixel_size_um": float | None} from examples/manifest.json."""
    folder = examples_dir()
    if folder is None or not (folder / "manifest.json").is_file():
        return {"examples": [], "pixel_size_um": None}
    try:
        manifest = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {"examples": [], "pixel_size_um": None}
    if not isinstance(manifest, dict):
        return {"examples": [], "pixel_size_um": None}
    entries = [_entry(k, v, folder) for k, v in manifest.items()]
    size = manifest.get("pixel_size_um")
    return {
        "examples": [e for e in entries if e is not None],
        "pixel_size_um": size if isinstance(size, int | float) else None,
    }


def _file(path: Path) -> FileResponse:
    media = MEDIA.get(path.suffix.lower(), "application/octet-stream")
    return FileResponse(path, media_type=media, headers={**HEADERS, "Cache-Control": "no-cache"})


def _not_found(what: str, name: str) -> HTTPException:
    """404 (problem+json through the app's handler) naming what was asked for."""
    return HTTPException(404, f"{what} {name[:80]!r} does not exist")


@router.get("/")
def read_viewer_page() -> FileResponse:
    """The viewer page (HTML)."""
    return _file(ASSETS / "index.html")


@router.get("/viewer/examples")
def read_examples() -> JSONResponse:
    """The bundled examples this server can serve (empty when it runs from a wheel)."""
    return JSONResponse(list_examples(), headers={"Cache-Control": "no-cache"})


@router.get("/viewer/examples/{name}")
def read_example_file(name: str) -> FileResponse:
    """One file named by the examples listing (no other file of the folder is reachable)."""
    folder = examples_dir()
    allowed = {
        e[key] for e in list_examples()["examples"] for key in ("image", "contacts", "truth")
    }
    if folder is None or name not in allowed:
        raise _not_found("example", name)
    return _file(folder / name)


@router.get("/viewer/{name}")
def read_viewer_asset(name: str) -> FileResponse:
    """A static asset of the page (a file directly in the viewer folder)."""
    assets = {p.name for p in ASSETS.iterdir() if p.is_file() and p.suffix.lower() in MEDIA}
    if name not in assets:
        raise _not_found("asset", name)
    return _file(ASSETS / name)
