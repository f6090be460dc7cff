"""Contacts as they arrive: the :class:`Contact` record and its text forms, JSON and CSV.

A contact is ``(x, y, height_um[, kind])``: ``x`` is the column and ``y`` the row in
pixels (pixel centres at integers, origin top-left), ``height_um`` the surface height
above the substrate in µm, ``kind`` one of :data:`KINDS`.

Two wire formats are accepted (see :func:`parse_contacts`):

* JSON: a list of objects ``{"x": .., "y": .., "height_um": ..[, "kind": ..]}``, or an
  object ``{"contacts": [...]}`` wrapping that list. Numbers must be JSON numbers.
* CSV: a header naming the columns ``x,y,height_um`` and optionally ``kind`` (any order,
  case-insensitive, surrounding whitespace, CRLF line ends and a UTF-8 BOM tolerated;
  other columns are ignored; blank lines and lines starting with ``#`` are skipped). Number
  cells are plain ASCII decimals (:data:`celldepth.core.fields.NUMBER`; no ``nan``/``inf``).
  Without a header (the first row's first three cells are numbers, as rig software exports
  them) the columns are ``x,y,height_um[,kind]`` in that order, 3 or 4 of them: a 4th column
  holding only numbers (and blanks) is no kind (a rig's index, force or time) and is ignored,
  any other 4th column is ``kind``.

``kind`` follows one rule in every format and transport (:func:`parse_kinds`, also applied by
:func:`celldepth.core.contacts.validate`): case and surrounding spaces are ignored,
absent/null/blank means ``"unknown"``, any other value is refused naming ``contacts.kind`` and
the index.

Parsing checks structure and types only (:class:`MalformedInput` for text that is not JSON/CSV
of that shape, :class:`InvalidInput` for wrong value types); values are checked against an
image by celldepth.core.contacts.validate. Every error names the field, the contact index
(0-based position in the list / among the CSV data rows) and the reason; quoted user values
are cut by :func:`celldepth.core.fields.show`.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from celldepth.core.errors import FieldError, InvalidInput, MalformedInput, PayloadTooLarge
from celldepth.core.fields import NUMBER, loads, show

KINDS = ("cell", "substrate", "unknown")
MAX_CONTACTS = 20000
"""Most contacts accepted in one request (a rig measures ~300; 20 000 is far beyond)."""
MAX_REPORTED_ERRORS = 50
"""Most per-contact errors one refusal lists."""
NUMERIC_FIELDS = ("x", "y", "height_um")
HEADERLESS_COLUMNS = (3, 4)
"""Column counts of a CSV without header: x,y,height_um[,kind]."""
COLUMNS_HINT = "x,y,height_um[,kind], with or without that header"


@dataclass(frozen=True)
class Contact:
    """One contact: position in pixels (x = column, y = row) and height in µm."""

    x: float
    y: float
    height_um: float
    kind: str = "unknown"


def raise_errors(cls: type[InvalidInput] | type[MalformedInput], errors: list[FieldError]) -> None:
    """Raise ``cls`` listing ``errors`` (the first five in its message, at most
    :data:`MAX_REPORTED_ERRORS` in its field list)."""
    shown = "; ".join(str(e) for e in errors[:5])
    more = f" (and {len(errors) - 5} more)" if len(errors) > 5 else ""
    raise cls(f"{shown}{more}", errors[:MAX_REPORTED_ERRORS])


def too_many(count: int) -> PayloadTooLarge:
    """PayloadTooLarge naming ``contacts``: ``count`` is over :data:`MAX_CONTACTS`."""
    reason = f"too many contacts: {count} > {MAX_CONTACTS}"
    return PayloadTooLarge(f"contacts: {reason}", [FieldError("contacts", reason)])


def _malformed(reason: str, index: int | None = None, field: str = "contacts") -> MalformedInput:
    err = FieldError(field, reason, index)
    return MalformedInput(str(err), [err])


def _decode(data: bytes | str) -> str:
    if isinstance(data, bytes | bytearray | memoryview):
        try:
            text = bytes(data).decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise _malformed(f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    elif isinstance(data, str):
        text = data
    else:
        raise _malformed(f"expected text, got {type(data).__name__}")
    return text.lstrip("\ufeff")


def _kind(value: object, index: int, errors: list[FieldError]) -> str:
    if value is None:
        return "unknown"
    if not isinstance(value, str):
        errors.append(FieldError("contacts.kind", f"expected a string, got {show(value)}", index))
        return "unknown"
    kind = value.strip().lower() or "unknown"
    if kind not in KINDS:
        reason = f"unknown kind {show(value)}; use {KINDS}"
        errors.append(FieldError("contacts.kind", reason, index))
    return kind


def parse_kinds(values: Sequence[object]) -> list[str]:
    """Kinds of structured contacts, read as parse_json and parse_csv read them (None or blank:
    "unknown"; case and surrounding spaces ignored); InvalidInput naming ``contacts.kind`` and
    the index of every other value."""
    errors: list[FieldError] = []
    kinds = [_kind(value, i, errors) for i, value in enumerate(values)]
    if errors:
        raise_errors(InvalidInput, errors)
    return kinds


def _json_number(obj: dict[str, Any], name: str, index: int, errors: list[FieldError]) -> float:
    if name not in obj:
        errors.append(FieldError(f"contacts.{name}", "missing", index))
        return math.nan
    value = obj[name]
    if isinstance(value, bool) or not isinstance(value, int | float):
        reason = f"expected a number, got {show(value)}"
        errors.append(FieldError(f"contacts.{name}", reason, index))
        return math.nan
    try:
        return float(value)
    except OverflowError:
        errors.append(FieldError(f"contacts.{name}", "is not finite (too large)", index))
        return math.nan


def parse_json(data: bytes | str) -> list[Contact]:
    """Parse a JSON list of contact objects (or ``{"contacts": [...]}``).

    Raises MalformedInput (not JSON, wrong structure), InvalidInput (a value of the wrong
    type, unknown kind), PayloadTooLarge (more than :data:`MAX_CONTACTS`). Values are not
    range-checked here: NaN/Infinity literals and out-of-image points pass to
    :func:`validate`.
    """
    text = _decode(data)
    try:
        doc = loads(text)
    except (ValueError, RecursionError) as exc:
        raise _malformed(f"not valid JSON ({exc})") from None
    if isinstance(doc, dict) and "contacts" in doc:
        doc = doc["contacts"]
    if not isinstance(doc, list):
        raise _malformed(f"expected a JSON list of contact objects, got {type(doc).__name__}")
    return from_objects(doc)


def from_objects(doc: Sequence[object]) -> list[Contact]:
    """Contacts from decoded JSON objects ``{"x", "y", "height_um"[, "kind"]}``: the rule of
    :func:`parse_json`, also for a JSON request body's ``contacts`` list.

    x, y and height_um must be JSON numbers (not booleans, not strings); kind as
    :func:`parse_kinds`. Raises MalformedInput (an item that is not an object), InvalidInput
    (each wrong value, named ``contacts.<name>`` with its index), PayloadTooLarge.
    """
    if len(doc) > MAX_CONTACTS:
        raise too_many(len(doc))
    out: list[Contact] = []
    errors: list[FieldError] = []
    for i, obj in enumerate(doc):
        if not isinstance(obj, dict):
            raise _malformed(f"expected an object, got {type(obj).__name__}", i)
        x, y, h = (_json_number(obj, name, i, errors) for name in NUMERIC_FIELDS)
        out.append(Contact(x, y, h, _kind(obj.get("kind"), i, errors)))
        if len(errors) >= MAX_REPORTED_ERRORS:
            break
    if errors:
        raise_errors(InvalidInput, errors)
    return out


def _csv_header(row: list[str]) -> dict[str, int]:
    names = [c.strip().lower() for c in row]
    missing = [n for n in NUMERIC_FIELDS if n not in names]
    if missing:
        raise _malformed(
            f"CSV header {show(','.join(names), 60)} lacks column(s) {', '.join(missing)}; "
            f"expected {COLUMNS_HINT}"
        )
    dupes = sorted({n for n in names if n and names.count(n) > 1})
    if dupes:
        raise _malformed(f"CSV header repeats column(s) {', '.join(dupes)}")
    return {n: names.index(n) for n in (*NUMERIC_FIELDS, "kind") if n in names}


def _headerless(rows: list[list[str]]) -> dict[str, int] | None:
    """The columns of a CSV without header (module doc), or None when rows[0] is a header."""
    first = rows[0]
    if len(first) < 3 or not all(NUMBER.fullmatch(c) for c in first[:3]):
        return None
    if len(first) not in HEADERLESS_COLUMNS:
        raise _malformed(
            f"first row has {len(first)} cells: a CSV without header has 3 or 4 columns "
            "x,y,height_um[,kind]; name the columns in a header row to send others",
            0,
        )
    cols = dict(zip(NUMERIC_FIELDS, range(3), strict=True))
    fourth = [row[3] for row in rows if len(row) > 3 and row[3]]
    if any(NUMBER.fullmatch(cell) is None for cell in fourth):
        cols["kind"] = 3
    return cols


def _csv_number(cell: str, name: str, index: int, errors: list[FieldError]) -> float:
    if NUMBER.fullmatch(cell) is None:  # plain decimal: no "nan", "inf", "1_0", non-ASCII digits
        reason = f"expected a number, got {show(cell)}"
        errors.append(FieldError(f"contacts.{name}", reason, index))
        return math.nan
    return float(cell)


def _csv_rows(text: str) -> list[list[str]]:
    rows: list[list[str]] = []
    try:
        for row in csv.reader(io.StringIO(text, newline=""), skipinitialspace=True, strict=True):
            cells = [c.strip() for c in row]
            if not any(cells) or cells[0].startswith("#"):
                continue
            rows.append(cells)
            if len(rows) > MAX_CONTACTS + 1:
                raise too_many(len(rows) - 1)
    except csv.Error as exc:
        raise _malformed(f"not valid CSV ({exc})") from None
    return rows


def parse_csv(data: bytes | str) -> list[Contact]:
    """Parse CSV ``x,y,height_um[,kind]``, with or without header (module doc; one contact
    per data row).

    Raises MalformedInput (an incomplete header, a row with the wrong number of cells),
    InvalidInput (a cell that is not a number, unknown kind), PayloadTooLarge.
    """
    rows = _csv_rows(_decode(data).replace("\x00", ""))
    if not rows:
        raise _malformed(f"empty CSV: expected rows {COLUMNS_HINT}")
    width, cols, first = len(rows[0]), _headerless(rows), "the first row"
    if cols is None:
        cols, rows, first = _csv_header(rows[0]), rows[1:], "header"
    elif len(rows) > MAX_CONTACTS:
        raise too_many(len(rows))
    out: list[Contact] = []
    errors: list[FieldError] = []
    for i, row in enumerate(rows):
        if len(row) > width or len(row) <= max(cols[n] for n in NUMERIC_FIELDS):
            raise _malformed(f"row has {len(row)} cells, {first} has {width}: {show(row, 60)}", i)
        row = row + [""] * (width - len(row))  # a missing trailing kind means "unknown"
        x, y, h = (_csv_number(row[cols[n]], n, i, errors) for n in NUMERIC_FIELDS)
        kind = _kind(row[cols["kind"]], i, errors) if "kind" in cols else "unknown"
        out.append(Contact(x, y, h, kind))
    if errors:
        raise_errors(InvalidInput, errors)
    return out


def parse_contacts(data: bytes | str) -> list[Contact]:
    """Parse contacts as JSON when the text starts with ``[`` or ``{``, else as CSV."""
    text = _decode(data).strip()
    if not text:
        raise _malformed(f"empty: expected a JSON list or CSV rows {COLUMNS_HINT}")
    return parse_json(text) if text[0] in "[{" else parse_csv(text)
