"""The viewer's controls at 1280×800 in headless Chromium: the example selector, the plan count,
the bar above the maps (downloads, zoom, pan, 1:1) and each map's display range, checked on what
the canvases hold (pixel readback) after the bright-field example."""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import httpx
import numpy as np
import pytest

from tests.browser.conftest import EXAMPLES, Live, example_files
from tests.browser.pages import (
    VIEWPORT,
    View,
    canvas_rgb,
    open_viewer,
    run_example,
)

pytestmark = pytest.mark.browser
ROOT = Path(__file__).resolve().parents[2]
AUTO_TAIL = 0.005  # contrast.js: the share of values "Auto" saturates at each end
HEIGHT_VIEW = "#panel-height canvas.view"
# the width a select needs to show its longest option: a copy of it at its natural width
NATURAL_WIDTH = """(id) => {
  const select = document.getElementById(id);
  const probe = select.cloneNode(true);
  probe.removeAttribute("id");
  probe.style.cssText = "position: absolute; visibility: hidden; width: auto; min-width: 0;" +
    "max-width: none; flex: none";
  select.parentElement.append(probe);
  const need = probe.getBoundingClientRect().width;
  probe.remove();
  return [need, select.getBoundingClientRect().width, select.scrollWidth, select.clientWidth];
}"""


@pytest.fixture(scope="module")
def viewer(browser: Any, live: Live) -> Iterator[View]:
    """The page after one click on "Run example" (bright-field, preselected)."""
    view = open_viewer(browser, live)
    run_example(view)
    yield view
    view.context.close()
    assert not view.errors, view.errors


def zoom_of(page: Any) -> float:
    return float(page.get_attribute("#zoom-level", "data-zoom"))


def pixel_under(page: Any, x: float, y: float) -> tuple[int, int]:
    """The image pixel the read-out names with the mouse at (x, y) (CSS px)."""
    page.mouse.move(x + 3, y + 3)
    page.mouse.move(x, y)
    readout = page.locator("#readout")
    return int(readout.get_attribute("data-x")), int(readout.get_attribute("data-y"))


def whole_px_near_a_centre(page: Any, x: int, y: int) -> tuple[int, int]:
    """Whole CSS px (as wheel events report them) near pixel (x, y) of the fitted height map,
    over the middle of an image pixel."""
    box = page.locator("#height-canvas").bounding_box()
    scale = box["width"] / 640

    def middle(at: float, start: float) -> float:
        return abs((at - start) / scale % 1 - 0.5)

    mx = min(
        range(round(box["x"] + x * scale) - 3, round(box["x"] + x * scale) + 4),
        key=lambda m: middle(m, box["x"]),
    )
    my = min(
        range(round(box["y"] + y * scale) - 3, round(box["y"] + y * scale) + 4),
        key=lambda m: middle(m, box["y"]),
    )
    return mx, my


def viridis_of(page: Any, values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """RGB of float values through the page's viridis table on [lo, hi] (colormaps.js)."""
    lut = np.array(page.evaluate("() => Array.from(celldepthViewer.luts.viridis)"), np.uint8)
    t = (values.astype(np.float64) - lo) / (hi - lo)
    return lut.reshape(256, 3)[np.clip(np.floor(t * 255 + 0.5), 0, 255).astype(int)]


def ranked(values: np.ndarray, q: float) -> float:
    """contrast.js's quantile: the sorted values' entry at floor(q * (n - 1))."""
    flat = np.sort(values.ravel())
    return float(flat[math.floor(q * (flat.size - 1))])


def test_example_selector_shows_the_whole_name(viewer: View) -> None:
    names = viewer.page.eval_on_selector_all("#example option", "os => os.map(o => o.text)")
    assert "brightfield" in names
    need, have, scroll, client = viewer.page.evaluate(NATURAL_WIDTH, "example")
    assert scroll <= client
    assert have >= need, f"#example is {have:.1f} px wide, its longest name needs {need:.1f} px"


def test_plan_count_defaults_to_the_readmes(
    viewer: View, api: httpx.Client, answer: dict[str, Any]
) -> None:
    counts = set(re.findall(r"-F count=(\d+)", (ROOT / "README.md").read_text()))
    assert counts == {"300"}
    page = viewer.page
    assert page.input_value("#count") == "300"
    page.click("#plan")
    page.wait_for_selector("#dl-targets:not([disabled])", timeout=60_000)
    files = example_files()
    res = api.post(
        "/v1/plan",
        files={
            "image": ("brightfield.png", files["image"].read_bytes(), "image/png"),
            "contacts": ("brightfield-contacts.csv", files["contacts"].read_bytes(), "text/csv"),
        },
        data={
            "strategy": page.input_value("#strategy"),
            "count": "300",
            "pixel_size_um": answer["pixel"],
        },
    )
    assert res.status_code == 200, res.text
    assert page.evaluate("() => celldepthViewer.scene.targets") == res.json()["targets"]


def test_download_buttons_are_in_view_after_a_run(viewer: View) -> None:
    page = viewer.page
    assert page.is_enabled("#dl-tiff") and page.is_enabled("#dl-npy")
    for scroll in (0, 10_000):  # the top of the maps, then scrolled to the end
        page.evaluate("(y) => { document.querySelector('main').scrollTop = y; }", scroll)
        for name in ("dl-tiff", "dl-npy", "dl-targets"):
            box = page.locator(f"#{name}").bounding_box()
            assert box is not None, name
            assert box["x"] >= 0 and box["x"] + box["width"] <= VIEWPORT["width"], (name, box)
            assert box["y"] >= 0 and box["y"] + box["height"] <= VIEWPORT["height"], (name, box)
            centre = [box["x"] + box["width"] / 2, box["y"] + box["height"] / 2]
            hit = page.evaluate("([x, y]) => document.elementFromPoint(x, y).id", centre)
            assert hit == name, f"#{name} is covered by #{hit} (main scrolled to {scroll})"
    page.evaluate("() => { document.querySelector('main').scrollTop = 0; }")


def test_one_to_one_shows_every_pixel_once_in_both_maps(viewer: View) -> None:
    page = viewer.page
    page.click("#zoom-1")
    assert page.text_content("#zoom-level") == "100 %"
    view = page.evaluate("() => celldepthViewer.scene.view")
    for panel, raster in (("height", "#height-canvas"), ("image", "#image-canvas")):
        base = canvas_rgb(page, raster)
        shown = canvas_rgb(page, f"#panel-{panel} canvas.view")
        h, w = shown.shape[:2]
        assert w < base.shape[1] and h < base.shape[0]  # 1:1 is a crop of the 640×480 map
        u0, v0 = round(view["cx"] - w / 2), round(view["cy"] - h / 2)
        crops = [
            base[v0 + b : v0 + b + h, u0 + a : u0 + a + w] for a in (-1, 0, 1) for b in (-1, 0, 1)
        ]
        assert any(np.array_equal(shown, c) for c in crops), panel
    page.click("#zoom-fit")
    assert zoom_of(page) == 1


def test_wheel_zooms_about_the_pixel_under_the_mouse(viewer: View) -> None:
    page = viewer.page
    page.click("#zoom-fit")
    fitted = canvas_rgb(page, HEIGHT_VIEW)
    mouse = whole_px_near_a_centre(page, 200, 150)
    x, y = pixel_under(page, *mouse)
    assert abs(x - 200) <= 8 and abs(y - 150) <= 8
    for k in range(1, 5):  # each wheel notch of 300 doubles the zoom
        page.mouse.wheel(0, -300)
        page.wait_for_function(f"() => celldepthViewer.scene.view.zoom > {2**k * 0.99}")
    assert zoom_of(page) == pytest.approx(16)
    assert pixel_under(page, *mouse) == (x, y)
    shown = canvas_rgb(page, HEIGHT_VIEW)
    assert not np.array_equal(shown, fitted)
    box = page.locator(HEIGHT_VIEW).bounding_box()
    under = shown[int(mouse[1] - box["y"]), int(mouse[0] - box["x"])]
    assert tuple(under) == tuple(canvas_rgb(page, "#height-canvas")[y, x])
    page.click("#zoom-fit")


def test_drag_pans_both_maps_and_line_tool_still_draws(viewer: View) -> None:
    page = viewer.page
    page.click("#zoom-fit")
    for _ in range(3):
        page.click("#zoom-in")
    assert zoom_of(page) == pytest.approx(8)
    line = page.evaluate("() => celldepthViewer.scene.line")
    box = page.locator(HEIGHT_VIEW).bounding_box()
    scale = box["width"] / 640 * 8  # CSS px per image pixel
    mx, my = box["x"] + box["width"] / 2 + scale / 2, box["y"] + box["height"] / 2 + scale / 2
    x0, y0 = pixel_under(page, mx, my)
    page.mouse.down()
    page.mouse.move(mx - 5 * scale, my - 3 * scale, steps=6)
    page.mouse.up()
    assert pixel_under(page, mx, my) == (x0 + 5, y0 + 3)
    image = page.locator("#panel-image canvas.view").bounding_box()
    at = (image["x"] + mx - box["x"], image["y"] + my - box["y"])
    assert pixel_under(page, *at) == (x0 + 5, y0 + 3)  # the image panel moved with it
    assert page.evaluate("() => celldepthViewer.scene.line") == line  # a pan draws no line
    page.click("#tool-line")
    page.mouse.move(mx, my)
    page.mouse.down()
    page.mouse.move(mx + 4 * scale, my, steps=4)
    page.mouse.up()
    drawn = page.evaluate("() => celldepthViewer.scene.line")
    assert drawn == {"x0": x0 + 5, "y0": y0 + 3, "x1": x0 + 9, "y1": y0 + 3}
    page.click("#tool-pan")
    page.click("#zoom-fit")


def test_height_display_range_sets_the_colour_mapping(viewer: View, answer: dict[str, Any]) -> None:
    page, depth = viewer.page, answer["depth"]
    page.click("#zoom-fit")
    before = canvas_rgb(page, HEIGHT_VIEW)
    page.fill("#height-lo", "2")
    page.fill("#height-hi", "6")
    page.press("#height-hi", "Tab")
    bar = page.locator("#height-bar")
    assert (bar.get_attribute("data-lo"), bar.get_attribute("data-hi")) == ("2", "6")
    np.testing.assert_array_equal(canvas_rgb(page, "#height-canvas"), viridis_of(page, depth, 2, 6))
    assert not np.array_equal(canvas_rgb(page, HEIGHT_VIEW), before)
    page.click("#height-auto")
    lo, hi = ranked(depth, AUTO_TAIL), ranked(depth, 1 - AUTO_TAIL)
    assert float(bar.get_attribute("data-lo")) == lo and float(bar.get_attribute("data-hi")) == hi
    assert page.input_value("#height-lo") == f"{lo:.3f}"
    np.testing.assert_array_equal(
        canvas_rgb(page, "#height-canvas"), viridis_of(page, depth, lo, hi)
    )
    page.click("#height-reset")
    assert float(bar.get_attribute("data-lo")) == float(depth.min())
    assert float(bar.get_attribute("data-hi")) == float(depth.max())


def test_image_display_range_stretches_the_levels(viewer: View) -> None:
    page = viewer.page
    grey = cv2.imread(str(EXAMPLES / "brightfield.png"), cv2.IMREAD_UNCHANGED)
    assert grey is not None and grey.ndim == 2
    page.fill("#image-lo", "60")
    page.fill("#image-hi", "180")
    page.press("#image-hi", "Tab")

    def stretched(lo: float, hi: float) -> np.ndarray:
        out = np.clip(np.floor((grey.astype(np.float64) - lo) / (hi - lo) * 255 + 0.5), 0, 255)
        return np.repeat(out.astype(np.uint8)[..., None], 3, axis=2)

    np.testing.assert_array_equal(canvas_rgb(page, "#image-canvas"), stretched(60, 180))
    page.click("#image-auto")
    samples = np.repeat(grey.ravel(), 3)  # the R, G and B of every pixel
    lo, hi = ranked(samples, AUTO_TAIL), ranked(samples, 1 - AUTO_TAIL)
    assert (page.input_value("#image-lo"), page.input_value("#image-hi")) == (
        f"{lo:.0f}",
        f"{hi:.0f}",
    )
    np.testing.assert_array_equal(canvas_rgb(page, "#image-canvas"), stretched(lo, hi))
    page.click("#image-reset")
    np.testing.assert_array_equal(canvas_rgb(page, "#image-canvas")[..., 0], grey)
