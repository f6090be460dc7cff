"""The viewer page in a real headless Chromium against a live ``celldepth serve``.

The page runs the bright-field example (one click after the token prompt); the tests compare
what it holds and draws with the API's own answer to the same request made here over httpx.
"""

from __future__ import annotations

import io
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import httpx
import numpy as np
import pytest
import tifffile

from tests.browser.conftest import EXAMPLES, Live
from tests.browser.pages import (
    VIEWPORT,
    View,
    distinct_colours,
    open_viewer,
    page_floats,
    pixel_to_mouse,
    run_example,
)

pytestmark = pytest.mark.browser
# viridis entries 0, 128, 255 (matplotlib's table, 8 bits)
VIRIDIS_ANCHORS = {0: (68, 1, 84), 128: (33, 145, 140), 255: (253, 231, 37)}


@pytest.fixture(scope="module")
def viewer(browser: Any, live: Live, report: dict[str, float]) -> Iterator[View]:
    """The page after one click on "Run example" (bright-field, preselected)."""
    view = open_viewer(browser, live)
    report["page load to ready (token prompt answered)"] = view.load_s
    assert view.page.input_value("#example") == "brightfield"
    report["bright-field example through the page"] = run_example(view)
    yield view
    view.context.close()
    assert not view.errors, view.errors


def test_example_map_is_the_api_answer(viewer: View, answer: dict[str, Any]) -> None:
    depth = page_floats(viewer.page, "depth")
    assert depth.size == answer["depth"].size
    np.testing.assert_allclose(depth.reshape(answer["depth"].shape), answer["depth"], atol=1e-4)
    result = viewer.page.evaluate("() => window.celldepthViewer.result")
    assert result["contacts_used"] == answer["contacts_used"]
    assert result["pixel_size_um"] == pytest.approx(float(answer["pixel"]))


def test_height_canvas_is_viridis_of_the_api_depth(viewer: View, answer: dict[str, Any]) -> None:
    lut = np.array(viewer.page.evaluate("() => Array.from(celldepthViewer.luts.viridis)"))
    lut = lut.reshape(256, 3)
    for index, rgb in VIRIDIS_ANCHORS.items():
        assert tuple(lut[index]) == rgb
    depth = answer["depth"].astype(np.float64)
    lo, hi = float(depth.min()), float(depth.max())
    bar = viewer.page.locator("#height-bar")
    assert float(bar.get_attribute("data-lo")) == pytest.approx(lo, abs=1e-6)
    assert float(bar.get_attribute("data-hi")) == pytest.approx(hi, abs=1e-6)
    rng = np.random.default_rng(3)
    ys = [*rng.integers(0, depth.shape[0], 12), *np.unravel_index(depth.argmax(), depth.shape)[:1]]
    xs = [*rng.integers(0, depth.shape[1], 12), *np.unravel_index(depth.argmax(), depth.shape)[1:]]
    pixels = viewer.page.evaluate(
        """([xs, ys]) => {
          const ctx = document.getElementById("height-canvas").getContext("2d");
          return xs.map((x, i) => Array.from(ctx.getImageData(x, ys[i], 1, 1).data.slice(0, 3)));
        }""",
        [[int(x) for x in xs], [int(y) for y in ys]],
    )
    for x, y, rgb in zip(xs, ys, pixels, strict=True):
        k = int(np.clip(np.round((depth[y, x] - lo) / (hi - lo) * 255), 0, 255))
        assert tuple(rgb) == tuple(lut[k]), (x, y, depth[y, x])


def test_hover_shows_the_api_height(viewer: View, answer: dict[str, Any]) -> None:
    depth, truth = answer["depth"], answer["truth"]
    peak = np.unravel_index(depth.argmax(), depth.shape)
    for y, x in [(int(peak[0]), int(peak[1])), (17, 600)]:
        viewer.page.mouse.move(*pixel_to_mouse(viewer.page, "#height-canvas", x, y, depth.shape))
        readout = viewer.page.locator("#readout")
        assert readout.get_attribute("data-x") == str(x)
        assert readout.get_attribute("data-y") == str(y)
        assert float(readout.get_attribute("data-height")) == float(depth[y, x])
        assert float(readout.get_attribute("data-truth")) == float(truth[y, x])
        assert f"height {depth[y, x]:.3f} µm" in readout.text_content()


def test_drag_draws_a_profile_in_um(viewer: View, answer: dict[str, Any]) -> None:
    depth, page = answer["depth"], viewer.page
    (x0, y0), (x1, y1) = (40, 400), (600, 90)
    page.click("#tool-line")  # a drag pans by default
    page.mouse.move(*pixel_to_mouse(page, "#height-canvas", x0, y0, depth.shape))
    page.mouse.down()
    page.mouse.move(*pixel_to_mouse(page, "#height-canvas", x1, y1, depth.shape), steps=8)
    page.mouse.up()
    prof = page.evaluate(
        "() => { const p = celldepthViewer.profile; return {line: p.line, "
        "d: Array.from(p.distances), v: Array.from(p.values[0]), t: Array.from(p.values[1])}; }"
    )
    assert prof["line"] == {"x0": x0, "y0": y0, "x1": x1, "y1": y1}
    assert page.input_value("#p-x1") == str(x1)
    length_um = np.hypot(x1 - x0, y1 - y0) * float(answer["pixel"])
    assert prof["d"][-1] == pytest.approx(length_um, rel=1e-5)
    assert prof["v"][0] == pytest.approx(float(depth[y0, x0]), abs=1e-5)
    assert prof["v"][-1] == pytest.approx(float(depth[y1, x1]), abs=1e-5)
    assert prof["t"][-1] == pytest.approx(float(answer["truth"][y1, x1]), abs=1e-5)


def test_error_panel_reports_the_mae(viewer: View, answer: dict[str, Any]) -> None:
    assert viewer.page.is_visible("#panel-error")
    diff = answer["depth"].astype(np.float64) - answer["truth"].astype(np.float64)
    err = np.abs(diff).astype(np.float32)  # the page keeps |error| as float32
    note = viewer.page.text_content("#error-note")
    assert f"MAE {err.astype(np.float64).mean():.3f} µm" in note
    assert f"RMSE {np.sqrt(np.mean(diff**2)):.3f} µm" in note
    np.testing.assert_array_equal(page_floats(viewer.page, "error"), err.ravel())


def test_uncertainty_panel_follows_the_answer(viewer: View, answer: dict[str, Any]) -> None:
    assert viewer.page.is_visible("#panel-uncertainty") == ("uncertainty_b64" in answer)


def test_surface_view_draws(viewer: View, shots: Path) -> None:
    page = viewer.page
    page.click("#toggle-3d")
    assert page.get_attribute("#toggle-3d", "aria-pressed") == "true"
    path = shots / "surface.png"
    page.locator("#surface-canvas").screenshot(path=str(path))
    assert distinct_colours(path) > 200


def test_planned_targets_are_the_apis(
    viewer: View, api: httpx.Client, answer: dict[str, Any]
) -> None:
    page = viewer.page
    enum = api.get("/openapi.json").json()["paths"]["/v1/plan"]["post"]["requestBody"]
    enum = enum["content"]["multipart/form-data"]["schema"]["properties"]["strategy"]["enum"]
    options = page.eval_on_selector_all("#strategy option", "os => os.map(o => o.value)")
    assert options == enum
    page.select_option("#strategy", "uniform")
    page.fill("#count", "25")
    page.click("#plan")
    page.wait_for_selector("#dl-targets:not([disabled])", timeout=60_000)
    shown = page.evaluate("() => celldepthViewer.scene.targets")
    image = (EXAMPLES / "brightfield.png").read_bytes()
    res = api.post(
        "/v1/plan",
        files={"image": ("brightfield.png", image, "image/png")},
        data={"strategy": "uniform", "count": "25", "pixel_size_um": answer["pixel"]},
    )
    assert res.status_code == 200, res.text
    assert shown == res.json()["targets"]
    with page.expect_download() as dl:
        page.click("#dl-targets")
    rows = Path(dl.value.path()).read_text().splitlines()
    assert rows[0] == "x,y,region"
    assert rows[1:] == [f"{t['x']},{t['y']},{t['region']}" for t in shown]


def test_downloads_hold_the_map(viewer: View, answer: dict[str, Any]) -> None:
    page = viewer.page
    with page.expect_download() as dl:
        page.click("#dl-npy")
    npy = np.load(dl.value.path())
    assert npy.dtype == np.float32 and npy.shape == answer["depth"].shape
    np.testing.assert_allclose(npy, answer["depth"], atol=1e-4)
    with page.expect_download(timeout=120_000) as dl:
        page.click("#dl-tiff")
    tif = tifffile.imread(io.BytesIO(Path(dl.value.path()).read_bytes()))
    np.testing.assert_allclose(tif, answer["depth"], atol=1e-4)


def test_screenshot_of_the_page_is_not_blank(viewer: View, shots: Path) -> None:
    path = shots / "viewer.png"
    viewer.page.screenshot(path=str(path))
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert img is not None
    assert img.shape[:2] == (VIEWPORT["height"], VIEWPORT["width"])
    colours, counts = np.unique(img.reshape(-1, 3), axis=0, return_counts=True)
    assert len(colours) > 2000
    assert 1.0 - counts.max() / counts.sum() > 0.4  # the background is under 60 % of it
    panel = shots / "height.png"
    viewer.page.locator("#panel-height").screenshot(path=str(panel))
    assert distinct_colours(panel) > 200
