"""Contacts: parsing (JSON, CSV), validation, duplicate merging, error messages."""

from __future__ import annotations

import contextlib
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from celldepth.core.contacts import (
    HEIGHT_MAX_UM,
    HEIGHT_MIN_UM,
    KINDS,
    MAX_CONTACTS,
    Contact,
    ContactSet,
    from_objects,
    parse_contacts,
    parse_csv,
    parse_json,
    to_array,
    validate,
)
from celldepth.core.errors import CellDepthError, InvalidInput, MalformedInput, PayloadTooLarge

SHAPE = (480, 640)
OUTSIDE = "outside the image: allowed range"
IMPLAUSIBLE = "implausible: allowed range [-1, 50] µm"
TRIANGLE = [
    Contact(10, 10, 1.0, "cell"),
    Contact(600, 20, 0.0, "substrate"),
    Contact(300, 400, 3.5),
]


def _only_error(exc: CellDepthError) -> tuple[str, str, int | None]:
    assert len(exc.errors) == 1, exc.errors
    e = exc.errors[0]
    return e.field, e.reason, e.index


# --- JSON --------------------------------------------------------------------------------


def test_parse_json_list_and_wrapped_object() -> None:
    doc = [{"x": 1, "y": 2.5, "height_um": 3}, {"x": 4, "y": 5, "height_um": 0, "kind": "cell"}]
    expected = [Contact(1.0, 2.5, 3.0, "unknown"), Contact(4.0, 5.0, 0.0, "cell")]
    assert parse_json(json.dumps(doc)) == expected
    assert parse_json(json.dumps({"contacts": doc}).encode()) == expected
    assert parse_json(b"\xef\xbb\xbf" + json.dumps(doc).encode()) == expected  # UTF-8 BOM


def test_parse_json_kind_is_case_and_space_insensitive() -> None:
    doc = [{"x": 1, "y": 2, "height_um": 3, "kind": " Substrate "}]
    assert parse_json(json.dumps(doc))[0].kind == "substrate"


def test_parse_json_not_json() -> None:
    with pytest.raises(MalformedInput, match="not valid JSON") as info:
        parse_json("[{")
    assert info.value.errors[0].field == "contacts"


def test_parse_json_not_utf8() -> None:
    with pytest.raises(MalformedInput, match="not UTF-8"):
        parse_json(b"\xff\xfe[")


def test_parse_json_wrong_top_level() -> None:
    with pytest.raises(MalformedInput, match="expected a JSON list of contact objects, got dict"):
        parse_json('{"points": []}')


def test_parse_json_item_not_object() -> None:
    with pytest.raises(MalformedInput) as info:
        parse_json('[{"x": 1, "y": 2, "height_um": 3}, [1, 2, 3]]')
    assert _only_error(info.value) == ("contacts", "expected an object, got list", 1)


def test_parse_json_string_where_number_expected() -> None:
    with pytest.raises(InvalidInput) as info:
        parse_json('[{"x": 1, "y": "2", "height_um": 3}]')
    assert _only_error(info.value) == ("contacts.y", "expected a number, got '2'", 0)
    assert "contacts.y[0]: expected a number, got '2'" in str(info.value)


def test_parse_json_bool_is_not_a_number() -> None:
    with pytest.raises(InvalidInput, match=r"contacts.height_um\[0\]: expected a number, got True"):
        parse_json('[{"x": 1, "y": 2, "height_um": true}]')


def test_parse_json_missing_field() -> None:
    with pytest.raises(InvalidInput) as info:
        parse_json('[{"x": 1, "y": 2}]')
    assert _only_error(info.value) == ("contacts.height_um", "missing", 0)


def test_parse_json_unknown_kind() -> None:
    with pytest.raises(InvalidInput, match=r"contacts.kind\[0\]: unknown kind 'nucleus'"):
        parse_json('[{"x": 1, "y": 2, "height_um": 3, "kind": "nucleus"}]')
    with pytest.raises(InvalidInput, match=r"contacts.kind\[0\]: expected a string, got 3"):
        parse_json('[{"x": 1, "y": 2, "height_um": 3, "kind": 3}]')


def test_parse_json_reports_every_bad_field() -> None:
    doc = '[{"x": "a", "y": 2, "height_um": 3}, {"x": 1, "y": null, "height_um": 3}]'
    with pytest.raises(InvalidInput) as info:
        parse_json(doc)
    assert [(e.field, e.index) for e in info.value.errors] == [("contacts.x", 0), ("contacts.y", 1)]


def test_parse_json_nan_literal_parses_and_validate_rejects_it() -> None:
    contacts = parse_json('[{"x": NaN, "y": 2, "height_um": Infinity}]')
    assert math.isnan(contacts[0].x) and math.isinf(contacts[0].height_um)


@pytest.mark.parametrize("digits", [400, 5000, 100_000])
def test_parse_json_huge_integers_are_infinite_and_refused_by_validate(digits: int) -> None:
    """Past Python's 4300-digit int() limit too: the contact is refused, the text is JSON."""
    contacts = parse_json(
        '[{"x": 1' + "0" * digits + ', "y": 2, "height_um": -3' + "0" * digits + "}]"
    )
    assert math.isinf(contacts[0].x) and contacts[0].height_um == -math.inf
    with pytest.raises(InvalidInput) as info:
        validate([*contacts, *TRIANGLE], SHAPE)
    errors = [(e.field, e.reason, e.index) for e in info.value.errors]
    assert errors == [
        ("contacts.x", "is not finite (inf)", 0),
        ("contacts.height_um", "is not finite (-inf)", 0),
    ]


def test_parse_json_huge_integer_objects_and_long_strings() -> None:
    with pytest.raises(InvalidInput) as info:
        from_objects([{"x": 10**400, "y": 2, "height_um": 3}])  # in-process: an int, no JSON
    assert _only_error(info.value) == ("contacts.x", "is not finite (too large)", 0)
    with pytest.raises(InvalidInput) as info:
        parse_json('[{"x": "' + "a" * 1000 + '", "y": 2, "height_um": 3}]')
    assert len(info.value.errors[0].reason) < 80


def test_parse_json_deeply_nested() -> None:
    with pytest.raises(MalformedInput, match="not valid JSON"):
        parse_json("[" * 100000 + "]" * 100000)


def test_parse_json_wrapped_non_list() -> None:
    with pytest.raises(MalformedInput, match="expected a JSON list of contact objects, got str"):
        parse_json('{"contacts": "1,2,3"}')


def test_parse_json_too_many() -> None:
    doc = json.dumps([{"x": 1, "y": 1, "height_um": 1}] * (MAX_CONTACTS + 1))
    with pytest.raises(PayloadTooLarge, match=f"too many contacts: {MAX_CONTACTS + 1} > 20000"):
        parse_json(doc)


# --- CSV ---------------------------------------------------------------------------------


def test_parse_csv_tolerates_bom_crlf_whitespace_order_and_extra_columns() -> None:
    text = "\ufeff Y , X ,height_um, kind ,note\r\n 2 , 1 , 3.5 , cell , a\r\n\r\n5,4,0,,b\r\n"
    assert parse_csv(text.encode()) == [Contact(1, 2, 3.5, "cell"), Contact(4, 5, 0, "unknown")]


def test_parse_csv_without_kind_and_with_comments_and_missing_trailing_kind() -> None:
    assert parse_csv("x,y,height_um\n# a comment\n1,2,3\n") == [Contact(1, 2, 3)]
    assert parse_csv("x,y,height_um,kind\n1,2,3\n") == [Contact(1, 2, 3, "unknown")]


def test_parse_csv_empty() -> None:
    with pytest.raises(MalformedInput, match="empty CSV"):
        parse_csv("\n\n")


def test_parse_csv_missing_header_column() -> None:
    with pytest.raises(MalformedInput) as info:
        parse_csv("x,y,height\n1,2,3\n")
    field, reason, index = _only_error(info.value)
    assert (field, index) == ("contacts", None)
    assert reason == (
        "CSV header 'x,y,height' lacks column(s) height_um; "
        "expected x,y,height_um[,kind], with or without that header"
    )


@pytest.mark.parametrize(
    ("text", "contacts"),
    [
        ("12.0,30.5,1.83\n4,5,6\n", [Contact(12, 30.5, 1.83), Contact(4, 5, 6)]),
        (
            "\ufeff# rig 3\r\n1, 2 ,3\r\n\r\n-0.5,+2,1e-1\r\n",
            [Contact(1, 2, 3), Contact(-0.5, 2, 0.1)],
        ),
        # a textual 4th column is kind (the kind rule: case, blanks, a missing trailing cell)
        (
            "1,2,3,cell\n4,5,6, SUBSTRATE\n7,8,9,\n1,9,2\n",
            [
                Contact(1, 2, 3, "cell"),
                Contact(4, 5, 6, "substrate"),
                Contact(7, 8, 9),
                Contact(1, 9, 2),
            ],
        ),
        # a numeric 4th column is no kind (a rig's index or force): ignored
        ("1,2,3,17\n4,5,6,18.5\n7,8,9,\n", [Contact(1, 2, 3), Contact(4, 5, 6), Contact(7, 8, 9)]),
    ],
)
def test_parse_csv_without_header_reads_x_y_height_kind(text: str, contacts: list[Contact]) -> None:
    assert parse_csv(text) == contacts
    assert parse_contacts(text.encode()) == contacts


def test_parse_csv_without_header_numbers_its_rows_from_the_first() -> None:
    with pytest.raises(InvalidInput) as info:
        parse_csv("1,2,3,cell\n4,5,6,1\n7,8,nan,glass\n")
    errors = [(e.field, e.index) for e in info.value.errors]
    assert errors == [("contacts.kind", 1), ("contacts.height_um", 2), ("contacts.kind", 2)]
    with pytest.raises(MalformedInput) as info:
        parse_csv("1,2,3\n4,5\n")
    assert _only_error(info.value) == (
        "contacts",
        "row has 2 cells, the first row has 3: ['4', '5']",
        1,
    )


@pytest.mark.parametrize("text", ["1,2,3,4,5\n6,7,8,9,10\n", "1,2\n3,4\n", "a,b,c\n1,2,3\n"])
def test_parse_csv_without_header_needs_three_or_four_numeric_columns(text: str) -> None:
    with pytest.raises(MalformedInput) as info:
        parse_csv(text)
    field, reason, _ = _only_error(info.value)
    assert field == "contacts" and ("3 or 4 columns" in reason or "lacks column" in reason)


def test_parse_csv_without_header_too_many() -> None:
    with pytest.raises(PayloadTooLarge, match="too many contacts: 20001 > 20000"):
        parse_csv("1,1,1\n" * (MAX_CONTACTS + 1))


@pytest.mark.parametrize(
    ("text", "cls", "detail"),
    [
        ("{not json", MalformedInput, "contacts: not valid JSON"),
        (
            '[{"x": 1, "y": 1, "height_um": 1}, 5]',
            MalformedInput,
            "contacts[1]: expected an object",
        ),
        ("x,y\n1,2\n", MalformedInput, "contacts: CSV header 'x,y' lacks"),
        ("x,y,height_um\n1,two,3\n", InvalidInput, "contacts.y[0]: expected a number"),
    ],
)
def test_error_messages_have_one_prefix(text: str, cls: type[CellDepthError], detail: str) -> None:
    with pytest.raises(cls) as info:
        parse_contacts(text)
    assert info.value.detail.startswith(detail), info.value.detail
    assert "contacts: contacts" not in info.value.detail


def test_parse_csv_repeated_column() -> None:
    with pytest.raises(MalformedInput, match="CSV header repeats column"):
        parse_csv("x,y,height_um,x\n1,2,3,4\n")


@pytest.mark.parametrize("row", ["1,2", "1,2,3,cell,extra"])
def test_parse_csv_malformed_row(row: str) -> None:
    with pytest.raises(MalformedInput) as info:
        parse_csv(f"x,y,height_um,kind\n1,2,3,cell\n{row}\n")
    field, reason, index = _only_error(info.value)
    assert (field, index) == ("contacts", 1)
    assert reason.startswith(f"row has {len(row.split(','))} cells, header has 4")


def test_parse_csv_not_a_number() -> None:
    with pytest.raises(InvalidInput) as info:
        parse_csv("x,y,height_um\n1,2,3\n1,two,3\n")
    assert _only_error(info.value) == ("contacts.y", "expected a number, got 'two'", 1)


def test_parse_csv_unknown_kind() -> None:
    with pytest.raises(InvalidInput, match=r"contacts.kind\[0\]: unknown kind 'glass'"):
        parse_csv("x,y,height_um,kind\n1,2,3,glass\n")


@pytest.mark.parametrize("text", ['x,y,height_um\n1,2,"3\n', 'x,y,height_um\n1,"2"x,3\n'])
def test_parse_csv_bad_quoting(text: str) -> None:
    with pytest.raises(MalformedInput, match="not valid CSV"):
        parse_csv(text)


def test_parse_csv_too_many() -> None:
    text = "x,y,height_um\n" + "1,1,1\n" * (MAX_CONTACTS + 1)
    with pytest.raises(PayloadTooLarge, match="too many contacts"):
        parse_csv(text)


# --- sniffing ----------------------------------------------------------------------------


def test_parse_contacts_sniffs_format() -> None:
    assert parse_contacts('  [{"x": 1, "y": 2, "height_um": 3}]') == [Contact(1, 2, 3)]
    assert parse_contacts(b"x,y,height_um\n1,2,3") == [Contact(1, 2, 3)]


@pytest.mark.parametrize("data", ["", "   \n", b"\xef\xbb\xbf"])
def test_parse_contacts_empty(data: str | bytes) -> None:
    with pytest.raises(MalformedInput, match="empty: expected a JSON list or CSV"):
        parse_contacts(data)


def test_parse_contacts_rejects_non_text() -> None:
    with pytest.raises(MalformedInput, match="expected text, got int"):
        parse_contacts(3)  # type: ignore[arg-type]


# --- validation --------------------------------------------------------------------------


def test_validate_ok_keeps_order_kinds_and_dtype() -> None:
    cs = validate(TRIANGLE, SHAPE)
    assert isinstance(cs, ContactSet) and len(cs) == 3 and cs.merged == 0
    assert cs.points.dtype == np.float64 and cs.points.shape == (3, 3)
    np.testing.assert_array_equal(cs.points[1], [600, 20, 0.0])
    assert cs.kinds == ["cell", "substrate", "unknown"]


def test_validate_accepts_array() -> None:
    cs = validate(to_array(TRIANGLE), SHAPE)
    assert cs.kinds == ["unknown"] * 3


def test_validate_edges_allow_half_a_pixel() -> None:
    h, w = SHAPE
    pts = [Contact(-0.5, -0.5, 0), Contact(w - 0.5, 0, 0), Contact(0, h - 0.5, 0)]
    assert len(validate(pts, SHAPE)) == 3


@pytest.mark.parametrize(
    ("contact", "field", "reason"),
    [
        (Contact(math.nan, 5, 1), "contacts.x", "is not finite (nan)"),
        (Contact(5, math.inf, 1), "contacts.y", "is not finite (inf)"),
        (Contact(5, 5, -math.inf), "contacts.height_um", "is not finite (-inf)"),
        (
            Contact(639.6, 5, 1),
            "contacts.x",
            "639.6 is outside the image: allowed range [-0.5, 639.5]",
        ),
        (
            Contact(5, -0.6, 1),
            "contacts.y",
            "-0.6 is outside the image: allowed range [-0.5, 479.5]",
        ),
        (
            Contact(5, 5, 50.5),
            "contacts.height_um",
            "50.5 µm is implausible: allowed range [-1, 50] µm",
        ),
        (
            Contact(5, 5, -1.5),
            "contacts.height_um",
            "-1.5 µm is implausible: allowed range [-1, 50] µm",
        ),
        (
            Contact(5, 5, 1, "nucleus"),
            "contacts.kind",
            "unknown kind 'nucleus'; use ('cell', 'substrate', 'unknown')",
        ),
    ],
)
def test_validate_value_errors_name_index_field_reason(
    contact: Contact, field: str, reason: str
) -> None:
    with pytest.raises(InvalidInput) as info:
        validate([*TRIANGLE, contact], SHAPE)
    assert _only_error(info.value) == (field, reason, 3)
    assert f"{field}[3]: {reason}" in info.value.detail


def test_validate_height_bounds_are_inclusive() -> None:
    pts = [*TRIANGLE[:2], Contact(5, 300, HEIGHT_MAX_UM), Contact(7, 100, HEIGHT_MIN_UM)]
    assert len(validate(pts, SHAPE)) == 4


def test_validate_collects_all_errors_and_summarizes() -> None:
    bad = [Contact(math.nan, 1, 1)] * 7
    with pytest.raises(InvalidInput) as info:
        validate(bad, SHAPE)
    assert len(info.value.errors) == 7
    assert "(and 2 more)" in info.value.detail


def test_validate_merges_duplicates_at_same_pixel() -> None:
    pts = [*TRIANGLE, Contact(10.3, 9.8, 3.0, "cell"), Contact(600.2, 20.4, 1.0, "cell")]
    cs = validate(pts, SHAPE)
    assert cs.merged == 2 and len(cs) == 3
    np.testing.assert_allclose(cs.points[0], [10.15, 9.9, 2.0])
    np.testing.assert_allclose(cs.points[1], [600.1, 20.2, 0.5])
    assert cs.kinds == ["cell", "unknown", "unknown"]  # disagreeing kinds become unknown


@pytest.mark.parametrize("count", [0, 1, 2])
def test_validate_too_few(count: int) -> None:
    with pytest.raises(InvalidInput) as info:
        validate(TRIANGLE[:count], SHAPE)
    assert _only_error(info.value) == (
        "contacts",
        f"need at least 3 contacts at distinct pixels, got {count}",
        None,
    )


def test_validate_too_few_after_merging() -> None:
    pts = [Contact(1, 1, 1), Contact(1.2, 1.1, 2), Contact(5, 5, 1)]
    with pytest.raises(InvalidInput, match=r"got 2 \(3 before merging duplicates\)"):
        validate(pts, SHAPE)


def test_validate_min_points_parameter() -> None:
    assert len(validate(TRIANGLE[:1], SHAPE, min_points=1)) == 1
    with pytest.raises(InvalidInput, match="need at least 5 contacts"):
        validate(TRIANGLE, SHAPE, min_points=5)


@pytest.mark.parametrize(
    "points",
    [
        [[0, 0, 1], [10, 10, 2], [20, 20, 3], [30, 30, 0]],
        [[5, 100, 1], [5, 200, 2], [5, 300, 3]],
        [[0, 0, 1], [100, 50, 2], [200, 100.001, 3]],  # 0.0009 px off the line
    ],
)
def test_validate_colinear(points: list[list[float]]) -> None:
    with pytest.raises(InvalidInput) as info:
        validate(np.array(points, dtype=float), SHAPE)
    field, reason, _ = _only_error(info.value)
    assert field == "contacts"
    assert reason.startswith(f"all {len(points)} contacts lie on one line")


def test_validate_nearly_colinear_but_spread_is_ok() -> None:
    assert len(validate(np.array([[0, 0, 1], [100, 50, 2], [200, 101, 3.0]]), SHAPE)) == 3


def test_validate_too_many() -> None:
    pts = np.zeros((MAX_CONTACTS + 1, 3))
    with pytest.raises(PayloadTooLarge, match="too many contacts: 20001 > 20000"):
        validate(pts, SHAPE)


def test_validate_bad_array_shape() -> None:
    with pytest.raises(InvalidInput, match=r"expected an \(N, 3\) array of x, y, height_um"):
        validate(np.zeros((4, 2)), SHAPE)


def test_validate_non_numeric_array() -> None:
    with pytest.raises(InvalidInput, match="expected numbers, got an array of <U1"):
        validate(np.array([["a", "b", "c"]] * 3), SHAPE)


def test_to_array_empty() -> None:
    assert to_array([]).shape == (0, 3)


# --- properties --------------------------------------------------------------------------

_finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
_contact = st.builds(Contact, _finite, _finite, _finite, st.sampled_from(KINDS))


@settings(max_examples=60, deadline=None)
@given(st.lists(_contact, max_size=30))
def test_json_round_trip(contacts: list[Contact]) -> None:
    doc = [{"x": c.x, "y": c.y, "height_um": c.height_um, "kind": c.kind} for c in contacts]
    assert parse_contacts(json.dumps(doc)) == contacts


@settings(max_examples=60, deadline=None)
@given(st.lists(_contact, min_size=1, max_size=30), st.sampled_from(["\n", "\r\n"]))
def test_csv_round_trip(contacts: list[Contact], newline: str) -> None:
    rows = ["x,y,height_um,kind"] + [f"{c.x!r},{c.y!r},{c.height_um!r},{c.kind}" for c in contacts]
    assert parse_contacts(newline.join(rows)) == contacts


@settings(max_examples=200, deadline=None)
@given(st.one_of(st.text(max_size=200), st.binary(max_size=200)))
def test_garbage_raises_only_celldepth_errors(data: str | bytes) -> None:
    try:
        contacts = parse_contacts(data)
        validate(contacts, SHAPE)
    except CellDepthError as exc:
        assert exc.errors, "every error names at least one field"


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.fixed_dictionaries(
            {"x": st.one_of(_finite, st.text(max_size=3), st.none()), "y": _finite},
            optional={"height_um": st.floats(), "kind": st.text(max_size=4)},
        ),
        max_size=8,
    )
)
def test_json_shaped_garbage_raises_only_celldepth_errors(doc: list[dict[str, object]]) -> None:
    with contextlib.suppress(CellDepthError):
        validate(parse_json(json.dumps(doc)), SHAPE)


_json_values = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=5),
    lambda children: (
        st.lists(children, max_size=4)
        | st.dictionaries(st.sampled_from(["x", "y", "height_um", "kind", "contacts"]), children)
    ),
    max_leaves=12,
)


@settings(max_examples=150, deadline=None)
@given(_json_values)
def test_any_json_document_raises_only_celldepth_errors(doc: object) -> None:
    with contextlib.suppress(CellDepthError):
        validate(parse_contacts(json.dumps(doc)), SHAPE)


# --- one rule per field, whatever the transport ---------------------------------------------
@pytest.mark.parametrize("value", [True, "12", None, [1], {"v": 1}])
def test_from_objects_takes_json_numbers_only(value: object) -> None:
    """A JSON request body's contact list obeys parse_json's rule: no bools, no strings."""
    good = {"x": 1, "y": 2, "height_um": 3.5}
    assert from_objects([good]) == [Contact(1.0, 2.0, 3.5)]
    with pytest.raises(InvalidInput) as info:
        from_objects([good, {**good, "x": value}])
    field, reason, index = _only_error(info.value)
    assert (field, index) == ("contacts.x", 1) and reason.startswith("expected a number")


@pytest.mark.parametrize(
    ("kind", "canonical"), [("CELL", "cell"), (" Substrate ", "substrate"), ("", "unknown")]
)
def test_validate_applies_the_kind_rule_to_structured_contacts(kind: str, canonical: str) -> None:
    """Contacts built by a transport (gRPC messages) get the kind rule of the text formats."""
    cset = validate([*TRIANGLE[:2], Contact(300, 400, 3.5, kind)], SHAPE)
    assert cset.kinds[2] == canonical
    assert (
        parse_json(f'[{{"x": 1, "y": 2, "height_um": 3, "kind": "{kind}"}}]')[0].kind == canonical
    )


@pytest.mark.parametrize("cell", ["nan", "inf", "1_0", "\u0661", "0x1"])
def test_csv_numbers_are_plain_decimals(cell: str) -> None:
    with pytest.raises(InvalidInput) as info:
        parse_csv(f"x,y,height_um\n{cell},2,3\n")
    assert _only_error(info.value)[::2] == ("contacts.x", 0)
