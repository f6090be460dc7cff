"""Hooks of the stock schemathesis CLI run of test_schemathesis_cli
(``SCHEMATHESIS_HOOKS=tests.contract.schemathesis_hooks``): real files where the schema can
only say "binary"; every check, every negative case and the rest of each positive case stay
schemathesis' own.

* multipart parts: strategies for the media types the schema's ``encoding`` names (public
  ``schemathesis.openapi.media_type``): images of IMAGE_MIN..IMAGE_MAX px a side and CSV
  contacts inside the smallest image (IMAGE_MIN px square), so any image fits any contacts.
  Generated data, not edited data: schemathesis counts a body whose binary part a hook changed
  as unvalidatable, hence negative.
* JSON bodies (``image_b64``, and ``path`` of the admin route): ``before_call`` puts in a real
  image and contacts (tests.contract.uploads) and the bundled model's path; schemathesis
  revalidates the edited body, which stays positive.

Images are at most IMAGE_MAX px a side so that the largest pixel size the schema allows
(10 µm, ~34× the model's) stays within the server's max_pixels. The JSON uploads come from one
seeded generator: a run with one worker and ``--generation-deterministic`` repeats itself.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np
import schemathesis
from hypothesis import strategies as st

from tests.contract import payloads as P
from tests.contract.uploads import FORMATS, real_body, real_upload

IMAGE_MIN, IMAGE_MAX = 8, 48
MEDIA_TYPES = {"image/png": ".png", "image/tiff": ".tif", "image/jpeg": ".jpg", "image/bmp": ".bmp"}
RNG = np.random.default_rng(20240611)
SEEDS = st.integers(0, 2**32 - 1)


def _image(ext: str, seed: int) -> bytes:
    """An image file of format ``ext`` (a FORMATS row of that extension), IMAGE_MIN..IMAGE_MAX."""
    rng = np.random.default_rng(seed)
    rows = [row for row in FORMATS if row[0] == ext]
    _, dtype, channels = rows[int(rng.integers(len(rows)))]
    h, w = (int(v) for v in rng.integers(IMAGE_MIN, IMAGE_MAX + 1, size=2))
    return P.encode(P.make_image(rng, (h, w), dtype, channels), ext)


def _contacts_csv(seed: int) -> bytes:
    rng = np.random.default_rng(seed)
    contacts = P.plane_contacts(rng, (IMAGE_MIN, IMAGE_MIN), int(rng.integers(4, 21)))
    return P.contacts_csv(contacts).encode()


for _media_type, _ext in MEDIA_TYPES.items():
    schemathesis.openapi.media_type(_media_type, SEEDS.map(partial(_image, _ext)))
schemathesis.openapi.media_type("text/csv", SEEDS.map(_contacts_csv))


@schemathesis.hook
def before_call(context: Any, case: Any, kwargs: dict[str, Any]) -> None:
    """A positive JSON case gets a real image, contacts and model path before it is sent."""
    meta = case.meta
    if meta is None or not meta.generation.mode.is_positive:
        return
    if case.media_type == "application/json" and isinstance(case.body, dict):
        case.body = real_body(case.body, real_upload(RNG))
