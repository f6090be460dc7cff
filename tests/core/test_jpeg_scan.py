"""Tests for celldepth.core.jpeg_scan: sound JPEGs of every common layout pass, corrupt scans are
named (the cases where libjpeg itself only warns and decodes garbage)."""

from __future__ import annotations

import contextlib

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from celldepth.core import imageio
from celldepth.core.errors import CellDepthError
from celldepth.core.jpeg_scan import scan_error

LAYOUTS = {
    "default": [],
    "restart-1": [cv2.IMWRITE_JPEG_RST_INTERVAL, 1],
    "restart-7": [cv2.IMWRITE_JPEG_RST_INTERVAL, 7],
    "optimized": [cv2.IMWRITE_JPEG_OPTIMIZE, 1],
    "444": [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444],
    "422": [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_422],
    "q100": [cv2.IMWRITE_JPEG_QUALITY, 100],
    "q5": [cv2.IMWRITE_JPEG_QUALITY, 5],
}


def _image(shape: tuple[int, int], channels: int, seed: int = 0) -> np.ndarray:
    """uint8 (H, W[, C]) texture with noise: a scan with many non-zero coefficients."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]]
    grey = 128 + 60 * np.sin(xx / 7) * np.cos(yy / 11) + rng.normal(0, 8, shape)
    img = np.clip(grey, 0, 255).astype(np.uint8)
    return np.dstack([img, img[::-1], img[:, ::-1]]) if channels == 3 else img


def _jpeg(shape: tuple[int, int], channels: int, params: list[int]) -> bytes:
    ok, buf = cv2.imencode(".jpg", _image(shape, channels), params)
    assert ok
    return buf.tobytes()


def _scan_span(data: bytes) -> tuple[int, int]:
    sos = data.find(b"\xff\xda")
    start = sos + 2 + int.from_bytes(data[sos + 2 : sos + 4], "big")
    return start, data.rfind(b"\xff\xd9")


@pytest.mark.parametrize("layout", list(LAYOUTS))
@pytest.mark.parametrize("shape", [(48, 64), (37, 53), (1, 9), (201, 333)])
@pytest.mark.parametrize("channels", [1, 3])
def test_sound_jpegs_pass(layout: str, shape: tuple[int, int], channels: int) -> None:
    assert scan_error(_jpeg(shape, channels, LAYOUTS[layout])) is None


def test_progressive_is_not_checked() -> None:
    data = bytearray(_jpeg((64, 64), 3, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1]))
    start, _ = _scan_span(bytes(data))
    data[start : start + 50] = bytes(50)
    assert scan_error(bytes(data)) is None


@pytest.mark.parametrize("layout", ["default", "restart-7", "444"])
@pytest.mark.parametrize("channels", [1, 3])
@pytest.mark.parametrize("damage", ["zeros", "random", "pattern", "cut"])
def test_corrupt_scans_are_named(layout: str, channels: int, damage: str) -> None:
    data = bytearray(_jpeg((201, 333), channels, LAYOUTS[layout]))
    start, end = _scan_span(bytes(data))
    n, at = (end - start) // 3, start + (end - start) // 3
    if damage == "zeros":
        data[at : at + n] = bytes(n)
    elif damage == "random":
        data[at : at + n] = np.random.default_rng(1).integers(0, 256, n, np.uint8).tobytes()
    elif damage == "pattern":
        data[at : at + n] = b"\xaa" * n
    else:  # cut, then closed with EOI so that it does not look truncated
        data = data[:at] + b"\xff\xd9"
    reason = scan_error(bytes(data))
    assert reason is not None
    assert any(word in reason for word in ("Huffman", "ends before", "extraneous", "restart"))


def test_maximal_image_passes() -> None:
    """A 2048×2048 RGB image (the default max_pixels; 2 MB of scan data) is sound."""
    assert scan_error(_jpeg((2048, 2048), 3, [])) is None


BASE = _jpeg((24, 40), 3, [cv2.IMWRITE_JPEG_RST_INTERVAL, 2])


@settings(max_examples=300, deadline=None)
@given(
    edits=st.lists(
        st.tuples(st.integers(0, len(BASE) - 1), st.integers(0, 255)), min_size=1, max_size=8
    ),
    cut=st.integers(2, len(BASE)),
)
def test_mutated_headers_and_scans_never_raise(edits: list[tuple[int, int]], cut: int) -> None:
    """Any byte changes (frame, table and scan headers included) and any cut: a reason or None,
    never an exception (the check runs on every uploaded JPEG)."""
    data = bytearray(BASE)
    for at, value in edits:
        data[at] = value
    for candidate in (bytes(data), bytes(data[:cut])):
        reason = scan_error(candidate)
        assert reason is None or isinstance(reason, str)
        with contextlib.suppress(CellDepthError):
            imageio.decode_image(candidate)
