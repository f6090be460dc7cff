"""The bad inputs of the error contract, shared by the REST and gRPC tests: name -> (image,
contacts, method, expected HTTP status, field named in errors[0])."""

from __future__ import annotations

import io
import json
import struct
import zlib
from typing import Any

import cv2
import numpy as np
import tifffile

from tests.service.conftest import CONTACTS, make_image, png


def huge_header_png(width: int = 100_000, height: int = 100_000) -> bytes:
    """A valid PNG header declaring width × height pixels, with almost no data behind it."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(kind + data) & 0xFFFFFFFF
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    body = chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b"")
    return b"\x89PNG\r\n\x1a\n" + body


def tiff16() -> bytes:
    out = io.BytesIO()
    tifffile.imwrite(out, make_image().astype(np.uint16) * 250)
    return out.getvalue()


def rgba_png() -> bytes:
    ok, buf = cv2.imencode(".png", np.dstack([make_image()] * 4))
    assert ok
    return buf.tobytes()


def _with(extra: dict[str, Any]) -> bytes:
    return json.dumps([*CONTACTS[:3], extra]).encode()


GOOD = png(make_image())
GOOD_CONTACTS = json.dumps(CONTACTS).encode()
MANY = [{"x": i % 60, "y": (i // 60) % 40, "height_um": 1.0} for i in range(100_000)]

# name: (image bytes, contacts bytes, method, HTTP status, errors[0].field)
CASES: dict[str, tuple[bytes, bytes, str, int, str]] = {
    "corrupt image": (
        b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4,
        GOOD_CONTACTS,
        "delaunay",
        400,
        "image",
    ),
    "truncated image": (GOOD[: len(GOOD) // 2], GOOD_CONTACTS, "delaunay", 400, "image"),
    "empty image": (b"", GOOD_CONTACTS, "delaunay", 400, "image"),
    "1x1 image": (png(np.zeros((1, 1), np.uint8)), GOOD_CONTACTS, "delaunay", 422, "image"),
    "100000x100000 header": (huge_header_png(), GOOD_CONTACTS, "delaunay", 413, "image"),
    "not an image": (b"GIF89a" + b"\0" * 64, GOOD_CONTACTS, "delaunay", 415, "image"),
    "contact outside": (
        GOOD,
        _with({"x": 500, "y": 4, "height_um": 1}),
        "delaunay",
        422,
        "contacts.x",
    ),
    "NaN height": (
        GOOD,
        _with({"x": 5, "y": 4, "height_um": float("nan")}),
        "delaunay",
        422,
        "contacts.height_um",
    ),
    "string coordinate": (
        GOOD,
        _with({"x": "abc", "y": 4, "height_um": 1}),
        "delaunay",
        422,
        "contacts.x",
    ),
    "no contacts": (GOOD, b"[]", "delaunay", 422, "contacts"),
    "one contact": (GOOD, json.dumps(CONTACTS[:1]).encode(), "delaunay", 422, "contacts"),
    "two contacts": (GOOD, json.dumps(CONTACTS[:2]).encode(), "delaunay", 422, "contacts"),
    "colinear contacts": (
        GOOD,
        json.dumps([{"x": i * 10, "y": i * 5, "height_um": 1} for i in range(4)]).encode(),
        "delaunay",
        422,
        "contacts",
    ),
    "100000 contacts": (GOOD, json.dumps(MANY).encode(), "delaunay", 413, "contacts"),
    "contacts not JSON or CSV": (GOOD, b"{not json", "delaunay", 400, "contacts"),
    "CSV without height": (GOOD, b"x,y\n1,2\n3,4\n5,9\n", "delaunay", 400, "contacts"),
    "unknown method": (GOOD, GOOD_CONTACTS, "magic", 422, "method"),
}
# accepted inputs of the same list: 16-bit TIFF, RGBA, duplicates (merged)
ACCEPTED: dict[str, tuple[bytes, bytes]] = {
    "16-bit TIFF": (tiff16(), GOOD_CONTACTS),
    "RGBA PNG": (rgba_png(), GOOD_CONTACTS),
    "duplicate contacts": (GOOD, json.dumps([*CONTACTS, CONTACTS[0]]).encode()),
}
