"""Browser tests of the viewer page: Debian's Chromium driven by Playwright for Python.

Playwright uses the system browser (``CHROMIUM``, default ``/usr/bin/chromium``; install it with
``bash tests/browser/install-chromium.sh`` or ``make browser``); it never downloads one. Without
a browser or playwright the tests skip, except under ``CI`` where they fail. The server is a
real ``celldepth serve`` subprocess on free loopback ports that requires a bearer token, so the
page's token prompt is part of every run.
"""

from __future__ import annotations

import base64
import os
import secrets
import subprocess
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
import tifffile

from tests.support.server import Launch, stop

READY_TIMEOUT_S = 120.0
START_ATTEMPTS = 3
CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@dataclass(frozen=True)
class Live:
    """A viewer server: REST root (no trailing slash) and the token it requires."""

    base_url: str
    token: str

    @property
    def auth(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"}


def _missing(what: str) -> None:
    reason = f"{what}; run `bash tests/browser/install-chromium.sh` and `pip install playwright`"
    if os.environ.get("CI"):
        pytest.fail(reason)
    pytest.skip(reason)


def _launch(token: str) -> Launch:
    """How the viewer's server starts: one worker and thread, ``token`` required."""
    settings = {"CELLDEPTH_WORKERS": "1", "CELLDEPTH_THREADS": "1", "OMP_NUM_THREADS": "1"}
    return Launch(settings, token=token, ready_timeout_s=READY_TIMEOUT_S, attempts=START_ATTEMPTS)


def stop_server(proc: subprocess.Popen[bytes]) -> None:
    stop(proc, 20.0)


def start_server(tmp: Path, token: str) -> tuple[subprocess.Popen[bytes], str]:
    """A ready server on fresh free ports (log and working directory ``tmp``); retried when a
    port was taken meanwhile."""
    served = _launch(token).start(tmp / "server.log", cwd=tmp)
    return served.proc, served.base_url


@pytest.fixture(scope="package")
def live() -> Iterator[Live]:
    """``celldepth serve`` on free loopback ports with a random token (stopped at the end)."""
    token = secrets.token_urlsafe(16)
    with _launch(token).serving("celldepth-browser-") as served:
        yield Live(served.base_url, token)


def launch_chromium(playwright: Any) -> Any:
    """Headless system Chromium with the scroll bars a desktop browser draws (Playwright hides
    them by default, which gives scrolled panes more room than users have)."""
    return playwright.chromium.launch(
        executable_path=CHROMIUM, headless=True, ignore_default_args=["--hide-scrollbars"]
    )


# Package scope: the sync Playwright API runs an event loop in the main thread until it is
# closed, which later tests that call asyncio.run must not find still running.
@pytest.fixture(scope="package")
def browser() -> Iterator[Any]:
    """Headless system Chromium under Playwright."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _missing("playwright is not installed")
    if not os.access(CHROMIUM, os.X_OK):
        _missing(f"no Chromium at {CHROMIUM}")
    with sync_playwright() as p:
        chromium = launch_chromium(p)
        try:
            yield chromium
        finally:
            chromium.close()


@pytest.fixture(scope="package")
def shots() -> Iterator[Path]:
    """Folder for the tests' screenshots (removed at the end)."""
    with tempfile.TemporaryDirectory(prefix="celldepth-shots-") as tmp:
        yield Path(tmp)


def example_files() -> dict[str, Path]:
    files = {
        "image": EXAMPLES / "brightfield.png",
        "contacts": EXAMPLES / "brightfield-contacts.csv",
        "truth": EXAMPLES / "brightfield-height.tif",
    }
    missing = [str(p.name) for p in files.values() if not p.is_file()]
    assert not missing, f"bundled examples missing: {missing}"
    return files


TIMINGS: dict[str, float] = {}


@pytest.fixture(scope="session")
def report() -> Iterator[dict[str, float]]:
    """Timings the tests record (seconds), shown in the terminal summary with the total."""
    start = time.perf_counter()
    yield TIMINGS
    TIMINGS["browser tests after server start and browser launch"] = time.perf_counter() - start


def pytest_terminal_summary(terminalreporter: Any) -> None:
    """Print the viewer timings (page load, example run, whole run) after the tests."""
    for name, seconds in TIMINGS.items():
        terminalreporter.write_line(f"viewer: {name}: {seconds:.2f} s")


@pytest.fixture(scope="package")
def api(live: Live) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=live.base_url, headers=live.auth, timeout=120.0) as client:
        yield client


@pytest.fixture(scope="package")
def answer(api: httpx.Client) -> dict[str, Any]:
    """The API's JSON answer for the bright-field example (what the page sends), plus arrays."""
    files = example_files()
    pixel = str(api.get("/viewer/examples").json()["pixel_size_um"])
    res = api.post(
        "/v1/complete",
        files={
            "image": ("brightfield.png", files["image"].read_bytes(), "image/png"),
            "contacts": ("brightfield-contacts.csv", files["contacts"].read_bytes(), "text/csv"),
        },
        data={"pixel_size_um": pixel},
    )
    assert res.status_code == 200, res.text
    body: dict[str, Any] = res.json()
    shape = (body["height"], body["width"])
    body["depth"] = np.frombuffer(base64.b64decode(body["depth_b64"]), "<f4").reshape(shape)
    body["truth"] = tifffile.imread(files["truth"]).astype(np.float32)
    body["pixel"] = pixel
    return body
