"""What an image file's header declares, read before decoding: width, height and the bytes the
decoder will allocate for it, so that :func:`celldepth.core.imageio.decode_image` can refuse a
bomb (a small file declaring a huge or many-sampled image) without decoding it.

Decoded bytes are an upper bound of the decoder's output array (and, for JPEG, of libjpeg's
coefficient buffers) per format:

- PNG (IHDR): width × height × channels × (2 if 16-bit else 1), channels 1 (grey), 3 (RGB) or
  4 (palette, grey + alpha and RGBA: OpenCV expands them to BGRA);
- BMP (info header): width × height × max(3, bits per pixel / 8);
- JPEG (SOFn): width × height × components × 2 (16-bit coefficients);
- TIFF (first IFD, the one page that is decoded): width × height × depth × samples per pixel
  × bytes per sample, and the same for one tile.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import tifffile

from celldepth.core.errors import FieldError, MalformedInput

SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
PNG_CHANNELS = {0: 1, 2: 3, 3: 4, 4: 4, 6: 4}  # colour type -> channels OpenCV decodes to


@dataclass(frozen=True)
class Declared:
    """Header facts: width and height in pixels, decoded bytes (upper bound), what they are."""

    width: int
    height: int
    decoded_bytes: int
    layout: str  # e.g. "64 samples × 16 bit", for error messages


def fail(cls: type[Exception], reason: str) -> Exception:
    """An error of class ``cls`` naming the field ``image``."""
    return cls(f"image: {reason}", [FieldError("image", reason)])


def png(data: bytes) -> Declared:
    if len(data) < 26 or data[12:16] != b"IHDR":
        raise fail(MalformedInput, "PNG without an IHDR header (corrupt or truncated)")
    w, h, depth, colour = struct.unpack(">IIBB", data[16:26])
    channels = PNG_CHANNELS.get(colour, 4)
    per_sample = 2 if depth == 16 else 1
    return Declared(w, h, w * h * channels * per_sample, f"{channels} channels × {depth} bit")


def bmp(data: bytes) -> Declared:
    if len(data) < 30:
        raise fail(MalformedInput, "BMP header truncated")
    (header,) = struct.unpack("<I", data[14:18])
    if header == 12:  # OS/2 BITMAPCOREHEADER: 16-bit sizes
        w, h, _, bpp = struct.unpack("<HHHH", data[18:26])
    else:
        w, h = (abs(v) for v in struct.unpack("<ii", data[18:26]))
        (bpp,) = struct.unpack("<H", data[28:30])
    per_pixel = max(3, -(-bpp // 8))
    return Declared(w, h, w * h * per_pixel, f"{bpp} bits per pixel")


def jpeg(data: bytes) -> Declared:
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            raise fail(MalformedInput, f"JPEG marker expected at byte {i} (corrupt)")
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2 : i + 4])
        if marker in SOF:
            if i + 10 > len(data):
                break
            precision, h, w, comps = struct.unpack(">BHHB", data[i + 4 : i + 10])
            return Declared(w, h, w * h * comps * 2, f"{comps} components × {precision} bit")
        if marker in (0xD9, 0xDA):  # end of image / start of scan before any frame header
            break
        i += 2 + length
    raise fail(MalformedInput, "JPEG without a frame header (corrupt or truncated)")


def tiff(page: tifffile.TiffPage) -> Declared:
    w, h = int(page.imagewidth), int(page.imagelength)
    samples, bits = int(page.samplesperpixel), int(page.bitspersample)
    per_pixel = int(page.imagedepth) * samples * -(-bits // 8)
    tile = int(page.tilewidth) * int(page.tilelength) * int(page.tiledepth or 1)
    decoded = max(w * h, tile) * per_pixel
    return Declared(w, h, decoded, f"{samples} samples × {bits} bit")
