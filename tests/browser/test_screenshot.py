"""docs/viewer.png, the README's picture of the viewer, is made by tests/browser/make_screenshot.py
and must not go stale: its text chunks name the model it was made with, which must be the
bundled model's card, and the texts the page showed, which must be what the page shows now."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from PIL import Image

from tests.browser.conftest import Live
from tests.browser.make_screenshot import CARD_KEYS, VIEWPORT, read_stamp, save, shoot

ROOT = Path(__file__).resolve().parents[2]
SCREENSHOT = ROOT / "docs" / "viewer.png"
CARD = ROOT / "service" / "models" / "celldepth-default.json"
REMAKE = "remake it with `.venv/bin/python -m tests.browser.make_screenshot`"


@pytest.fixture(scope="module")
def card() -> dict[str, Any]:
    data: dict[str, Any] = json.loads(CARD.read_text())
    return data


def test_screenshot_was_made_with_the_bundled_model(card: dict[str, Any]) -> None:
    stamp = read_stamp(SCREENSHOT)
    made_with = {k: stamp.get(k) for k in CARD_KEYS}
    assert made_with == {k: str(card[k]) for k in CARD_KEYS}, (
        f"docs/viewer.png shows model {made_with['version']} "
        f"(sha256 {str(made_with['sha256'])[:12]}), the card is {card['version']} "
        f"({card['sha256'][:12]}): {REMAKE}"
    )
    with Image.open(SCREENSHOT) as img:
        assert img.size == (VIEWPORT["width"], VIEWPORT["height"])


def test_screenshot_shows_the_bundled_models_version(card: dict[str, Any]) -> None:
    stamp = read_stamp(SCREENSHOT)
    assert stamp.get("model_line", "").startswith(f"model {card['name']} {card['version']} · "), (
        f"docs/viewer.png's model line is {stamp.get('model_line')!r}: {REMAKE}"
    )
    assert f" · tta {card['tta']} · " in stamp["model_line"]
    assert f", tta {card['tta']} · " in stamp["height_note"]


@pytest.mark.browser
def test_a_screenshot_made_now_says_what_the_committed_one_says(
    browser: Any, live: Live, shots: Path
) -> None:
    png, stamp = shoot(browser, live.base_url, live.token)
    assert stamp["model_line"] and stamp["error_note"] and "MAE" in stamp["error_note"]
    assert stamp == read_stamp(SCREENSHOT), f"docs/viewer.png is stale: {REMAKE}"
    save(png, stamp, shots / "viewer.png")
    assert read_stamp(shots / "viewer.png") == stamp
    with Image.open(shots / "viewer.png") as img:
        assert img.size == (VIEWPORT["width"], VIEWPORT["height"]) and img.mode == "P"
