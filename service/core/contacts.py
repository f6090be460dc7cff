"""Contacts: heights measured by touching the dish with the micropipette.

A contact is ``(x, y, height_um[, kind])``: ``x`` is the column and ``y`` the row in
pixels (pixel centres at integers, origin top-left), ``height_um`` the surface height
above the substrate in µm, ``kind`` one of :data:`KINDS`.

Parsing, of structured values and of the two wire formats (JSON, CSV), is in
celldepth.core.contacts_text, re-exported here (:func:`parse_contacts`, :func:`parse_json`,
:func:`parse_csv`, :func:`from_objects`, :func:`parse_kinds`). :func:`validate` checks values
against an image shape and merges duplicates. Every error names the field, the contact index
(0-based position in the list / among the CSV data rows) and the reason.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from celldepth.core.contacts_text import (
    KINDS,
    MAX_CONTACTS,
    MAX_REPORTED_ERRORS,
    Contact,
    from_objects,
    parse_contacts,
    parse_csv,
    parse_json,
    parse_kinds,
    raise_errors,
    too_many,
)
from celldepth.core.errors import FieldError, InvalidInput
from celldepth.core.fields import show

__all__ = [
    "COLINEAR_TOLERANCE_PX",
    "EDGE_TOLERANCE_PX",
    "HEIGHT_MAX_UM",
    "HEIGHT_MIN_UM",
    "KINDS",
    "MAX_CONTACTS",
    "MAX_REPORTED_ERRORS",
    "Contact",
    "ContactSet",
    "from_objects",
    "parse_contacts",
    "parse_csv",
    "parse_json",
    "parse_kinds",
    "to_array",
    "validate",
]
HEIGHT_MIN_UM = -1.0
"""Lowest plausible height (µm): the substrate reads 0 ± noise; below -1 µm is a rig error."""
HEIGHT_MAX_UM = 50.0
"""Highest plausible height (µm): rounded mitotic HeLa cells reach ~20-30 µm."""
EDGE_TOLERANCE_PX = 0.5
"""Contacts may lie up to half a pixel beyond the outermost pixel centres (the pixel's edge)."""
COLINEAR_TOLERANCE_PX = 0.01
"""Contacts whose largest distance from their best-fit line is below this are colinear."""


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
            errors.append(FieldError("contacts.kind", f"unknown kind {show(kinds[i])}", i))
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
        raise too_many(points.shape[0])
    if isinstance(contacts, np.ndarray):
        kinds = ["unknown"] * points.shape[0]
    else:
        kinds = parse_kinds([c.kind for c in contacts])
    errors = _check_values(points, kinds, shape)
    if errors:
        raise_errors(InvalidInput, errors)
    merged_points, merged_kinds = _merge_duplicates(points, kinds)
    _require_spread(merged_points, min_points, points.shape[0])
    return ContactSet(merged_points, merged_kinds, points.shape[0] - merged_points.shape[0])
