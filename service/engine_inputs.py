"""The engine's checks of one request's fields: method, folds, tta, strategy, count, seed, pixel
size, tip diameter, the contacts and the image. Each raises a core error naming the field; user
values quoted in a message go through :func:`celldepth.core.fields.show` (at most 40 characters).
Numbers must be real numbers (not bool; count and seed integers) of any size: NaN, ±inf and
ints beyond float range are refused, not failed on.

The transports' own checks (types, lengths, number ranges) are in celldepth.core.fields; these
are the ones that need the engine's vocabulary or limits, so they hold for every caller.
"""

from __future__ import annotations

import numbers
from collections.abc import Iterable

import numpy as np

from celldepth.core import (
    baselines,
    contacts,
    fields,
    imageio,
    planner,
    planner_next,
    selfcheck,
    symmetry,
)
from celldepth.core.errors import FieldError, InvalidInput, PayloadTooLarge
from celldepth.core.timing import stage
from celldepth.engine_types import ContactsIn
from celldepth.settings import Settings

# The name lists of a request (tests/service/test_name_lists.py holds the transports, the SDK's
# CLI and the docs to them); the tta modes are celldepth.core.symmetry.MODES.
AUTO = "auto"  # the default: chosen per request from its held-out contacts (engine_selfcheck)
NETWORK = "network"  # the method of the served model (celldepth.runtime.predictor)
CLASSICAL = tuple(baselines.FILLS)  # the fills that need no model
METHODS = (AUTO, NETWORK, *CLASSICAL)
STRATEGIES = (*planner.STRATEGIES, planner_next.STRATEGY)  # next: needs the network model
PIXEL_SIZE_RANGE_UM = fields.RANGES["pixel_size_um"][:2]  # µm per pixel, as the transports


def _unknown(field: str, value: object, known: Iterable[str]) -> InvalidInput:
    reason = f"must be one of {', '.join(known)}"
    return InvalidInput(f"unknown {field} {fields.show(value)}", [FieldError(field, reason)])


def method(value: str | None) -> str:
    """A request's method, stripped and lower-cased (absent: ``auto``); InvalidInput if it
    is not one of :data:`METHODS`."""
    name = (value or AUTO).strip().lower()
    if name not in METHODS:
        raise _unknown("method", value, METHODS)
    return name


def tta(value: str | None, default: str) -> str:
    """A request's test-time ensemble (absent or blank: ``default``, the server's);
    InvalidInput naming ``tta`` if it is not one of celldepth.core.symmetry.MODES."""
    if not value or not value.strip():
        return default
    try:
        return symmetry.check_mode(value, "tta")
    except ValueError:
        raise _unknown("tta", value, symmetry.MODES) from None


def folds(value: int | None) -> int:
    """A request's fold count (absent: celldepth.core.selfcheck.DEFAULT_FOLDS): 0 (no
    self-check) or an integer in celldepth.core.selfcheck.FOLDS_RANGE; InvalidInput naming
    ``folds`` if not."""
    if value is None:
        return selfcheck.DEFAULT_FOLDS
    lo, hi = selfcheck.FOLDS_RANGE
    if not _real(value, integer=True) or not (value == 0 or lo <= value <= hi):
        reason = f"must be 0 (no self-check) or an integer from {lo} to {hi}"
        raise InvalidInput(f"folds {fields.show(value)} {reason}", [FieldError("folds", reason)])
    return int(value)


def strategy(value: str) -> str:
    """A plan request's strategy; InvalidInput if it is not one of :data:`STRATEGIES`."""
    if value not in STRATEGIES:
        raise _unknown("strategy", value, STRATEGIES)
    return value


def _real(value: object, integer: bool = False) -> bool:
    """Whether ``value`` is a real number (an integer if ``integer``); bool is neither."""
    kind = numbers.Integral if integer else numbers.Real
    return isinstance(value, kind) and not isinstance(value, bool)


def count(value: int, limit: int) -> int:
    """A plan request's target count, an integer 1 to ``limit``; InvalidInput naming ``count``
    if not."""
    if not _real(value, integer=True) or not 1 <= value <= limit:
        reason = f"must be an integer between 1 and {limit}"
        raise InvalidInput(f"count {fields.show(value)} {reason}", [FieldError("count", reason)])
    return int(value)


def seed(value: int) -> int:
    """A plan request's seed, an integer in celldepth.core.fields.RANGES; InvalidInput naming
    ``seed`` if not."""
    if not _real(value, integer=True):
        reason = f"must be an integer, got {type(value).__name__}"
        raise InvalidInput(f"seed {reason}", [FieldError("seed", reason)])
    fields.check_range("seed", value)
    return int(value)


def pixel_size(value: float | None, default: float) -> float:
    """A request's pixel size in µm per pixel (absent: ``default``, the model's); InvalidInput
    naming ``pixel_size_um`` unless a finite number within :data:`PIXEL_SIZE_RANGE_UM`."""
    if value is None:
        return default
    lo, hi = PIXEL_SIZE_RANGE_UM
    if not _real(value) or not lo <= value <= hi:  # NaN and ±inf fail the comparison
        reason = f"must be a number between {lo} and {hi} µm"
        raise InvalidInput(
            f"pixel_size_um {fields.show(value)} {reason}", [FieldError("pixel_size_um", reason)]
        )
    return float(value)


def tip_diameter(value: float | None, default: float) -> float:
    """A plan request's tip diameter in µm (absent: ``default``, the model's); InvalidInput
    naming ``tip_diameter_um`` unless a number in celldepth.core.fields.RANGES."""
    if value is None:
        return default
    if not _real(value):
        reason = f"must be a number, got {type(value).__name__}"
        raise InvalidInput(f"tip_diameter_um {reason}", [FieldError("tip_diameter_um", reason)])
    fields.check_range("tip_diameter_um", value)
    return float(value)


def contact_set(
    raw: ContactsIn, shape: tuple[int, int], settings: Settings, t: dict[str, float]
) -> contacts.ContactSet:
    """A request's contacts parsed if text (celldepth.core.contacts.parse_contacts), counted
    (PayloadTooLarge naming ``contacts`` beyond ``settings.max_contacts``) and validated
    against an image of ``shape`` (H, W); timed into t as stage ``validate``."""
    with stage(t, "validate"):
        parsed = contacts.parse_contacts(raw) if isinstance(raw, bytes | str) else raw
        limit = settings.max_contacts
        if len(parsed) > limit:
            reason = f"too many contacts: {len(parsed)} > {limit}"
            raise PayloadTooLarge(f"contacts: {reason}", [FieldError("contacts", reason)])
        return contacts.validate(parsed, shape)


def image(data: bytes, settings: Settings, t: dict[str, float]) -> np.ndarray:
    """The request's image (celldepth.core.imageio.decode_image within the settings' size
    limits), timed into t as stage ``decode``."""
    with stage(t, "decode"):
        return imageio.decode_image(
            data, max_bytes=settings.max_body_bytes, max_pixels=settings.max_pixels
        )
