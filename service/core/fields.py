"""Pure checks of the scalar request fields, shared by every transport (REST, gRPC).

One rule per field, whatever carries it:

- numbers (:data:`RANGES`): ``count`` and ``seed`` are integers (as in JSON Schema: a number
  without a fractional part, so ``300.0`` and ``3e2`` count, ``2.5`` does not), ``pixel_size_um``
  and ``tip_diameter_um`` finite numbers, each within its range. Text forms of them (multipart
  form fields) must be plain ASCII decimal numbers (:data:`NUMBER`): no ``nan``, ``inf``,
  ``0x10``, ``1_000`` or non-ASCII digits. JSON bodies must carry JSON numbers (``true`` and
  ``"12"`` are refused).
- names (``method``, ``tta``, ``strategy``): at most :data:`MAX_NAME_CHARS` characters; longer
  values are refused without being echoed. Whether a name is known is the engine's check (a
  contact ``kind`` is :func:`service.core.contacts.parse_kinds`').
- request id: 1-128 characters of ``[A-Za-z0-9._:-]`` (:func:`request_id_ok`). An
  ``X-Request-ID`` header or ``x-request-id`` metadata breaking the rule is replaced by a fresh
  id (the request is still answered), so the id in logs and answers always has this safe shape.

Values echoed into error messages go through :func:`show` (``repr``, at most 40 characters).
"""

from __future__ import annotations

import math
import re
from typing import Any

from service.core.errors import FieldError, InvalidInput

MAX_NAME_CHARS = 64
"""Longest accepted ``method``, ``tta`` or ``strategy`` value (characters)."""
SHOWN_CHARS = 40
"""Most characters of a user value quoted in an error message."""
REQUEST_ID = re.compile(r"[A-Za-z0-9._:-]{1,128}")
INTEGER = re.compile(r"[+-]?[0-9]+")
NUMBER = re.compile(r"[+-]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][+-]?[0-9]+)?")
# field -> (low, high, low is exclusive, integer)
RANGES: dict[str, tuple[float, float, bool, bool]] = {
    "count": (1, 20_000, False, True),
    "seed": (0, 2**63 - 1, False, True),
    "pixel_size_um": (0.01, 10.0, False, False),
    "tip_diameter_um": (0.0, 50.0, True, False),
}


def cut(text: str, limit: int) -> str:
    """``text`` cut to ``limit`` characters (ending in ``...`` when cut)."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


def show(value: Any, limit: int = SHOWN_CHARS) -> str:
    """``repr(value)`` cut to ``limit`` characters (ending in ``...`` when cut)."""
    return cut(repr(value), limit)


def request_id_ok(value: str) -> bool:
    """True if ``value`` is a request id safe to log and echo (1-128 of [A-Za-z0-9._:-])."""
    return REQUEST_ID.fullmatch(value) is not None


def _invalid(field: str, reason: str) -> InvalidInput:
    return InvalidInput(f"{field}: {reason}", [FieldError(field, reason)])


def name(value: str | None, field: str) -> str | None:
    """A name field stripped of surrounding whitespace (None when absent or blank).

    Raises InvalidInput naming ``field`` when longer than :data:`MAX_NAME_CHARS` (the value
    itself is not echoed).
    """
    if value is None:
        return None
    if not isinstance(value, str):
        raise _invalid(field, f"expected a string, got {type(value).__name__}")
    text = value.strip()
    if len(text) > MAX_NAME_CHARS:
        raise _invalid(field, f"is {len(text)} characters long, at most {MAX_NAME_CHARS}")
    return text or None


def _range_reason(field: str) -> str:
    low, high, exclusive, integer = RANGES[field]
    kind = "an integer" if integer else "a number"
    lo = f"> {low:g}" if exclusive else f">= {low:g}"
    hi = f"{int(high)}" if integer else f"{high:g}"
    return f"must be {kind} {lo} and <= {hi}"


def check_range(field: str, value: float) -> None:
    """Raise InvalidInput naming ``field`` unless ``value`` is finite and within RANGES[field]."""
    low, high, exclusive, _ = RANGES[field]
    ok = math.isfinite(value) and (low < value if exclusive else low <= value) and value <= high
    if not ok:
        raise _invalid(field, f"{show(value)} out of range: {_range_reason(field)}")


def integral(value: Any) -> Any:
    """An integral float (``300.0``, ``3e2``) as int, as JSON Schema's ``integer`` reads it;
    any other value unchanged (booleans too: they are not numbers here)."""
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


def parse_number(field: str, text: str) -> int | float:
    """The number a text form field carries, range-checked (see module doc).

    Returns int for integer fields, float otherwise; InvalidInput naming ``field`` if the text
    is not a plain decimal number of that kind or is out of range.
    """
    integer = RANGES[field][3]
    stripped = text.strip()
    value: int | float | None = None
    if INTEGER.fullmatch(stripped):
        value = int(stripped) if integer else float(stripped)
    elif NUMBER.fullmatch(stripped):
        value = integral(float(stripped)) if integer else float(stripped)
    if value is None or (integer and not isinstance(value, int)):
        kind = "an integer" if integer else "a number"
        raise _invalid(field, f"{show(stripped)} is not {kind}")
    check_range(field, value)
    return value
