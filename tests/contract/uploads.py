"""Real uploads for schemathesis' positive cases.

A schema can only say that ``image`` is "binary" and ``contacts`` is text, so a positive case
gets a real upload in its own shape: an encoded image (PNG 8/16-bit, TIFF, JPEG, BMP; grey, RGB
or RGBA; 8–64 px a side), contacts inside it and, where the case sends one, an objective's pixel
size. Used by the Hypothesis-driven test (test_schemathesis) and by the stock CLI's hooks
(schemathesis_hooks); negative cases keep schemathesis' own invalid data.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from celldepth.settings import BUNDLED_MODEL
from tests.contract import payloads as P

FORMATS = [
    (".png", np.uint8, 0),
    (".png", np.uint16, 0),
    (".png", np.uint8, 3),
    (".png", np.uint8, 4),
    (".tif", np.uint16, 0),
    (".jpg", np.uint8, 0),
    (".bmp", np.uint8, 3),
]
# 10x, 20x, 40x objectives: the network resamples to its own scale, and an extreme pixel size
# times the image size may exceed max_pixels (a documented 422 the schema cannot express)
PIXEL_SIZES_UM = (0.586, 0.293, 0.1465)


def real_upload(rng: np.random.Generator) -> dict[str, Any]:
    """{"image": file bytes, "contacts": JSON or CSV text, "contact_list", "pixel_size_um"}."""
    h, w = (int(v) for v in rng.integers(8, 65, size=2))
    ext, dtype, channels = FORMATS[int(rng.integers(len(FORMATS)))]
    image = P.encode(P.make_image(rng, (h, w), dtype, channels), ext)
    contacts = P.plane_contacts(rng, (h, w), int(rng.integers(4, min(60, h * w // 2) + 1)))
    text = P.contacts_json(contacts) if rng.integers(2) else P.contacts_csv(contacts)
    pixel_size = PIXEL_SIZES_UM[int(rng.integers(len(PIXEL_SIZES_UM)))]
    return {"image": image, "contacts": text, "contact_list": contacts, "pixel_size_um": pixel_size}


def real_body(body: dict[str, Any], upload: dict[str, Any]) -> dict[str, Any]:
    """A positive case's body with a real image (and fitting contacts), in its own shape."""
    body = dict(body)
    if "image" in body:
        body["image"] = upload["image"]
        if "contacts" in body:
            body["contacts"] = upload["contacts"]
    if "image_b64" in body:
        body["image_b64"] = P.b64(upload["image"])
        if "contacts" in body:
            body["contacts"] = upload["contact_list"]
    if body.get("pixel_size_um") is not None:
        body["pixel_size_um"] = upload["pixel_size_um"]
    if "path" in body:  # POST /v1/admin/model: swap to the model the server already serves
        body["path"] = str(BUNDLED_MODEL)
    return body
