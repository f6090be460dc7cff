"""Tests for celldepth.core.fields: one type/range/length rule per scalar field, for every
transport; user values are never echoed whole."""

from __future__ import annotations

import pytest

from celldepth.core import fields
from celldepth.core.errors import InvalidInput


def _reason(exc: pytest.ExceptionInfo[InvalidInput]) -> tuple[str, str]:
    err = exc.value.errors[0]
    return err.field, err.reason


@pytest.mark.parametrize(
    ("field", "text", "value"),
    [
        ("count", "300", 300),
        ("count", " 20000 ", 20000),
        ("seed", "0", 0),
        ("seed", str(2**63 - 1), 2**63 - 1),  # exact, not via float
        ("pixel_size_um", "0.293", 0.293),
        ("pixel_size_um", "1e-2", 0.01),
        ("pixel_size_um", "+10", 10.0),
        ("tip_diameter_um", ".5", 0.5),
        ("count", "3.0", 3),  # JSON Schema's integer: no fractional part
        ("count", "3e2", 300),
    ],
)
def test_plain_numbers_parse(field: str, text: str, value: float) -> None:
    assert fields.parse_number(field, text) == value


@pytest.mark.parametrize(
    ("field", "text"),
    [
        ("seed", "-1"),
        ("seed", str(2**63)),
        ("count", "0"),
        ("count", "20001"),
        ("count", "3.5"),
        ("count", "1_000"),
        ("count", "\u0661\u0662"),  # Arabic-Indic digits: int() would take them
        ("count", "0x10"),
        ("pixel_size_um", "nan"),
        ("pixel_size_um", "inf"),
        ("pixel_size_um", "0.001"),
        ("pixel_size_um", "11"),
        ("pixel_size_um", "1,5"),
        ("tip_diameter_um", "0"),
        ("tip_diameter_um", "-3"),
        ("tip_diameter_um", "true"),
    ],
)
def test_bad_numbers_name_the_field(field: str, text: str) -> None:
    with pytest.raises(InvalidInput) as exc:
        fields.parse_number(field, text)
    name, reason = _reason(exc)
    assert name == field and reason


@pytest.mark.parametrize(
    ("field", "text"),
    [
        ("count", "1" * 5000),  # past Python's 4300-digit int() limit
        ("count", "9" * 400),  # an int too large for a float
        ("seed", "-" + "9" * 5000),
        ("seed", "1" * 100_000),
        ("count", "1e400"),
        ("count", "1e99999999999999999999"),  # beyond decimal's exponents too
        ("count", "1e-99999999999999999999"),
        ("seed", "1e" + "9" * 5000),
        ("pixel_size_um", "1" * 5000),
        ("pixel_size_um", "1e400"),
        ("tip_diameter_um", "-1e400"),
        ("tip_diameter_um", "1e-400"),  # rounds to 0.0: not > 0
    ],
)
def test_absurd_numbers_are_out_of_range_not_a_crash(field: str, text: str) -> None:
    with pytest.raises(InvalidInput) as exc:
        fields.parse_number(field, text)
    name, reason = _reason(exc)
    assert name == field and "out of range" in reason
    assert len(reason) < 120  # the value is cut, not echoed


def test_integer_fields_read_long_forms_exactly() -> None:
    assert fields.parse_number("count", "0" * 5000 + "7") == 7
    assert fields.parse_number("count", "7." + "0" * 5000) == 7
    assert fields.parse_number("seed", "9223372036854775807.0") == 2**63 - 1
    with pytest.raises(InvalidInput, match="is not an integer"):
        fields.parse_number("count", "7." + "0" * 5000 + "1")


def test_decoded_huge_values_are_checked_not_failed_on() -> None:
    for value in (10**400, 10**5000, -(10**5000)):
        with pytest.raises(InvalidInput) as exc:
            fields.check_range("seed", value)
        assert _reason(exc)[0] == "seed"
        with pytest.raises(InvalidInput):
            fields.check_range("pixel_size_um", value)
    assert fields.show(10**5000) == "<int too long to show>"
    assert fields.show([1, 10**5000]) == "<list too long to show>"


def test_json_loads_reads_any_integer() -> None:
    doc = fields.loads('{"a": 1' + "0" * 5000 + ', "b": -1' + "0" * 200 + ', "c": 12, "d": 1e400}')
    assert doc == {"a": float("inf"), "b": -1e200, "c": 12, "d": float("inf")}
    assert isinstance(doc["c"], int)
    assert fields.loads("9" * fields.JSON_INT_DIGITS) == int("9" * fields.JSON_INT_DIGITS)


def test_range_check_of_decoded_numbers() -> None:
    fields.check_range("pixel_size_um", 0.01)
    for value in (float("nan"), float("inf"), 0.0099, 10.01):
        with pytest.raises(InvalidInput):
            fields.check_range("pixel_size_um", value)
    with pytest.raises(InvalidInput):
        fields.check_range("tip_diameter_um", 0.0)  # exclusive lower bound


def test_long_names_are_refused_without_echo() -> None:
    assert fields.name("  delaunay ", "method") == "delaunay"
    assert fields.name("   ", "method") is None and fields.name(None, "tta") is None
    with pytest.raises(InvalidInput) as exc:
        fields.name("x" * 10_000, "strategy")
    name, reason = _reason(exc)
    assert name == "strategy" and "10000 characters" in reason
    assert len(str(exc.value)) < 100
    with pytest.raises(InvalidInput):
        fields.name(["delaunay"], "method")  # type: ignore[arg-type]


def test_show_cuts_long_values() -> None:
    assert fields.show("abc") == "'abc'"
    shown = fields.show("y" * 1000)
    assert len(shown) == fields.SHOWN_CHARS and shown.endswith("...")


@pytest.mark.parametrize(
    ("rid", "ok"),
    [
        ("3f2a-01:b.c_d", True),
        ("a" * 128, True),
        ("a" * 129, False),
        ("", False),
        ("has space", False),
        ("new\nline", False),
        ("ünï", False),
    ],
)
def test_request_id_shape(rid: str, ok: bool) -> None:
    assert fields.request_id_ok(rid) is ok
