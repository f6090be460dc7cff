"""Screenshot of the viewer at 1280×800 after the bright-field example (the docs' figure).

    python -m tests.browser.make_screenshot docs/viewer.png

Starts ``celldepth serve`` on free loopback ports, runs the example in headless Chromium
(``CHROMIUM``, default /usr/bin/chromium), plans 40 ``regions`` targets, shows the 3-D view,
hovers a cell top, and writes the PNG reduced to a dithered 256-colour palette (Pillow) so that
it stays small (about 150 KiB).
"""

from __future__ import annotations

import argparse
import io
import tempfile
from pathlib import Path

from PIL import Image
from playwright.sync_api import ViewportSize, sync_playwright

from tests.browser.conftest import CHROMIUM, start_server, stop_server

VIEWPORT: ViewportSize = {"width": 1280, "height": 800}


def shoot(base_url: str, token: str) -> bytes:
    """PNG bytes of the page after the example run."""
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True)
        page = browser.new_page(viewport=VIEWPORT)
        page.goto(f"{base_url}/")
        page.wait_for_selector("#token-dialog[open]")
        page.fill("#token-input", token)
        page.press("#token-input", "Enter")
        page.wait_for_selector("body[data-state=ready]")
        page.click("#run-example")
        page.wait_for_selector("body[data-result][data-state=done]", timeout=180_000)
        page.fill("#count", "40")
        page.click("#plan")
        page.wait_for_selector("#dl-targets:not([disabled])", timeout=60_000)
        page.click("#toggle-3d")
        box = page.locator("#height-canvas").bounding_box()
        assert box is not None
        page.mouse.move(box["x"] + box["width"] * 0.45, box["y"] + box["height"] * 0.3)
        page.evaluate("() => { document.querySelector('aside').scrollTop = 0; }")
        png = page.screenshot()
        browser.close()
    return png


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="PNG to write")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="celldepth-shot-") as tmp:
        proc, base_url = start_server(Path(tmp), "screenshot")
        try:
            png = shoot(base_url, "screenshot")
        finally:
            stop_server(proc)
    rgb = Image.open(io.BytesIO(png)).convert("RGB")
    palette = rgb.quantize(256, method=Image.Quantize.MEDIANCUT)
    rgb.quantize(palette=palette, dither=Image.Dither.FLOYDSTEINBERG).save(args.out, optimize=True)
    print(f"{args.out}: {args.out.stat().st_size / 1024:.0f} KiB")


if __name__ == "__main__":
    main()
