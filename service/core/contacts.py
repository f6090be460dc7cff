"""Contacts: heights measured by touching the dish with the micropipette.

A contact is ``(x, y, height_um[, kind])``: ``x`` is the column and ``y`` the row in
pixels (pixel centres at integers, origin top-left), ``height_um`` the surface height
above the substrate in µm, ``kind`` one of :data:`KINDS`.

Two wire formats are accepted (see :func:`parse_contacts`):

* JSON: a list of objects ``{"x": .., "y": .., "height_um": ..[, "kind": ..]}``, or an
  object ``{"contacts": [...]}`` wrapping that list. Numbers must be JSON numbers.
* CSV: a header naming the columns ``x,y,height_um`` and optionally ``kind`` (any order,
  case-insensitive, surrounding whitespace, CRLF line ends and a UTF-8 BOM tolerated;
  other columns are ignored; blank lines and lines starting with ``#`` are skipped). Number
  cells are plain ASCII decimals (:data:`service.core.fields.NUMBER`; no ``nan``/``inf``).

``kind`` follows one rule in every format and transport (:func:`parse_kinds`, also applied by
:func:`validate`): case and surrounding spaces are ignored, absent/null/blank means
``"unknown"``, any other value is refused naming ``contacts.kind`` and the index.

Parsing checks structure and types (:class:`MalformedInput` for text that is not JSON/CSV
of that shape, :class:`InvalidInput` for wrong value types); :func:`validate` checks values
against an image shape and merges duplicates. Every error names the field, the contact
index (0-based position in the list / among the CSV data rows) and the reason.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from service.core.errors import FieldError, InvalidInput, MalformedInput, PayloadTooLarge
from service.core.fields import NUMBER

KINDS = ("cell", "substrate", "unknown")
HEIGHT_MIN_UM = -1.0
"""Lowest plausible height (µm): the substrate reads 0 ± noise; below -1 µm is a rig error."""
HEIGHT_MAX_UM = 50.0
"""Highest plausible height (µm): rounded mitotic HeLa cells reach ~20-30 µm."""
MAX_CONTACTS = 20000
"""Most contacts accepted in one request (a rig measures ~300; 20 000 is far beyond)."""
EDGE_TOLERANCE_PX = 0.5
"""Contacts may lie up to half a pixel beyond the outermost pixel centres (the pixel's edge)."""
COLINEAR_TOLERANCE_PX = 0.01
"""Contacts whose largest distance from their best-fit line is below this are colinear."""
MAX_REPORTED_ERRORS = 50
_NUMERIC_FIELDS = ("x", "y", "height_um")


@dataclass(frozen=True)
class Contact:
    """One contact: position in pixels (x = column, y = row) and height in µm."""

    x: float
    y: float
    height_um: float
    kind: str = "unknown"


@dataclass
class ContactSet:
    """Validated contacts.

    Attributes:
        points: (N, 3) float64, columns x (px), y (px), height_um (µm); N >= min_points.
        kinds: N kinds, each in :data:`KINDS`.
        merged: how many input contacts were merged into others (same pixel location).
    """

    points: np.ndarray
    kinds: list[str]
    merged: int = 0

    def __len__(self) -> int:
        return int(self.points.shape[0])


def _raise(cls: type[InvalidInput] | type[MalformedInput], errors: list[FieldError]) -> None:
    shown = "; ".join(str(e) for e in errors[:5])
    more = f" (and {len(errors) - 5} more)" if len(errors) > 5 else ""
    raise cls(f"invalid contacts: {shown}{more}", errors[:MAX_REPORTED_ERRORS])


def _too_many(count: int) -> PayloadTooLarge:
    reason = f"too many contacts: {count} > {MAX_CONTACTS}"
    return PayloadTooLarge(f"contacts: {reason}", [FieldError("contacts", reason)])


def _malformed(reason: str, index: int | None = None, field: str = "contacts") -> MalformedInput:
    err = FieldError(field, reason, index)
    return MalformedInput(f"malformed contacts: {err}", [err])


def _show(value: Any, limit: int = 40) -> str:
    """repr() of a user value, shortened so that error messages stay small."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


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


def _kind(value: Any, index: int, errors: list[FieldError]) -> str:
    if value is None:
        return "unknown"
    if not isinstance(value, str):
        errors.append(FieldError("contacts.kind", f"expected a string, got {_show(value)}", index))
        return "unknown"
    kind = value.strip().lower() or "unknown"
    if kind not in KINDS:
        reason = f"unknown kind {_show(value)}; use {KINDS}"
        errors.append(FieldError("contacts.kind", reason, index))
    return kind


def parse_kinds(values: Sequence[Any]) -> list[str]:
    """Kinds of structured contacts, read as parse_json and parse_csv read them (None or blank:
    "unknown"; case and surrounding spaces ignored); InvalidInput naming ``contacts.kind`` and
    the index of every other value."""
    errors: list[FieldError] = []
    kinds = [_kind(value, i, errors) for i, value in enumerate(values)]
    if errors:
        _raise(InvalidInput, errors)
    return kinds


def _json_number(obj: dict[str, Any], name: str, index: int, errors: list[FieldError]) -> float:
    if name not in obj:
        errors.append(FieldError(f"contacts.{name}", "missing", index))
        return math.nan
    value = obj[name]
    if isinstance(value, bool) or not isinstance(value, int | float):
        reason = f"expected a number, got {_show(value)}"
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
        doc = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise _malformed(f"not valid JSON ({exc})") from None
    if isinstance(doc, dict) and "contacts" in doc:
        doc = doc["contacts"]
    if not isinstance(doc, list):
        raise _malformed(f"expected a JSON list of contact objects, got {type(doc).__name__}")
    return from_objects(doc)


def from_objects(doc: list[Any]) -> list[Contact]:
    """Contacts from decoded JSON objects ``{"x", "y", "height_um"[, "kind"]}``: the rule of
    :func:`parse_json`, also for a JSON request body's ``contacts`` list.

    x, y and height_um must be JSON numbers (not booleans, not strings); kind as
    :func:`parse_kinds`. Raises MalformedInput (an item that is not an object), InvalidInput
    (each wrong value, named ``contacts.<name>`` with its index), PayloadTooLarge.
    """
    if len(doc) > MAX_CONTACTS:
        raise _too_many(len(doc))
    out: list[Contact] = []
    errors: list[FieldError] = []
    for i, obj in enumerate(doc):
        if not isinstance(obj, dict):
            raise _malformed(f"expected an object, got {type(obj).__name__}", i)
        x, y, h = (_json_number(obj, name, i, errors) for name in _NUMERIC_FIELDS)
        out.append(Contact(x, y, h, _kind(obj.get("kind"), i, errors)))
        if len(errors) >= MAX_REPORTED_ERRORS:
            break
    if errors:
        _raise(InvalidInput, errors)
    return out


def _csv_header(row: list[str]) -> dict[str, int]:
    names = [c.strip().lower() for c in row]
    missing = [n for n in _NUMERIC_FIELDS if n not in names]
    if missing:
        raise _malformed(
            f"CSV header {_show(','.join(names), 60)} lacks column(s) {', '.join(missing)}; "
            "expected x,y,height_um[,kind]"
        )
    dupes = sorted({n for n in names if n and names.count(n) > 1})
    if dupes:
        raise _malformed(f"CSV header repeats column(s) {', '.join(dupes)}")
    return {n: names.index(n) for n in (*_NUMERIC_FIELDS, "kind") if n in names}


def _csv_number(cell: str, name: str, index: int, errors: list[FieldError]) -> float:
    if NUMBER.fullmatch(cell) is None:  # plain decimal: no "nan", "inf", "1_0", non-ASCII digits
        reason = f"expected a number, got {_show(cell)}"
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
                raise _too_many(len(rows) - 1)
    except csv.Error as exc:
        raise _malformed(f"not valid CSV ({exc})") from None
    return rows


def parse_csv(data: bytes | str) -> list[Contact]:
    """Parse CSV with header ``x,y,height_um[,kind]`` (one contact per data row).

    Raises MalformedInput (no/incomplete header, a row with the wrong number of cells),
    InvalidInput (a cell that is not a number, unknown kind), PayloadTooLarge.
    """
    rows = _csv_rows(_decode(data).replace("\x00", ""))
    if not rows:
        raise _malformed("empty CSV: expected a header x,y,height_um[,kind]")
    cols = _csv_header(rows[0])
    width = len(rows[0])
    out: list[Contact] = []
    errors: list[FieldError] = []
    for i, row in enumerate(rows[1:]):
        if len(row) > width or len(row) <= max(cols[n] for n in _NUMERIC_FIELDS):
            raise _malformed(f"row has {len(row)} cells, header has {width}: {_show(row, 60)}", i)
        row = row + [""] * (width - len(row))  # a missing trailing kind means "unknown"
        x, y, h = (_csv_number(row[cols[n]], n, i, errors) for n in _NUMERIC_FIELDS)
        kind = _kind(row[cols["kind"]], i, errors) if "kind" in cols else "unknown"
        out.append(Contact(x, y, h, kind))
    if errors:
        _raise(InvalidInput, errors)
    return out


def parse_contacts(data: bytes | str) -> list[Contact]:
    """Parse contacts as JSON when the text starts with ``[`` or ``{``, else as CSV."""
    text = _decode(data).strip()
    if not text:
        raise _malformed("empty: expected a JSON list or CSV with header x,y,height_um[,kind]")
    return parse_json(text) if text[0] in "[{" else parse_csv(text)


def to_array(contacts: Sequence[Contact] | np.ndarray) -> np.ndarray:
    """Contacts as an (N, 3) float64 array of x (px), y (px), height_um (µm)."""
    if isinstance(contacts, np.ndarray):
        try:
            arr = np.asarray(contacts, dtype=np.float64)
        except (TypeError, ValueError):
            reason = f"expected numbers, got an array of {contacts.dtype}"
            raise InvalidInput(f"contacts: {reason}", [FieldError("contacts", reason)]) from None
        if arr.ndim != 2 or arr.shape[1] != 3:
            reason = f"expected an (N, 3) array of x, y, height_um, got shape {arr.shape}"
            raise InvalidInput(f"contacts: {reason}", [FieldError("contacts", reason)])
        return arr.copy()
    if len(contacts) == 0:
        return np.zeros((0, 3), dtype=np.float64)
    return np.array([(c.x, c.y, c.height_um) for c in contacts], dtype=np.float64)


def _check_values(points: np.ndarray, kinds: list[str], shape: tuple[int, int]) -> list[FieldError]:
    """Per-contact value checks (finite, inside the image, plausible height, known kind)."""
    h, w = shape
    limits = {
        "x": (-EDGE_TOLERANCE_PX, w - 1 + EDGE_TOLERANCE_PX),
        "y": (-EDGE_TOLERANCE_PX, h - 1 + EDGE_TOLERANCE_PX),
        "height_um": (HEIGHT_MIN_UM, HEIGHT_MAX_UM),
    }
    lo = np.array([v[0] for v in limits.values()])
    hi = np.array([v[1] for v in limits.values()])
    with np.errstate(invalid="ignore"):
        ok = (points >= lo) & (points <= hi)  # False for NaN
    bad_kind = [i for i, k in enumerate(kinds) if k not in KINDS]
    bad_rows = sorted(set(np.nonzero(~ok.all(axis=1))[0].tolist()) | set(bad_kind))
    errors: list[FieldError] = []
    for i in bad_rows[:MAX_REPORTED_ERRORS]:
        for value, (name, (low, high)) in zip(points[i], limits.items(), strict=True):
            if not math.isfinite(value):
                errors.append(FieldError(f"contacts.{name}", f"is not finite ({value})", i))
            elif not low <= value <= high:
                reason = f"{value:g} is outside the image: allowed range [{low:g}, {high:g}]"
                if name == "height_um":
                    reason = f"{value:g} µm is implausible: allowed range [{low:g}, {high:g}] µm"
                errors.append(FieldError(f"contacts.{name}", reason, i))
        if kinds[i] not in KINDS:
            errors.append(FieldError("contacts.kind", f"unknown kind {_show(kinds[i])}", i))
    return errors


def _merge_duplicates(points: np.ndarray, kinds: list[str]) -> tuple[np.ndarray, list[str]]:
    """Merge contacts at the same pixel (rounded x, y): mean position and height."""
    pix = np.rint(points[:, :2]).astype(np.int64)
    _, first, inverse, counts = np.unique(
        pix, axis=0, return_index=True, return_inverse=True, return_counts=True
    )
    inverse = inverse.reshape(-1)
    if counts.max(initial=1) == 1:
        return points.copy(), list(kinds)
    order = np.argsort(first, kind="stable")  # keep the input order of first occurrences
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    group = rank[inverse]
    n = order.size
    sums = np.zeros((n, 3))
    np.add.at(sums, group, points)
    merged = sums / counts[order][:, None]
    out_kinds: list[str | None] = [None] * n
    for g, kind in zip(group.tolist(), kinds, strict=True):
        prev = out_kinds[g]
        out_kinds[g] = kind if prev in (None, kind) else "unknown"
    return merged, [k or "unknown" for k in out_kinds]


def _require_spread(points: np.ndarray, min_points: int, given: int) -> None:
    """At least ``min_points`` distinct contacts, not all on one line."""
    n = points.shape[0]
    if n < min_points:
        reason = f"need at least {min_points} contacts at distinct pixels, got {n}" + (
            f" ({given} before merging duplicates)" if given != n else ""
        )
        raise InvalidInput(f"contacts: {reason}", [FieldError("contacts", reason)])
    if n < 3:
        return
    xy = points[:, :2] - points[:, :2].mean(axis=0)
    _, _, vt = np.linalg.svd(xy, full_matrices=False)
    off_line = np.abs(xy @ vt[-1]).max()
    if off_line < COLINEAR_TOLERANCE_PX:
        reason = (
            f"all {n} contacts lie on one line (largest distance from it {off_line:.3g} px): "
            "a height map needs contacts spanning an area"
        )
        raise InvalidInput(f"contacts: {reason}", [FieldError("contacts", reason)])


def validate(
    contacts: Sequence[Contact] | np.ndarray, shape: tuple[int, int], min_points: int = 3
) -> ContactSet:
    """Check contacts against an image of ``shape`` = (H, W) and merge duplicates.

    Checks, each error naming the contact index, field and reason: finite values;
    ``-0.5 <= x <= W - 0.5`` and ``-0.5 <= y <= H - 0.5`` (within the image, whose pixel
    centres are at integers); ``HEIGHT_MIN_UM <= height_um <= HEIGHT_MAX_UM``; known kind.
    Contacts at the same pixel (same rounded x, y) are merged into one at their mean
    position and mean height (kind kept if they agree, else "unknown"). Then at least
    ``min_points`` distinct contacts must remain, not all on one line.

    Raises InvalidInput (with a FieldError per problem) or PayloadTooLarge.
    """
    points = to_array(contacts)
    if points.shape[0] > MAX_CONTACTS:
        raise _too_many(points.shape[0])
    if isinstance(contacts, np.ndarray):
        kinds = ["unknown"] * points.shape[0]
    else:
        kinds = parse_kinds([c.kind for c in contacts])
    errors = _check_values(points, kinds, shape)
    if errors:
        _raise(InvalidInput, errors)
    merged_points, merged_kinds = _merge_duplicates(points, kinds)
    _require_spread(merged_points, min_points, points.shape[0])
    return ContactSet(merged_points, merged_kinds, points.shape[0] - merged_points.shape[0])
