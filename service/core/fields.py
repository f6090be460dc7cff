"""Pure checks of the scalar request fields, shared by every transport (REST, gRPC).

One rule per field, whatever carries it:

- numbers (:data:`RANGES`): ``count``, ``folds`` and ``seed`` are integers (as in JSON Schema:
  a number without a fractional part, so ``300.0`` and ``3e2`` count, ``2.5`` does not),
  ``pixel_size_um`` and ``tip_diameter_um`` finite numbers, each within its range. Text forms
  of them (multipart form fields) must be plain ASCII decimal numbers (:data:`NUMBER`): no
  ``nan``, ``inf``, ``0x10``, ``1_000`` or non-ASCII digits. JSON bodies must carry JSON
  numbers (``true`` and ``"12"`` are refused). A number of any length is read and range-checked
  exactly (a 5000-digit ``count`` is out of range, not a failure of Python's 4300-digit
  ``int()`` limit), and JSON is read by :func:`loads`, whose integers of more than
  :data:`JSON_INT_DIGITS` digits become the float they round to (``inf`` beyond ~309 digits),
  outside every range.
- names (``method``, ``tta``, ``strategy``): at most :data:`MAX_NAME_CHARS` characters; longer
  values are refused without being echoed. Whether a name is known is the engine's check (a
  contact ``kind`` is :func:`celldepth.core.contacts.parse_kinds`').
- request id: 1-128 characters of ``[A-Za-z0-9._:-]`` (:func:`request_id_ok`). An
  ``X-Request-ID`` header or ``x-request-id`` metadata breaking the rule is replaced by a fresh
  id (the request is still answered), so the id in logs and answers always has this safe shape.

Values echoed into error messages go through :func:`show` (``repr``, at most 40 characters).
"""

from __future__ import annotations

import json
import re
from decimal import Decimal, InvalidOperation
from typing import Any

from celldepth.core.errors import FieldError, InvalidInput

MAX_NAME_CHARS = 64
"""Longest accepted ``method``, ``tta`` or ``strategy`` value (characters)."""
SHOWN_CHARS = 40
"""Most characters of a user value quoted in an error message."""
JSON_INT_DIGITS = 100
"""Longest JSON integer literal read as an int (every range here is far shorter)."""
REQUEST_ID = re.compile(r"[A-Za-z0-9._:-]{1,128}")
NUMBER = re.compile(r"[+-]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][+-]?[0-9]+)?")
# field -> (low, high, low is exclusive, integer)
RANGES: dict[str, tuple[float, float, bool, bool]] = {
    "count": (1, 20_000, False, True),
    "folds": (0, 10, False, True),  # 1 is refused by the engine (celldepth.engine_inputs.folds)
    "seed": (0, 2**63 - 1, False, True),
    "pixel_size_um": (0.01, 10.0, False, False),
    "tip_diameter_um": (0.0, 50.0, True, False),
}


def cut(text: str, limit: int) -> str:
    """``text`` cut to ``limit`` characters (ending in ``...`` when cut)."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


def show(value: object, limit: int = SHOWN_CHARS) -> str:
    """``repr(value)`` cut to ``limit`` characters (ending in ``...`` when cut)."""
    try:
        text = repr(value)
    except ValueError:  # an int beyond Python's int-to-str digit limit, or a list holding one
        text = f"<{type(value).__name__} too long to show>"
    return cut(text, limit)


def _json_int(text: str) -> int | float:
    return int(text) if len(text.lstrip("-")) <= JSON_INT_DIGITS else float(text)


def loads(text: str | bytes) -> Any:
    """``json.loads`` for request bodies: integers longer than :data:`JSON_INT_DIGITS` digits
    read as floats (``inf`` when beyond float range), so every number field reports them out of
    range instead of failing the parse. ValueError / RecursionError as ``json.loads``."""
    return json.loads(text, parse_int=_json_int)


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


def _within(field: str, value: float | Decimal) -> bool:
    """Whether ``value`` lies in RANGES[field]; compared exactly, so an int of any size works
    and NaN and ±inf (beyond both finite bounds) fail."""
    low, high, exclusive, _ = RANGES[field]
    return bool((low < value if exclusive else low <= value) and value <= high)


def _out_of_range(field: str, shown: str) -> InvalidInput:
    return _invalid(field, f"{shown} out of range: {_range_reason(field)}")


def check_range(field: str, value: float) -> None:
    """Raise InvalidInput naming ``field`` unless ``value`` is finite and within RANGES[field]."""
    if not _within(field, value):
        raise _out_of_range(field, show(value))


def integral(value: object) -> object:
    """An integral float (``300.0``, ``3e2``) as int, as JSON Schema's ``integer`` reads it;
    any other value unchanged (booleans too: they are not numbers here)."""
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


def parse_number(field: str, text: str) -> int | float:
    """The number a text form field carries, range-checked (see module doc).

    Returns int for integer fields, float otherwise; InvalidInput naming ``field`` if the text
    is not a plain decimal number of that kind or is out of range. Integer fields are read as
    exact decimals, whatever their length or exponent.
    """
    integer = RANGES[field][3]
    stripped = text.strip()
    kind = "an integer" if integer else "a number"
    if NUMBER.fullmatch(stripped) is None:
        raise _invalid(field, f"{show(stripped)} is not {kind}")
    if not integer:
        value = float(stripped)  # never fails: too large is inf, too small 0.0
        if not _within(field, value):
            raise _out_of_range(field, show(stripped))
        return value
    try:
        exact = Decimal(stripped)
    except InvalidOperation:  # an exponent beyond decimal's 10^±(10^18): outside every range
        raise _out_of_range(field, show(stripped)) from None
    if exact != exact.to_integral_value():
        raise _invalid(field, f"{show(stripped)} is not {kind}")
    if not _within(field, exact):
        raise _out_of_range(field, show(stripped))
    return int(exact)
