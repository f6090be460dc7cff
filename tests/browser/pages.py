"""Helpers of the browser tests: open a viewer tab, read its arrays, the bundled example."""

from __future__ import annotations

import base64
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from tests.browser.conftest import Live

VIEWPORT = {"width": 1280, "height": 800}
BYTES_OF = """(name) => {
  const a = window.celldepthViewer[name];
  const b = new Uint8Array(a.buffer, a.byteOffset, a.byteLength);
  let s = "";
  for (let i = 0; i < b.length; i += 8192) s += String.fromCharCode(...b.subarray(i, i + 8192));
  return btoa(s);
}"""
CANVAS_RGBA = """(selector) => {
  const c = document.querySelector(selector);
  const b = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
  let s = "";
  for (let i = 0; i < b.length; i += 8192) s += String.fromCharCode(...b.subarray(i, i + 8192));
  return [c.height, c.width, btoa(s)];
}"""


@dataclass
class View:
    """An open viewer tab: its Playwright context and page, and the page's script errors."""

    context: Any
    page: Any
    load_s: float
    errors: list[str] = field(default_factory=list)


def open_viewer(browser: Any, live: Live) -> View:
    """A new tab on the page, token typed into its prompt, metadata loaded."""
    context = browser.new_context(viewport=VIEWPORT, accept_downloads=True)
    page = context.new_page()
    view = View(context, page, 0.0)
    page.on("pageerror", lambda exc: view.errors.append(str(exc)))
    start = time.perf_counter()
    page.goto(f"{live.base_url}/")
    page.wait_for_selector("#token-dialog[open]", timeout=30_000)
    page.fill("#token-input", live.token)
    page.press("#token-input", "Enter")
    page.wait_for_selector("body[data-state=ready]", timeout=30_000)
    view.load_s = time.perf_counter() - start
    return view


def run_example(view: View, timeout_ms: int = 180_000) -> float:
    """Click "Run example" (the preselected bright-field one) and wait for the height map;
    returns the seconds it took."""
    start = time.perf_counter()
    view.page.click("#run-example")
    view.page.wait_for_selector("body[data-result][data-state=done]", timeout=timeout_ms)
    return time.perf_counter() - start


def page_floats(page: Any, name: str) -> np.ndarray:
    """A Float32Array of window.celldepthViewer, as float32."""
    return np.frombuffer(base64.b64decode(page.evaluate(BYTES_OF, name)), "<f4")


def canvas_rgb(page: Any, selector: str) -> np.ndarray:
    """The backing store of a canvas as uint8 (height, width, 3)."""
    height, width, b64 = page.evaluate(CANVAS_RGBA, selector)
    rgba = np.frombuffer(base64.b64decode(b64), np.uint8).reshape(height, width, 4)
    return rgba[..., :3]


def pixel_to_mouse(page: Any, canvas: str, x: int, y: int, shape: tuple[int, ...]) -> tuple:
    box = page.locator(canvas).bounding_box()
    return (
        box["x"] + (x + 0.5) * box["width"] / shape[1],
        box["y"] + (y + 0.5) * box["height"] / shape[0],
    )


def distinct_colours(path: Path) -> int:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert img is not None, path
    return len(np.unique(img.reshape(-1, 3), axis=0))
