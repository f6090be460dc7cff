"""Hostile image files, made here (numpy, OpenCV, tifffile, hand-built headers): malformed,
truncated, wrong magic, bombs in the header or in the compressed data, unusual depths.

``IMAGES``: name -> (file bytes, (H, W) that contacts must fit, HTTP status the server answers).
Every non-200 names the field ``image``.
"""

from __future__ import annotations

import io
import struct
import zlib

import cv2
import numpy as np
import tifffile

SHAPE = (48, 64)
MAX_SIDE = 2048  # the suite's server has max_pixels = 2048 × 2048


def smooth(shape: tuple[int, int] = SHAPE, channels: int = 0, dtype: type = np.uint8) -> np.ndarray:
    """A dish-like image (H, W[, C]): a blob on a gradient plus a little seeded noise."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    img = (
        0.4
        + 0.2 * xx / max(w, 1)
        + 0.3 * np.exp(-((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / (h * w / 8))
    )
    img += np.random.default_rng(h * 7919 + w).normal(0, 0.01, shape)
    out = (np.clip(img, 0, 1) * np.iinfo(dtype).max).astype(dtype)
    return np.repeat(out[..., None], channels, axis=2) if channels else out


def encode(img: np.ndarray, ext: str = ".png", params: list[int] | None = None) -> bytes:
    ok, buf = cv2.imencode(ext, img, params or [])
    assert ok, ext
    return buf.tobytes()


def tiff(img: np.ndarray, **kw: object) -> bytes:
    out = io.BytesIO()
    tifffile.imwrite(out, img, **kw)  # type: ignore[arg-type]
    return out.getvalue()


def chunk(kind: bytes, data: bytes) -> bytes:
    crc = zlib.crc32(kind + data) & 0xFFFFFFFF
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)


def png_raw(w: int, h: int, depth: int, colour: int, rows: bytes, crc_ok: bool = True) -> bytes:
    """A PNG from its parts: IHDR (w, h, bit depth, colour type), one IDAT of ``rows``."""
    ihdr = chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0, 0))
    if not crc_ok:
        ihdr = ihdr[:-4] + b"\0\0\0\0"
    return b"\x89PNG\r\n\x1a\n" + ihdr + chunk(b"IDAT", rows) + chunk(b"IEND", b"")


def zeros_bomb(w: int, h: int, depth: int = 16, colour: int = 6) -> bytes:
    """A PNG whose IDAT is all-zero rows of w × h pixels: tiny file, large decoded image."""
    row = b"\0" * (1 + w * {0: 1, 2: 3, 4: 2, 6: 4}[colour] * depth // 8)
    comp = zlib.compressobj(9)
    data = b"".join(comp.compress(row) for _ in range(h)) + comp.flush()
    return png_raw(w, h, depth, colour, data)


def tiff_header(w: int, h: int, samples: int = 1, bits: int = 8) -> bytes:
    """A little-endian TIFF whose one IFD declares w × h × samples and 1000 bytes of data."""
    tags = [(256, 4, w), (257, 4, h), (258, 3, bits), (259, 3, 1), (262, 3, 1), (277, 3, samples)]
    tags += [(273, 4, 8 + 2 + 12 * 9 + 4), (278, 4, h), (279, 4, 1000)]
    ifd = struct.pack("<H", len(tags))
    for tag, kind, value in tags:
        packed = struct.pack("<I", value) if kind == 4 else struct.pack("<HH", value, 0)
        ifd += struct.pack("<HHI", tag, kind, 1) + packed
    return b"II*\x00" + struct.pack("<I", 8) + ifd + b"\0\0\0\0" + b"\0" * 1000


def _jpeg_scan_damaged(kind: str) -> bytes:
    data = bytearray(encode(smooth((96, 128), 3), ".jpg", [cv2.IMWRITE_JPEG_QUALITY, 95]))
    sos = data.find(b"\xff\xda")
    start = sos + 2 + int.from_bytes(data[sos + 2 : sos + 4], "big")
    end = data.rfind(b"\xff\xd9")
    n, at = (end - start) // 3, start + (end - start) // 3
    if kind == "zeros":
        data[at : at + n] = bytes(n)
    elif kind == "random":
        data[at : at + n] = np.random.default_rng(3).integers(0, 256, n, np.uint8).tobytes()
    else:
        data = data[:at] + b"\xff\xd9"
    return bytes(data)


def _patched(data: bytes, at: int, new: bytes) -> bytes:
    return data[:at] + new + data[at + len(new) :]


def _sof(data: bytes) -> int:
    return data.find(b"\xff\xc0")


def _build() -> dict[str, tuple[bytes, tuple[int, int], int]]:
    png = encode(smooth())
    jpg = encode(smooth(SHAPE, 3), ".jpg")
    bmp = encode(smooth(SHAPE, 3), ".bmp")
    tif = tiff(smooth())
    big = (MAX_SIDE, MAX_SIDE)
    out: dict[str, tuple[bytes, tuple[int, int], int]] = {
        # -- not images / empty
        "empty": (b"", SHAPE, 400),
        "one byte": (b"\x89", SHAPE, 415),
        "gif": (b"GIF89a" + b"\0" * 64, SHAPE, 415),
        "pdf": (b"%PDF-1.4\n" + b"0" * 64, SHAPE, 415),
        "zip": (b"PK\x03\x04" + b"\0" * 64, SHAPE, 415),
        "text": (b"hello, I am not an image", SHAPE, 415),
        "json": (b'{"image": "no"}', SHAPE, 415),
        "zeros": (b"\0" * 4096, SHAPE, 415),
        "random bytes": (np.random.default_rng(1).bytes(4096), SHAPE, 415),
        "webp": (encode(smooth(), ".webp"), SHAPE, 415),
        # -- PNG
        "png ok": (png, SHAPE, 200),
        "png signature only": (png[:8], SHAPE, 400),
        "png ihdr only": (png[:33], SHAPE, 400),
        "png half": (png[: len(png) // 2], SHAPE, 400),
        "png without iend": (png[:-12], SHAPE, 400),
        "png trailing bytes": (png + b"\0" * 200, SHAPE, 200),
        "png trailing garbage": (png + b"garbage after IEND" * 10, SHAPE, 200),
        "png bad ihdr crc": (
            png_raw(64, 48, 8, 0, zlib.compress(b"\0" * 65 * 48), False),
            SHAPE,
            400,
        ),
        "png corrupt idat": (png_raw(64, 48, 8, 0, b"\x78\x9c" + b"\xff" * 200), SHAPE, 400),
        "png short idat": (png_raw(64, 48, 8, 0, zlib.compress(b"\0" * 65 * 10)), SHAPE, 400),
        "png 100000 square": (
            png_raw(100_000, 100_000, 8, 0, zlib.compress(b"\0" * 64)),
            SHAPE,
            413,
        ),
        "png 65535x1": (png_raw(65_535, 1, 8, 0, zlib.compress(b"\0" * 64)), SHAPE, 422),
        "png 2^31 wide": (png_raw(2**31 - 1, 16, 8, 0, zlib.compress(b"\0" * 64)), SHAPE, 413),
        "png 0 wide": (png_raw(0, 48, 8, 0, zlib.compress(b"\0" * 64)), SHAPE, 400),
        "png 0 high": (png_raw(64, 0, 8, 0, zlib.compress(b"\0" * 64)), SHAPE, 400),
        "png 2049x2048": (png_raw(2049, 2048, 8, 0, zlib.compress(b"\0" * 64)), SHAPE, 413),
        "png zeros bomb 2048 rgba16": (zeros_bomb(*big), big, 200),
        "png zeros bomb 4096 grey": (zeros_bomb(4096, 4096, 8, 0), SHAPE, 413),
        "png 2048 square": (encode(smooth(big)), big, 200),
        "png 1x1": (encode(np.zeros((1, 1), np.uint8)), SHAPE, 422),
        "png 7x8": (encode(np.zeros((7, 8), np.uint8)), SHAPE, 422),
        "png 8x8": (encode(smooth((8, 8))), (8, 8), 200),
        "png 16-bit grey": (encode(smooth(SHAPE, 0, np.uint16)), SHAPE, 200),
        "png 16-bit rgb": (encode(smooth(SHAPE, 3, np.uint16)), SHAPE, 200),
        "png rgba": (encode(smooth(SHAPE, 4)), SHAPE, 200),
        "png 16-bit rgba": (encode(smooth(SHAPE, 4, np.uint16)), SHAPE, 200),
        "png 1-bit": (png_raw(64, 48, 1, 0, zlib.compress((b"\0" + b"\xaa" * 8) * 48)), SHAPE, 200),
        "png grey+alpha": (
            png_raw(64, 48, 8, 4, zlib.compress((b"\0" + b"\x80\xff" * 64) * 48)),
            SHAPE,
            200,
        ),
        "png wide thin": (encode(smooth((8, 2048))), (8, 2048), 200),
        # -- JPEG
        "jpeg ok": (jpg, SHAPE, 200),
        "jpeg grey": (encode(smooth(), ".jpg"), SHAPE, 200),
        "jpeg progressive": (
            encode(smooth(SHAPE, 3), ".jpg", [cv2.IMWRITE_JPEG_PROGRESSIVE, 1]),
            SHAPE,
            200,
        ),
        "jpeg restart markers": (
            encode(smooth(SHAPE, 3), ".jpg", [cv2.IMWRITE_JPEG_RST_INTERVAL, 2]),
            SHAPE,
            200,
        ),
        "jpeg half": (jpg[: len(jpg) // 2], SHAPE, 400),
        "jpeg soi only": (jpg[:4], SHAPE, 400),
        "jpeg scan zeroed": (_jpeg_scan_damaged("zeros"), (96, 128), 400),
        "jpeg scan random": (_jpeg_scan_damaged("random"), (96, 128), 400),
        "jpeg scan cut, eoi kept": (_jpeg_scan_damaged("cut"), (96, 128), 400),
        "jpeg 65000 square": (
            _patched(jpg, _sof(jpg) + 5, struct.pack(">HH", 65000, 65000)),
            SHAPE,
            413,
        ),
        "jpeg 0 high": (_patched(jpg, _sof(jpg) + 5, struct.pack(">H", 0)), SHAPE, 400),
        "jpeg 200 components": (_patched(jpg, _sof(jpg) + 9, b"\xc8"), SHAPE, 400),
        "jpeg 2048 square of 200 components": (
            _patched(jpg, _sof(jpg) + 5, struct.pack(">HHB", 2048, 2048, 200)),
            SHAPE,
            413,
        ),
        "jpeg no frame": (b"\xff\xd8\xff\xd9" + b"\0" * 32, SHAPE, 400),
        # -- BMP
        "bmp ok": (bmp, SHAPE, 200),
        "bmp grey": (encode(smooth(), ".bmp"), SHAPE, 200),
        "bmp half": (bmp[: len(bmp) // 2], SHAPE, 400),
        "bmp header only": (bmp[:20], SHAPE, 400),
        "bmp 100000 square": (_patched(bmp, 18, struct.pack("<ii", 100_000, -100_000)), SHAPE, 413),
        "bmp top-down": (_patched(bmp, 22, struct.pack("<i", -48)), SHAPE, 200),
        "bmp 0 wide": (_patched(bmp, 18, struct.pack("<i", 0)), SHAPE, 400),
        # -- TIFF
        "tiff ok": (tif, SHAPE, 200),
        "tiff 16-bit": (tiff(smooth(SHAPE, 0, np.uint16)), SHAPE, 200),
        "tiff float32": (tiff(smooth().astype(np.float32) / 255), SHAPE, 200),
        "tiff float nan": (tiff(np.full(SHAPE, np.nan, np.float32)), SHAPE, 422),
        "tiff bool": (tiff(smooth() > 128), SHAPE, 200),
        "tiff int32": (tiff(smooth().astype(np.int32)), SHAPE, 415),
        "tiff rgb": (tiff(smooth(SHAPE, 3), photometric="rgb"), SHAPE, 200),
        "tiff planar rgb": (
            tiff(np.moveaxis(smooth(SHAPE, 3), -1, 0), photometric="rgb", planarconfig="separate"),
            SHAPE,
            200,
        ),
        "tiff tiled": (tiff(smooth((64, 64)), tile=(16, 16)), (64, 64), 200),
        "tiff two pages": (tiff(np.stack([smooth(), smooth()])), SHAPE, 200),
        "tiff lzw (opencv)": (encode(smooth(), ".tiff"), SHAPE, 200),
        "tiff half": (tif[: len(tif) // 2], SHAPE, 400),
        "tiff header only": (tif[:8], SHAPE, 400),
        "tiff 100000 square": (tiff_header(100_000, 100_000), SHAPE, 413),
        "tiff 64 samples 2048": (
            tiff(
                np.zeros((*big, 64), np.uint16),
                photometric="minisblack",
                planarconfig="contig",
                compression="zlib",
                compressionargs={"level": 1},
            ),
            SHAPE,
            413,
        ),
        "tiff 5 samples": (
            tiff(np.zeros((*SHAPE, 5), np.uint8), photometric="minisblack", planarconfig="contig"),
            SHAPE,
            415,
        ),
        "tiff 255 samples header": (tiff_header(2048, 2048, 255, 16), SHAPE, 413),
        "tiff big-endian": (tiff(smooth(), byteorder=">"), SHAPE, 200),
    }
    return out


IMAGES = _build()
