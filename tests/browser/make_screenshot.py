"""Screenshot of the viewer at 1280×800 after the bright-field example (the README's figure).

    python -m tests.browser.make_screenshot [docs/viewer.png]

Starts ``celldepth serve`` (the bundled model) on free loopback ports, runs the example in
headless Chromium (``CHROMIUM``, default /usr/bin/chromium), plans 40 ``regions`` targets, shows
the 3-D view, hovers a cell top, and writes the PNG reduced to a dithered 256-colour palette
(Pillow) so that it stays small (under 200 KiB). Remake it whenever the bundled model's card
(service/models/celldepth-default.json) or the viewer changes.

The PNG says what it shows in text chunks (``celldepth:*``, see :data:`STAMP_KEYS`): the model's
name, version, file sha256 and weights sha256 as the server reported them, and the page's model
line, height-map note and error note as drawn; tests/browser/test_screenshot.py compares them
with the bundled model's card and with what the page shows now.
"""

from __future__ import annotations

import argparse
import io
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx
from PIL import Image, PngImagePlugin

from tests.browser.conftest import launch_chromium, start_server, stop_server

if TYPE_CHECKING:
    from playwright.sync_api import Browser, ViewportSize

VIEWPORT: ViewportSize = {"width": 1280, "height": 800}
DEFAULT_OUT = Path(__file__).resolve().parents[2] / "docs" / "viewer.png"
PREFIX = "celldepth:"
# what the server said (GET /v1/model/card) and what the page showed (element ids)
CARD_KEYS = ("name", "version", "sha256", "weights_sha256")
PAGE_TEXTS = {"model_line": "model-info", "height_note": "height-note", "error_note": "error-note"}
STAMP_KEYS = (*CARD_KEYS, *PAGE_TEXTS)


def _served_card(base_url: str, token: str) -> dict[str, str]:
    res = httpx.get(
        f"{base_url}/v1/model/card", headers={"Authorization": f"Bearer {token}"}, timeout=30.0
    )
    res.raise_for_status()
    card: dict[str, Any] = res.json()
    weights = card.get("metadata", {}).get("weights_sha256")
    return {k: str(card[k]) for k in CARD_KEYS[:3]} | {"weights_sha256": str(weights)}


def shoot(browser: Browser, base_url: str, token: str) -> tuple[bytes, dict[str, str]]:
    """PNG bytes of the page after the example run, and its stamp (:data:`STAMP_KEYS`)."""
    page = browser.new_page(viewport=VIEWPORT)
    try:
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
        texts = {k: page.text_content(f"#{id_}") or "" for k, id_ in PAGE_TEXTS.items()}
    finally:
        page.close()
    return png, _served_card(base_url, token) | texts


def save(png: bytes, stamp: dict[str, str], out: Path) -> None:
    """Write ``png`` as a 256-colour PNG with ``stamp`` in its text chunks."""
    info = PngImagePlugin.PngInfo()
    for key in STAMP_KEYS:
        info.add_text(PREFIX + key, stamp[key])  # tEXt (iTXt where the text is not Latin-1)
    rgb = Image.open(io.BytesIO(png)).convert("RGB")
    palette = rgb.quantize(256, method=Image.Quantize.MEDIANCUT)
    reduced = rgb.quantize(palette=palette, dither=Image.Dither.FLOYDSTEINBERG)
    reduced.save(out, optimize=True, pnginfo=info)


def read_stamp(path: Path) -> dict[str, str]:
    """The ``celldepth:*`` text chunks of a PNG, without the prefix (empty when it has none)."""
    with Image.open(path) as img:
        img.load()
        chunks = getattr(img, "text", {})
    return {k.removeprefix(PREFIX): str(v) for k, v in chunks.items() if k.startswith(PREFIX)}


def make(out: Path) -> dict[str, str]:
    """Start a server, shoot the page, write ``out``; returns the stamp."""
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory(prefix="celldepth-shot-") as tmp:
        proc, base_url = start_server(Path(tmp), "screenshot")
        try:
            with sync_playwright() as p:
                browser = launch_chromium(p)
                try:
                    png, stamp = shoot(browser, base_url, "screenshot")
                finally:
                    browser.close()
        finally:
            stop_server(proc)
    save(png, stamp, out)
    return stamp


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, nargs="?", default=DEFAULT_OUT, help="PNG to write")
    args = parser.parse_args(argv)
    stamp = make(args.out)
    print(
        f"{args.out}: {args.out.stat().st_size / 1024:.0f} KiB, model {stamp['name']} "
        f"{stamp['version']} (sha256 {stamp['sha256'][:12]})"
    )


if __name__ == "__main__":
    main()
