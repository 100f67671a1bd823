"""A huge or non-finite sample is refused at its own row and column, saying the allowed range.

A row of ``1e308`` (the timestamp included) was reported at the next row as "timestamp goes
backwards": the timestamps had no range of their own, so the huge one passed and its
successor looked like a step back. Timestamps now lie within ``io.MAX_TIMESTAMP_S`` (checked
before their order), and every refusal of a sample says the range it must lie in.
"""

from __future__ import annotations

import json
import warnings

import pytest

from app.errors import InputError
from app.imu import io
from app.imu.io import MAX_TIMESTAMP_S, load_session

from .conftest import HEADER, simple_csv
from .test_io import _json_doc, _rows_doc, assert_same_outcome, load, rejection, set_cell

BAD_LINE = 12  # the file's line 12: data row 10 (line 1 is the metadata, line 2 the header)
TIME_RANGE = "[-1e+16, 1e+16] s"


def _quietly_refused(text: str | bytes, name: str = "s.csv") -> InputError:
    """The refusal, with no numpy overflow warning on the way (nothing computes with the
    value)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return rejection(text, name)


def _csv_row_of(value: str, columns: range | list[int]) -> str:
    text = simple_csv()
    for j in columns:
        text = set_cell(text, BAD_LINE, j, value)
    return text


# --- CSV --------------------------------------------------------------------------------------


@pytest.mark.parametrize("value", ["1e308", "-1e308", "1e20"])
def test_a_row_of_huge_values_is_refused_at_that_row_by_its_timestamp(value):
    """Not "timestamp goes backwards" at the row after: the row itself, its t_s column, the
    value and the allowed range."""
    text = _csv_row_of(value, range(7))
    e = _quietly_refused(text)
    assert len(e.problems) == 1
    p = e.problems[0]
    assert (p.source, p.row, p.column, p.field) == ("s.csv", BAD_LINE, "t_s", None)
    shown = f"{float(value):g}"
    assert p.message == (
        f"number out of range: timestamp {shown} s is outside {TIME_RANGE}, beyond any "
        "clock's range"
    )
    assert "backwards" not in p.message
    assert_same_outcome(text.encode())


@pytest.mark.parametrize("line", [3, BAD_LINE, 601], ids=["first row", "middle", "last row"])
def test_a_huge_timestamp_alone_is_named_wherever_it_is(line):
    """First row: was "session lasts 1000...(309 digits) s, over the limit" (field duration);
    last row: the same; in the middle: the next row "goes backwards"."""
    e = _quietly_refused(set_cell(simple_csv(), line, 0, "1e308"))
    p = e.problems[0]
    assert (p.row, p.column) == (line, "t_s")
    assert p.message.startswith("number out of range: timestamp 1e+308 s")
    assert TIME_RANGE in p.message
    assert e.status_hint == 422


def test_a_timestamp_in_another_unit_is_bounded_after_conversion_and_says_so():
    text = simple_csv().replace("t_s,", "t_ms,", 1)
    text = "\n".join(
        line if k < 2 else set_cell(line, 1, 0, f"{(k - 2) * 10}").rstrip("\n")
        for k, line in enumerate(text.splitlines())
    ) + "\n"
    assert load(text).n_samples == 600  # valid as milliseconds
    p = _quietly_refused(set_cell(text, BAD_LINE, 0, "1e308")).problems[0]
    assert (p.row, p.column) == (BAD_LINE, "t_ms")
    assert p.message == (
        f"number out of range: timestamp 1e+305 s is outside {TIME_RANGE}, beyond any clock's "
        "range (the column is read in ms and converted)"
    )


@pytest.mark.parametrize(
    ("column", "name", "message"),
    [
        (1, "acc_x_m_s2", "1e+308 m/s^2 is outside [-2000, 2000] m/s^2, beyond any sensor's range"),
        (3, "acc_z_m_s2", "-1e+308 m/s^2 is outside [-2000, 2000] m/s^2"),
        (4, "gyr_x_deg_s", "1e+308 deg/s is outside [-20000, 20000] deg/s, beyond any sensor's"),
        (6, "gyr_z_deg_s", "-1e+308 deg/s is outside [-20000, 20000] deg/s"),
    ],
)
def test_a_huge_sensor_value_is_refused_at_its_row_and_column(column, name, message):
    value = "-1e308" if message.startswith("-") else "1e308"
    p = _quietly_refused(set_cell(simple_csv(), BAD_LINE, column, value)).problems[0]
    assert (p.row, p.column) == (BAD_LINE, name)
    assert p.message.startswith(message), p.message


@pytest.mark.parametrize(
    ("column", "name", "allowed"),
    [
        (0, "t_s", TIME_RANGE),
        (2, "acc_y_m_s2", "[-2000, 2000] m/s^2"),
        (5, "gyr_y_deg_s", "[-20000, 20000] deg/s"),
    ],
)
@pytest.mark.parametrize("value", ["inf", "-inf", "nan", "1e400"])
def test_a_non_finite_cell_is_named_with_the_range_it_must_lie_in(column, name, allowed, value):
    text = set_cell(simple_csv(), BAD_LINE, column, value)
    p = _quietly_refused(text).problems[0]
    assert (p.row, p.column) == (BAD_LINE, name)
    first = ("number out of range: '1e400' is beyond a double's range" if value == "1e400"
             else "NaN or infinite value")
    assert p.message.startswith(first), p.message
    assert p.message.endswith(f"; must be a finite number in {allowed}"), p.message
    assert_same_outcome(text.encode())


def test_a_row_of_infinities_is_named_at_its_timestamp():
    p = _quietly_refused(_csv_row_of("inf", range(7))).problems[0]
    assert (p.row, p.column) == (BAD_LINE, "t_s")
    assert p.message == f"NaN or infinite value; must be a finite number in {TIME_RANGE}"


def test_timestamps_at_the_bound_are_accepted_past_it_refused():
    """The bound is on the magnitude in seconds: Unix time (1.8e9 s) is far inside it."""
    lines = [HEADER] + [
        f"{MAX_TIMESTAMP_S - (599 - k) * 2.0!r},0.10,0.00,9.81,0.20,1.0,-0.10"
        for k in range(600)
    ]
    at_bound = "\n".join(lines) + "\n"
    # the largest timestamps are accepted by this check; the file is still refused, by its
    # measured rate (steps of 2 s: 0.5 Hz), at its second sample
    p = rejection(at_bound).problems[0]
    assert p.message.startswith("measured sampling rate 0.5 Hz") and p.row == 3
    past = at_bound.replace(f"\n{MAX_TIMESTAMP_S!r},", "\n1.0000000000000002e16,")
    p = rejection(past).problems[0]
    assert (p.row, p.column) == (601, "t_s") and p.message.startswith("number out of range")
    unix = "\n".join(
        [HEADER] + [f"{1.77e9 + k / 100:.2f},0.10,0.00,9.81,0.20,1.0,-0.10" for k in range(600)]
    ) + "\n"
    assert load(unix).n_samples == 600


def test_microseconds_of_unix_time_in_a_column_of_seconds_still_get_the_unit_hint():
    """The bound is loose enough that a wrong time unit is named by the rate check, as
    before."""
    lines = [HEADER] + [
        f"{1_770_000_000_000_000 + 10_000 * k},0.10,0.00,9.81,0.20,1.0,-0.10" for k in range(600)
    ]
    p = rejection("\n".join(lines) + "\n").problems[0]
    assert "the timestamps look like microseconds (100 Hz then): name the column t_us" in (
        p.message
    )


def test_valid_files_still_load():
    session = load(simple_csv())
    assert session.n_samples == 600 and session.t_s[-1] == pytest.approx(5.99)


# --- JSON -------------------------------------------------------------------------------------


def _channels_doc(changes: dict[str, float]) -> str:
    doc = _json_doc()
    for name, value in changes.items():
        doc["channels"][name][10] = value
    return json.dumps(doc)


def _rows_form_doc(changes: dict[int, float]) -> str:
    doc = _rows_doc()
    for j, value in changes.items():
        doc["rows"][10][j] = value
    return json.dumps(doc)


@pytest.mark.parametrize("value", [1e308, -1e308])
def test_json_channels_a_huge_timestamp_is_named_by_its_field_and_index(value):
    every = {name: value for name in _json_doc()["channels"]}
    for changes in (every, {"t_s": value}):
        p = _quietly_refused(_channels_doc(changes), "s.json").problems[0]
        assert (p.row, p.field, p.column) == (10, "channels.t_s", None)
        assert p.message == (
            f"number out of range: timestamp {value:g} s is outside {TIME_RANGE}, beyond any "
            "clock's range"
        )


@pytest.mark.parametrize("value", [1e308, -1e308])
def test_json_rows_a_huge_timestamp_is_named_by_its_row_and_column(value):
    for changes in ({j: value for j in range(7)}, {0: value}):
        p = _quietly_refused(_rows_form_doc(changes), "s.json").problems[0]
        assert (p.row, p.field) == (10, "rows[*][0] (t_s)")
        assert p.message.startswith(f"number out of range: timestamp {value:g} s is outside")


def test_json_a_huge_sensor_value_is_named_by_its_field():
    p = _quietly_refused(_channels_doc({"gyr_y_deg_s": -1e308}), "s.json").problems[0]
    assert (p.row, p.field) == (10, "channels.gyr_y_deg_s")
    assert p.message.startswith("-1e+308 deg/s is outside [-20000, 20000] deg/s")
    p = _quietly_refused(_rows_form_doc({1: 1e308}), "s.json").problems[0]
    assert (p.row, p.field) == (10, "rows[*][1] (acc_x_m_s2)")
    assert p.message.startswith("1e+308 m/s^2 is outside [-2000, 2000] m/s^2")


@pytest.mark.parametrize(
    ("form", "field", "allowed"),
    [
        ("channels", "channels.t_s[10]", TIME_RANGE),
        ("rows", "rows[10][0]", TIME_RANGE),
        ("channels acc", "channels.acc_x_m_s2[10]", "[-2000, 2000] m/s^2"),
        ("rows acc", "rows[10][1]", "[-2000, 2000] m/s^2"),
    ],
)
def test_json_a_number_beyond_a_double_says_the_range_it_must_lie_in(form, field, allowed):
    acc = form.endswith("acc")
    if form.startswith("channels"):
        text = _channels_doc({"acc_x_m_s2" if acc else "t_s": 123.25})
    else:
        text = _rows_form_doc({1 if acc else 0: 123.25})
    for literal, first in [
        ("1e400", "number out of range: beyond a double's range (about +/-1.8e308)"),
        ("9" * 400, "number out of range: 99999999999999999999... (400 digits)"),
    ]:
        p = _quietly_refused(text.replace("123.25", literal), "s.json").problems[0]
        assert (p.row, p.field) == (10, field)
        assert p.message == f"{first}; must be a finite number in {allowed}"


@pytest.mark.parametrize("literal", ["Infinity", "-Infinity", "NaN"])
def test_json_a_non_finite_literal_is_located_by_line_and_column(literal):
    """Not JSON, refused by the decoder, and now located like any syntax error (it was
    refused with no place at all). The same name inside a string before it is skipped."""
    doc = json.loads(_channels_doc({"t_s": 123.25}))
    doc["metadata"]["firmware"] = "NaN -Infinity"
    one_line = json.dumps(doc).replace(", 123.25,", f", {literal},")
    two_lines = one_line.replace('"channels": ', '\n"channels": ')
    for text, line in ((one_line, 1), (two_lines, 2)):
        column = text.splitlines()[line - 1].index(f", {literal},") + 3
        p = _quietly_refused(text, "s.json").problems[0]
        assert (p.row, p.column, p.field) == (line, str(column), None)
        assert p.message == (
            f"invalid JSON: {literal} is not valid JSON at line {line}, column {column} "
            "(numbers in a session must be finite)"
        )


def test_json_valid_documents_still_load():
    assert load(json.dumps(_json_doc()), "s.json").n_samples == 600
    assert load(json.dumps(_rows_doc()), "s.json").n_samples == 600


def test_nothing_downstream_sees_the_huge_timestamp(monkeypatch):
    """The range is checked before the steps of the timestamps are computed."""
    calls = []
    real = io.np.diff

    def spy(a, *args, **kwargs):
        calls.append(float(abs(a).max()))
        return real(a, *args, **kwargs)

    monkeypatch.setattr(io.np, "diff", spy)
    with pytest.raises(InputError):
        load_session(_csv_row_of("1e308", range(7)).encode(), source_name="x.csv",
                     content_type="text/csv")
    assert all(v <= MAX_TIMESTAMP_S for v in calls)


def test_one_timestamp_ahead_of_both_neighbours_is_named_at_its_own_row():
    """A corrupted timestamp within the clock range (1e12 s in a 6 s file) is the row that is
    wrong, not the next one "going backwards"."""
    p = rejection(set_cell(simple_csv(), BAD_LINE, 0, "1e12"), "s.csv").problems[0]
    assert (p.row, p.column) == (BAD_LINE, "t_s")
    assert p.message == ("timestamp out of sequence: 1e+12 s is ahead of the next one (0.1 s) "
                         "and of the one before (0.08 s)")


def test_a_first_timestamp_ahead_of_the_rest_is_named_at_the_first_row():
    first = 3  # line 1 is the metadata, line 2 the header
    p = rejection(set_cell(simple_csv(), first, 0, "1000"), "s.csv").problems[0]
    assert (p.row, p.column) == (first, "t_s")
    assert p.message == "timestamp out of sequence: 1000 s is ahead of the next one (0.01 s)"


@pytest.mark.parametrize("value, row, message", [
    # 0.08, [0.105], 0.1, 0.11: removing either 0.105 or 0.1 restores the order: the step
    # back is what is known, at the row that steps back
    ("0.105", BAD_LINE + 1, "timestamp goes backwards (0.1 s after 0.105 s)"),
    # a timestamp behind both neighbours is the row that goes backwards
    ("0.0", BAD_LINE, "timestamp goes backwards (0 s after 0.08 s)"),
])
def test_a_step_back_is_named_where_it_is_when_no_single_row_is_ahead(value, row, message):
    p = rejection(set_cell(simple_csv(), BAD_LINE, 0, value), "s.csv").problems[0]
    assert (p.row, p.column, p.message) == (row, "t_s", message)
