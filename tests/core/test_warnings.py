"""Request warnings (celldepth.core.warnings): µm sent as pixels, clustered contacts, no px size."""

from __future__ import annotations

import numpy as np
import pytest

from celldepth.core import uncertainty
from celldepth.core.warnings import (
    KINDS,
    RequestWarning,
    box_fraction,
    doubting_code,
    from_header,
    input_in_doubt,
    look_like_um,
    request_warnings,
    self_check_skipped,
    to_header,
)

SHAPE = (480, 640)  # (H, W) pixels


def spread_contacts(
    rng: np.random.Generator, n: int = 300, shape: tuple[int, int] = SHAPE
) -> np.ndarray:
    """(n, 3) contacts uniform over the frame, corners included: x px, y px, height µm."""
    h, w = shape
    pts = np.column_stack([rng.uniform(0, w - 1, n), rng.uniform(0, h - 1, n), rng.random(n)])
    pts[:4, :2] = [[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1]]
    return pts


def codes(points: np.ndarray, px: float, given: bool = True) -> list[str]:
    return [w.code for w in request_warnings(points, SHAPE, px, given)]


@pytest.mark.parametrize("px", [0.1465, 0.293, 0.45])
def test_um_sent_as_pixels_is_named(px: float) -> None:
    pts = spread_contacts(np.random.default_rng(1))
    um = pts.copy()
    um[:, :2] *= px  # what a rig sends when it forgets to divide by the pixel size
    assert codes(um, px) == ["contacts_look_like_um"]
    warning = request_warnings(um, SHAPE, px, True)[0]
    assert f"{px:g} µm/px" in warning.message and "pixels" in warning.message


@pytest.mark.parametrize("px", [0.1465, 0.293, 0.586, 2.0])
def test_contacts_over_the_frame_give_no_warning(px: float) -> None:
    assert codes(spread_contacts(np.random.default_rng(2)), px) == []


def test_corner_rule_needs_every_contact_in_the_corner() -> None:
    px = 0.293
    um = spread_contacts(np.random.default_rng(3))
    um[:, :2] *= px
    assert look_like_um(um, SHAPE, px)
    um[7, :2] = [400.0, 20.0]  # one contact outside the corner
    assert not look_like_um(um, SHAPE, px)
    # the corner rule is off for coarse pixels, where the corner would be most of the frame
    assert not look_like_um(um[um[:, 0] < 100], SHAPE, 0.586)


def test_clustered_contacts_away_from_the_corner() -> None:
    rng = np.random.default_rng(4)
    pts = np.column_stack([rng.uniform(300, 400, 50), rng.uniform(200, 260, 50), rng.random(50)])
    pts[:2, :2] = [[300, 200], [400, 260]]  # the box: 101 x 61 whole pixels
    assert box_fraction(pts, SHAPE) == pytest.approx(101 * 61 / (480 * 640))
    assert codes(pts, 0.293) == ["contacts_clustered"]
    wide = np.column_stack([rng.uniform(100, 500, 50), rng.uniform(100, 360, 50), rng.random(50)])
    assert codes(wide, 0.293) == []


def test_missing_pixel_size_is_named_with_the_value_used() -> None:
    pts = spread_contacts(np.random.default_rng(5))
    found = request_warnings(pts, SHAPE, 0.293, False)
    assert [w.code for w in found] == ["pixel_size_default"]
    assert "0.293" in found[0].message
    # both kinds at once, contacts first
    um = pts.copy()
    um[:, :2] *= 0.293
    assert codes(um, 0.293, given=False) == ["contacts_look_like_um", "pixel_size_default"]


def test_every_warning_has_a_kind_and_only_um_as_pixels_doubts_the_input() -> None:
    pts = spread_contacts(np.random.default_rng(6))
    um = pts.copy()
    um[:, :2] *= 0.293
    sent = [
        *request_warnings(um, SHAPE, 0.293, False),
        *request_warnings(pts * [0.1, 0.1, 1] + [300, 200, 0], SHAPE, 0.293, True),  # clustered
        uncertainty.omitted_warning(SHAPE, 1000),
        self_check_skipped(12, 20),
    ]
    assert {w.code for w in sent} == set(KINDS)
    assert doubting_code(sent) == "contacts_look_like_um" and doubting_code(sent[1:]) is None
    assert [w.code for w in sent if w.doubts_input] == ["contacts_look_like_um"]
    assert input_in_doubt(sent) and not input_in_doubt(sent[1:])
    assert not RequestWarning("from_a_newer_server", "m").doubts_input


@pytest.mark.parametrize(
    "message",
    [
        "all 12 contacts lie in the top-left 19x14 px, as contacts in µm would at 0.293 µm/px",
        "100 % sure, a=b, 50%2C literally",
        "  edge spaces  ",
        "",
        "émoji 🧫 and\ttab\nnewline",
    ],
)
def test_header_form_is_ascii_and_round_trips(message: str) -> None:
    warnings = [RequestWarning("contacts_look_like_um", message), RequestWarning("b_c", "x, y")]
    value = to_header(warnings)
    assert value.isascii() and value.isprintable()
    assert "µ" not in value and value.count(", ") == 1  # commas inside a message are encoded
    assert from_header(value) == warnings
    assert from_header(" " + value.replace(", ", " ,  ") + " ") == warnings  # spaces at commas
