"""Tests for celldepth.core.imageio: every format and depth, limits, bombs, corrupt data."""

from __future__ import annotations

import io
import struct
import zlib

import cv2
import numpy as np
import pytest
import tifffile

from celldepth.core import imageio
from celldepth.core.errors import (
    InvalidInput,
    MalformedInput,
    PayloadTooLarge,
    UnsupportedMediaType,
)


def _rgb(h: int = 24, w: int = 32, dtype: type = np.uint8, channels: int = 3) -> np.ndarray:
    rng = np.random.default_rng(0)
    top = 255 if dtype == np.uint8 else 65535
    return rng.integers(0, top, size=(h, w, channels), endpoint=True).astype(dtype)


def _cv_encode(img_rgb: np.ndarray, ext: str) -> bytes:
    img = img_rgb
    if img.ndim == 3:
        code = cv2.COLOR_RGB2BGR if img.shape[2] == 3 else cv2.COLOR_RGBA2BGRA
        img = cv2.cvtColor(img, code)
    ok, buf = cv2.imencode(ext, img)
    assert ok
    return buf.tobytes()


def _tiff(img: np.ndarray, **kw: object) -> bytes:
    out = io.BytesIO()
    tifffile.imwrite(out, img, **kw)  # type: ignore[arg-type]
    return out.getvalue()


def _field(err: pytest.ExceptionInfo) -> str:
    return str(err.value.errors[0].field)


@pytest.mark.parametrize("ext", [".png", ".bmp"])
@pytest.mark.parametrize("channels", [1, 3, 4])
def test_lossless_roundtrip_8bit(ext: str, channels: int) -> None:
    img = _rgb(channels=channels)
    if channels == 1:
        img = img[..., 0]
    if ext == ".bmp" and channels == 4:
        pytest.skip("BMP has no alpha in opencv's writer")
    out = imageio.decode_image(_cv_encode(img, ext))
    assert out.dtype == np.uint8
    np.testing.assert_array_equal(out, img)


@pytest.mark.parametrize("channels", [1, 3, 4])
def test_png_16bit_keeps_depth_and_rgb_order(channels: int) -> None:
    img = _rgb(dtype=np.uint16, channels=channels)
    img = img[..., 0] if channels == 1 else img
    out = imageio.decode_image(_cv_encode(img, ".png"))
    assert out.dtype == np.uint16
    np.testing.assert_array_equal(out, img)


def test_jpeg_grey_and_rgb_decode_close() -> None:
    img = np.zeros((40, 48, 3), np.uint8)
    img[..., 0] = 200  # pure red: checks BGR → RGB
    out = imageio.decode_image(_cv_encode(img, ".jpg"))
    assert out.shape == (40, 48, 3) and out.dtype == np.uint8
    assert abs(int(out[..., 0].mean()) - 200) < 4 and out[..., 2].mean() < 10
    grey = imageio.decode_image(_cv_encode(img[..., 0], ".jpg"))
    assert grey.shape == (40, 48)


@pytest.mark.parametrize(
    ("dtype", "channels", "kw"),
    [
        (np.uint8, 1, {}),
        (np.uint16, 1, {}),
        (np.uint16, 3, {"photometric": "rgb"}),
        (np.uint8, 4, {"photometric": "rgb", "extrasamples": ["unassalpha"]}),
        (np.uint16, 1, {"compression": "zlib"}),
        (np.uint16, 3, {"photometric": "rgb", "planarconfig": "separate"}),
    ],
)
def test_tiff_variants(dtype: type, channels: int, kw: dict) -> None:
    img = _rgb(dtype=dtype, channels=channels)
    if channels == 1:
        img = img[..., 0]
    data = _tiff(np.moveaxis(img, -1, 0) if kw.get("planarconfig") else img, **kw)
    out = imageio.decode_image(data)
    assert out.dtype == dtype
    np.testing.assert_array_equal(out, img)


def test_float_tiff_is_float32() -> None:
    img = np.linspace(0, 1, 16 * 16, dtype=np.float64).reshape(16, 16)
    out = imageio.decode_image(_tiff(img))
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, img, atol=1e-6)


def test_empty_and_unknown() -> None:
    with pytest.raises(MalformedInput) as err:
        imageio.decode_image(b"")
    assert _field(err) == "image"
    with pytest.raises(UnsupportedMediaType) as err2:
        imageio.decode_image(b"GIF89a" + b"\0" * 100)
    assert _field(err2) == "image" and "png" in err2.value.errors[0].reason


def test_byte_limit() -> None:
    data = _cv_encode(_rgb(), ".png")
    with pytest.raises(PayloadTooLarge) as err:
        imageio.decode_image(data, max_bytes=len(data) - 1)
    assert "bytes" in err.value.errors[0].reason


def _png_bomb(w: int, h: int) -> bytes:
    def chunk(kind: bytes, body: bytes) -> bytes:
        crc = zlib.crc32(kind + body) & 0xFFFFFFFF
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", crc)

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    idat = zlib.compress(b"\0" * 1000)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def test_header_bombs_rejected_before_decoding() -> None:
    with pytest.raises(PayloadTooLarge) as err:
        imageio.decode_image(_png_bomb(100000, 100000))
    assert "100000×100000" in err.value.errors[0].reason
    bmp = bytearray(_cv_encode(_rgb(), ".bmp"))
    bmp[18:26] = struct.pack("<ii", 100000, -100000)
    with pytest.raises(PayloadTooLarge):
        imageio.decode_image(bytes(bmp))
    jpg = bytearray(_cv_encode(_rgb(), ".jpg"))
    sof = jpg.find(b"\xff\xc0")
    jpg[sof + 5 : sof + 9] = struct.pack(">HH", 65000, 65000)
    with pytest.raises(PayloadTooLarge):
        imageio.decode_image(bytes(jpg))
    with pytest.raises(PayloadTooLarge):
        imageio.decode_image(_tiff_header(100000, 100000))


def _tiff_header(w: int, h: int) -> bytes:
    """A little-endian TIFF whose one IFD declares w×h 8-bit grey and 1000 bytes of data."""
    tags = [(256, 4, w), (257, 4, h), (258, 3, 8), (259, 3, 1), (262, 3, 1)]
    tags += [(273, 4, 8 + 2 + 12 * 8 + 4), (278, 4, h), (279, 4, 1000)]
    ifd = struct.pack("<H", len(tags))
    for tag, kind, value in tags:
        ifd += (
            struct.pack("<HHII", tag, kind, 1, value)
            if kind == 4
            else struct.pack("<HHIHH", tag, kind, 1, value, 0)
        )
    return b"II*\x00" + struct.pack("<I", 8) + ifd + b"\0\0\0\0" + b"\0" * 1000


def test_pixel_limit_configurable() -> None:
    data = _cv_encode(_rgb(24, 32), ".png")
    with pytest.raises(PayloadTooLarge):
        imageio.decode_image(data, max_pixels=24 * 32 - 1)
    assert imageio.decode_image(data, max_pixels=24 * 32).shape == (24, 32, 3)


@pytest.mark.parametrize("size", [(1, 1), (4, 40), (40, 7)])
def test_too_small(size: tuple[int, int]) -> None:
    with pytest.raises(InvalidInput) as err:
        imageio.decode_image(_cv_encode(np.zeros(size, np.uint8), ".png"))
    assert _field(err) == "image" and "too small" in err.value.errors[0].reason


@pytest.mark.parametrize("ext", [".png", ".jpg", ".bmp", ".tif"])
def test_truncated(ext: str) -> None:
    img = _rgb(64, 64)
    data = _tiff(img, photometric="rgb") if ext == ".tif" else _cv_encode(img, ext)
    with pytest.raises(MalformedInput) as err:
        imageio.decode_image(data[: len(data) // 2])
    assert _field(err) == "image"


@pytest.mark.parametrize("ext", [".png", ".jpg", ".bmp", ".tif"])
def test_corrupt_headers(ext: str) -> None:
    img = _rgb(64, 64)
    data = _tiff(img, photometric="rgb") if ext == ".tif" else _cv_encode(img, ext)
    garbage = data[:8] + bytes(range(256)) * 4
    with pytest.raises((MalformedInput, InvalidInput, PayloadTooLarge)) as err:
        imageio.decode_image(garbage)
    assert _field(err) == "image"
    with pytest.raises(MalformedInput):
        imageio.decode_image(data[:12])


def test_depth_encoders_roundtrip() -> None:
    depth = np.array([[0.0, 1.2346], [6.5, -0.2], [70.0, np.nan]], np.float32)
    depth = np.tile(depth, (4, 4))
    png = imageio.decode_png16(imageio.encode_png16(depth))
    expected = np.clip(np.nan_to_num(depth), 0, 65.535)
    np.testing.assert_allclose(png, np.round(expected * 1000) / 1000, atol=1e-6)
    np.testing.assert_array_equal(imageio.decode_tiff_f32(imageio.encode_tiff_f32(depth)), depth)
    npy = imageio.decode_npy(imageio.encode_npy(depth))
    assert npy.dtype == np.dtype("<f4")
    np.testing.assert_array_equal(npy, depth)
    with pytest.raises(ValueError):
        imageio.encode_npy(np.zeros((2, 2, 2)))


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_lzw_tiff_from_opencv_decodes(dtype: type) -> None:
    """OpenCV writes LZW TIFFs by default; tifffile alone cannot read them without imagecodecs."""
    rng = np.random.default_rng(3)
    img: np.ndarray = rng.integers(0, 200, size=(40, 50)).astype(dtype)
    ok, buf = cv2.imencode(".tif", img)
    assert ok
    out = imageio.decode_image(buf.tobytes())
    assert out.dtype == dtype
    np.testing.assert_array_equal(out, img)


def test_truncated_lzw_tiff_is_malformed() -> None:
    img = np.arange(64 * 64, dtype=np.uint16).reshape(64, 64)
    ok, buf = cv2.imencode(".tif", img)
    assert ok
    with pytest.raises(MalformedInput, match="image"):
        imageio.decode_image(buf.tobytes()[: len(buf) // 2])


def _decoded_peak(data: bytes, **limits: int) -> tuple[Exception | None, int]:
    """(error of decode_image, peak bytes numpy allocated meanwhile: tracemalloc sees them)."""
    import tracemalloc

    tracemalloc.start()
    try:
        imageio.decode_image(data, **limits)
        error = None
    except Exception as exc:  # the caller asserts the type
        error = exc
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return error, peak


def test_many_sample_tiff_bomb_is_413_before_decoding() -> None:
    """2048×2048 × 64 uint16 samples is 512 MiB decoded from a 0.6 MB file: refused unread."""
    out = io.BytesIO()
    bomb = np.zeros((2048, 2048, 64), np.uint16)
    tifffile.imwrite(out, bomb, photometric="minisblack", planarconfig="contig", compression="zlib")
    del bomb
    data = out.getvalue()
    assert len(data) < 1_000_000
    error, peak = _decoded_peak(data, max_pixels=2048 * 2048)
    assert isinstance(error, PayloadTooLarge), error
    assert error.errors[0].field == "image" and "64 samples" in error.errors[0].reason
    assert peak < 32 * 1024 * 1024, f"{peak} bytes allocated before refusing"


def _with_sof_components(jpg: bytes, components: int) -> bytes:
    sof = jpg.find(b"\xff\xc0")
    return jpg[: sof + 9] + bytes([components]) + jpg[sof + 10 :]


@pytest.mark.parametrize("fmt", ["png16-rgba", "bmp32", "jpeg-components", "tiff-rgba16"])
def test_decoded_bytes_bound_each_format(fmt: str) -> None:
    """max_decoded_bytes (from the header: w × h × samples × bytes) holds for every format."""
    rgba16 = _rgb(64, 64, np.uint16, channels=4)
    data = {
        "png16-rgba": lambda: _cv_encode(rgba16, ".png"),
        "bmp32": lambda: _cv_encode(_rgb(64, 64, channels=4), ".bmp"),
        "jpeg-components": lambda: _with_sof_components(_cv_encode(_rgb(64, 64), ".jpg"), 200),
        "tiff-rgba16": lambda: _tiff(rgba16, photometric="rgb", extrasamples=[2]),
    }[fmt]()
    limit = 64 * 64 * 3  # fewer bytes than any of them decodes to
    with pytest.raises(PayloadTooLarge) as err:
        imageio.decode_image(data, max_decoded_bytes=limit)
    assert _field(err) == "image" and "bytes" in err.value.errors[0].reason
    if fmt != "jpeg-components":  # the others are real images within the default budget
        assert imageio.decode_image(data).shape[:2] == (64, 64)


def test_default_decoded_budget_is_16bit_rgba_of_max_pixels() -> None:
    data = _cv_encode(_rgb(32, 32, np.uint16, channels=4), ".png")
    assert imageio.decode_image(data, max_pixels=32 * 32).shape == (32, 32, 4)
    tiff = _tiff(np.zeros((32, 32, 5), np.uint16), photometric="minisblack", planarconfig="contig")
    with pytest.raises(PayloadTooLarge):  # 5 samples × 2 bytes > 4 × 2 per allowed pixel
        imageio.decode_image(tiff, max_pixels=32 * 32)


def test_png_bytes_after_iend_are_ignored() -> None:
    img = _rgb(24, 32)
    data = _cv_encode(img, ".png")
    for tail in (b"\0" * 100, b"trailing junk" * 20, b"junk after IEND" * 9):
        np.testing.assert_array_equal(imageio.decode_image(data + tail), img)
    with pytest.raises(MalformedInput):
        imageio.decode_image(data[:-12])  # IEND cut off: truncated


def test_jpeg_with_corrupt_scan_is_malformed() -> None:
    data = bytearray(_cv_encode(_rgb(64, 64), ".jpg"))
    start = data.find(b"\xff\xda") + 20
    data[start : start + 200] = bytes(200)
    with pytest.raises(MalformedInput) as err:
        imageio.decode_image(bytes(data))
    assert _field(err) == "image" and "corrupt JPEG" in err.value.errors[0].reason
