"""Numbers as typed into the explorer's boxes (app/explorer/typed_numbers.py): what a person
writes for a number is read as that number, anything else refused, and a value shown in a box
reads back as itself."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from app.explorer.typed_numbers import read_number, read_whole_number, shown_number


@pytest.mark.parametrize(("text", "value"), [
    ("2.5e-1", 0.25), ("1E3", 1000.0), ("-0.5", -0.5), (".25", 0.25), ("0,2", 0.2),
    ("+3", 3.0), ("5.", 5.0), (" 7 ", 7.0), ("-1,5e2", -150.0),
])
def test_what_people_write_for_a_number_is_that_number(text: str, value: float) -> None:
    assert read_number(text) == value


@pytest.mark.parametrize("text", ["", " ", "abc", "0.15.2", "1,000.5", "1e", "-", ".", "e5",
                                  "inf", "nan", "1_000", "0x10", "１２", "1e400", "9" * 41])
def test_anything_else_is_refused_with_a_message(text: str) -> None:
    with pytest.raises(ValueError, match=r"number|empty"):
        read_number(text)


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_a_shown_value_reads_back_as_itself(value: float) -> None:
    assert read_number(shown_number(value)) == value


@given(st.floats(allow_nan=False, allow_infinity=False), st.sampled_from(
    ["{:e}", "{:E}", "{:.17g}", "{!r}"]), st.booleans())
def test_a_number_written_any_usual_way_reads_as_python_reads_it(value: float, style: str,
                                                                 comma: bool) -> None:
    text = style.format(value)
    expected = float(text)
    if comma:
        text = text.replace(".", ",")
    if math.isfinite(expected):
        assert read_number(text) == expected


def test_a_count_is_a_whole_number_in_its_range_as_typed():
    for typed, count in (("20", 20), (" 2e1 ", 20), ("20,0", 20), ("+7", 7)):
        assert read_whole_number(typed, 2, 50) == count
    for typed in ("2.5", "1e9", "1", "51", "-0"):
        with pytest.raises(ValueError, match=r"must be an integer in \[2, 50\], got "):
            read_whole_number(typed, 2, 50)
    with pytest.raises(ValueError, match="is not a number"):
        read_whole_number("1 000", 2, 50)
