"""The viewer with the user's own files: a bad contacts row (the API's problem on the page) and
an LZW TIFF image with a .npy true height map (decoded in the page)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import httpx
import numpy as np
import pytest
import tifffile

from tests.browser.conftest import Live, example_files
from tests.browser.pages import open_viewer, page_floats

pytestmark = pytest.mark.browser


def test_bad_contacts_row_shows_the_problem(
    browser: Any, live: Live, api: httpx.Client, tmp_path: Path
) -> None:
    bad = tmp_path / "bad-contacts.csv"
    bad.write_text("x,y,height_um\n10,20,1.5\n30,40,abc\n50,60,2.0\n")
    image = example_files()["image"]
    view = open_viewer(browser, live)
    page = view.page
    try:
        page.set_input_files("#image-file", str(image))
        page.set_input_files("#contacts-file", str(bad))
        page.wait_for_selector("#image-note:has-text('640')")
        page.click("#complete")
        page.wait_for_selector("#problem", state="visible", timeout=60_000)
        res = api.post(
            "/v1/complete",
            files={"image": ("i.png", image.read_bytes()), "contacts": ("c.csv", bad.read_bytes())},
        )
        problem = res.json()
        assert res.status_code == 422 and problem["errors"]
        assert page.text_content("#problem-title") == f"{problem['title']} (422)"
        assert page.text_content("#problem-detail") == problem["detail"]
        items = page.eval_on_selector_all("#problem-errors li", "ls => ls.map(l => l.textContent)")
        assert items == [f"{e['field']}[{e['index']}]: {e['reason']}" for e in problem["errors"]]
        assert page.is_disabled("#dl-npy")
        page.reload()  # the token stays for the tab: no second prompt
        page.wait_for_selector("body[data-state=ready]", timeout=30_000)
        assert not page.is_visible("#token-dialog")
        assert page.text_content("#model-info").startswith("model ")
    finally:
        view.context.close()
    assert not view.errors, view.errors


def test_lzw_tiff_image_and_npy_truth(
    browser: Any, live: Live, answer: dict[str, Any], tmp_path: Path
) -> None:
    grey = cv2.imread(str(example_files()["image"]), cv2.IMREAD_UNCHANGED)
    assert grey is not None and grey.dtype == np.uint8 and grey.ndim == 2
    image, truth = tmp_path / "bright.tif", tmp_path / "truth.npy"
    assert cv2.imwrite(str(image), grey)  # OpenCV writes LZW with the horizontal predictor
    assert tifffile.TiffFile(image).pages[0].compression == 5
    np.save(truth, answer["truth"])
    view = open_viewer(browser, live)
    page = view.page
    try:
        page.fill("#pixel-size", answer["pixel"])
        page.set_input_files("#image-file", str(image))
        page.wait_for_selector("#image-note:has-text('TIFF 640')")
        shown = page.evaluate(
            """() => { const c = document.getElementById("image-canvas");
              const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
              return Array.from(d.filter((_, i) => i % 4 === 0)); }"""
        )
        np.testing.assert_array_equal(np.array(shown).reshape(grey.shape), grey)
        page.set_input_files("#contacts-file", str(example_files()["contacts"]))
        page.set_input_files("#truth-file", str(truth))
        page.click("#complete")
        page.wait_for_selector("body[data-result][data-state=done]", timeout=180_000)
        np.testing.assert_allclose(page_floats(page, "depth"), answer["depth"].ravel(), atol=1e-4)
        assert page.is_visible("#panel-error")
        err = np.abs(answer["depth"].astype(np.float64) - answer["truth"]).astype(np.float32)
        np.testing.assert_allclose(page_floats(page, "error"), err.ravel(), atol=1e-4)
    finally:
        view.context.close()
    assert not view.errors, view.errors
