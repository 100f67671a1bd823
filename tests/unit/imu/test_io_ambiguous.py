"""Session files that a lenient reader would take one way silently: refused, naming the place.

A JSON key given twice, a metadata number in Python-only syntax, a mistyped CSV metadata key;
and where a JSON syntax error is (line and character column of the file).
"""

from __future__ import annotations

import json
import time

import pytest

from app.imu.io import load_session

from .conftest import simple_csv
from .test_io import _json_doc, _rows_doc, assert_same_outcome, load, rejection, set_cell

# --- JSON: a key given twice ------------------------------------------------------------------

CHANNELS = json.dumps(_json_doc()["channels"])
_CHANNEL_LINES = ",\n".join(
    f"    {json.dumps(k)}: {json.dumps(v)}" for k, v in _json_doc()["channels"].items()
)


def _json_lines(*, metadata: list[str] | None = None, after: list[str] | None = None) -> str:
    """A JSON session written one key a line (lines numbered in the comments)."""
    lines = [
        "{",  # 1
        '  "format": "afogait-imu-session",',  # 2
        '  "version": 1,',  # 3
        '  "metadata": {',  # 4
        *(metadata or ['    "sample_rate_hz": 100,', '    "placement": "afo_calf"']),
        "  },",
        *(after or []),
        f'  "channels": {CHANNELS}',
        "}",
    ]
    return "\n".join(lines) + "\n"


DUPLICATES = [
    (
        "a metadata key twice (the second would win: 100 Hz over 50 Hz)",
        _json_lines(
            metadata=[
                '    "sample_rate_hz": 50,',  # 5
                '    "placement": "afo_calf",',  # 6
                '    "sample_rate_hz": 100',  # 7
            ]
        ),
        "metadata.sample_rate_hz",
        7,
        "5",
        "duplicate key 'metadata.sample_rate_hz' (first at line 5): the document is ambiguous, "
        "a JSON reader keeps only one of the two values",
    ),
    (
        "two metadata objects",
        _json_lines(after=['  "metadata": {"sample_rate_hz": 50, "placement": "afo_calf"},']),
        "metadata",
        8,
        "3",
        "duplicate key 'metadata' (first at line 4): the document is ambiguous, "
        "a JSON reader keeps only one of the two values",
    ),
    (
        "a channel twice",
        "{\n"
        '  "format": "afogait-imu-session", "version": 1,\n'
        '  "metadata": {"sample_rate_hz": 100, "placement": "afo_calf"},\n'
        '  "channels": {\n'
        f"{_CHANNEL_LINES},\n"  # lines 5-11
        '    "t_s": [0.0, 0.01]\n'  # 12
        "  }\n"
        "}\n",
        "channels.t_s",
        12,
        "5",
        "duplicate key 'channels.t_s' (first at line 5): the document is ambiguous, "
        "a JSON reader keeps only one of the two values",
    ),
    (
        "the first repeat in the text is named: a nested one before a later top-level one",
        _json_lines(
            metadata=['    "side": "left", "side": "right",', '    "placement": "afo_calf"'],
            after=['  "version": 1,'],
        ),
        "metadata.side",
        5,
        "21",
        "duplicate key 'metadata.side' (first at line 5): the document is ambiguous, "
        "a JSON reader keeps only one of the two values",
    ),
    (
        "inside an array, the path names the index",
        '{"format": "afogait-imu-session",\n"rows": [[1, 2], {"a": 1,\n "a": 2}]}',
        "rows[1].a",
        3,
        "2",
        "duplicate key 'rows[1].a' (first at line 2): the document is ambiguous, "
        "a JSON reader keeps only one of the two values",
    ),
]


@pytest.mark.parametrize(
    ("what", "text", "field", "row", "column", "message"),
    DUPLICATES,
    ids=[c[0] for c in DUPLICATES],
)
def test_a_json_key_given_twice_is_refused_naming_its_path_and_line(
    what, text, field, row, column, message
):
    err = rejection(text, "s.json")
    assert len(err.problems) == 1
    p = err.problems[0]
    assert (p.message, p.field, p.row, p.column, p.source) == (
        message,
        field,
        row,
        column,
        "s.json",
    )


def test_lines_of_a_json_file_end_at_cr_and_crlf_too():
    text = DUPLICATES[0][1]
    for newline in ("\r\n", "\r"):
        p = rejection(text.replace("\n", newline), "s.json").problems[0]
        assert (p.field, p.row, p.column) == ("metadata.sample_rate_hz", 7, "5")


def test_the_same_document_without_the_repeat_loads():
    s = load(_json_lines(), "s.json")
    assert s.metadata.sample_rate_hz == 100.0 and s.n_samples == 600
    assert load(json.dumps(_rows_doc()), "s.json").n_samples == 600


def test_a_long_repeated_key_is_shown_cut():
    key = "k" * 1000
    text = '{"metadata": {"KEY": 1,\n"KEY": 2}}'.replace("KEY", key)
    p = rejection(text, "s.json").problems[0]
    assert p.field == "metadata." + "k" * 64 and p.row == 2
    assert p.message.startswith("duplicate key 'metadata.kkkk") and "(1009 characters)" in p.message
    assert len(p.message) < 250


def test_a_column_named_twice_in_the_rows_form_is_a_duplicate_column():
    doc = _rows_doc()
    doc["columns"][6] = "t_s"
    p = rejection(json.dumps(doc), "s.json").problems[0]
    assert p.message == "duplicate column: 't_s' and 't_s' both give t_s"


# --- JSON: where a syntax error is -----------------------------------------------------------


@pytest.mark.parametrize(
    ("raw", "row", "column", "message"),
    [
        (b'{"a": \n 1,,}', 2, 4, "Expecting property name enclosed in double quotes"),
        (b'{"a":\r 1,,}', 2, 4, "Expecting property name enclosed in double quotes"),  # CR ends
        (b'\xef\xbb\xbf{"a":\r\n\t1,,}', 2, 4, "Expecting property name enclosed in double quotes"),
        ('{\n"s\u00e9rie": 1 2}'.encode(), 2, 12, "Expecting ',' delimiter"),  # characters
        (b'{"a": [1,\n2', 2, 2, "Expecting ',' delimiter"),  # the end of the file
    ],
)
def test_a_json_syntax_error_names_the_line_and_character_column(raw, row, column, message):
    p = rejection(raw, "s.json").problems[0]
    assert p.message == f"invalid JSON: {message} at line {row}, column {column}"
    assert (p.row, p.column, p.field) == (row, str(column), None)


# --- metadata numbers: the plain decimals of a data cell ---------------------------------------

HINT = " (write a plain decimal such as 100, 99.5 or 1e2)"
NOT_PLAIN = ["1_00", "\uff11\uff10\uff10", "\u0661\u0660\u0660", "\u3000100", "100\u00a0",
             "infinity", "nan", "-inf", "0x64", "1e", "1e2.5", "100 Hz", "1,00"]


@pytest.mark.parametrize("value", NOT_PLAIN)
def test_a_csv_metadata_number_in_python_only_syntax_is_not_a_number(value):
    text = simple_csv().replace("# sample_rate_hz: 100", f"# sample_rate_hz: {value}")
    p = rejection(text).problems[0]
    assert (p.message, p.field, p.row) == (f"not a number: {value!r}{HINT}", "sample_rate_hz", 1)


@pytest.mark.parametrize("value", ["1_0", "\uff11\uff10", "1e"])
def test_the_ranges_are_read_the_same_way(value):
    for key in ("acc_range_m_s2", "gyr_range_deg_s"):
        p = rejection(simple_csv(extra_meta=f"# {key}: {value}")).problems[0]
        assert (p.message, p.field, p.row) == (f"not a number: {value!r}{HINT}", key, 2)


@pytest.mark.parametrize("value", ["100", "+100", "100.", "100.000", "1e2", "1E+2", "10000e-2",
                                   "0.1e3", " 100\t"])
def test_plain_decimals_are_metadata_numbers(value):
    text = simple_csv().replace("# sample_rate_hz: 100", f"# sample_rate_hz: {value}")
    assert load(text).metadata.sample_rate_hz == 100.0


@pytest.mark.parametrize("value", [v for v in NOT_PLAIN if v not in ("1,00", "100 Hz")])
def test_a_data_cell_refuses_what_a_metadata_number_refuses(value):
    text = set_cell(simple_csv(), 30, 6, value)  # gyr_z_deg_s of line 30
    p = rejection(text).problems[0]
    assert (p.row, p.column) == (30, "gyr_z_deg_s"), p
    assert_same_outcome(text.encode())


@pytest.mark.parametrize("value", ["-1", "+1", "1.", ".5", "-.5", "1e-1", "1E+0", "0.1e1"])
def test_a_data_cell_reads_what_a_metadata_number_reads(value):
    s = load(set_cell(simple_csv(), 30, 6, value))
    assert s.gyr_deg_s[30 - 3, 2] == float(value)


@pytest.mark.parametrize("literal", ["1" + "0" * 400, "1e400", "1" + "0" * 5000])
def test_a_json_metadata_number_beyond_a_double_is_out_of_range(literal):
    doc = _json_doc()
    doc["metadata"]["acc_range_m_s2"] = 12345
    p = rejection(json.dumps(doc).replace("12345", literal), "s.json").problems[0]
    assert (p.message, p.field, p.row) == (
        "number out of range: beyond a double's range (about +/-1.8e308); must lie in "
        "[1, 2000]",
        "metadata.acc_range_m_s2",
        None,
    )


# --- CSV metadata lines: a mistyped key is not a comment ---------------------------------------


@pytest.mark.parametrize(
    ("line", "written", "meant"),
    [
        ("# sampel_rate_hz: 100", "sampel_rate_hz", "sample_rate_hz"),
        ("# sample_rate: 100", "sample_rate", "sample_rate_hz"),
        ("# Sample rate: 100 Hz", "Sample rate", "sample_rate_hz"),
        ("# sample-rate-hz = 100", "sample-rate-hz", "sample_rate_hz"),
        ("#samplerate=100", "samplerate", "sample_rate_hz"),
        ("# sample_rate_khz: 0.1", "sample_rate_khz", "sample_rate_hz"),
        ("# placment: afo_calf", "placment", "placement"),
        ("# sides: left", "sides", "side"),
        ("# starttime: 2026-03-01T10:00:00Z", "starttime", "start_time"),
        ("# start_time_utc: 2026-03-01T10:00:00Z", "start_time_utc", "start_time"),
        ("# gyro_range_deg_s: 2000", "gyro_range_deg_s", "gyr_range_deg_s"),
        ("# acc_range_g: 16", "acc_range_g", "acc_range_m_s2"),
    ],
)
def test_a_mistyped_metadata_key_is_refused_with_the_key_it_resembles(line, written, meant):
    text = simple_csv(extra_meta="# a comment\n\n" + line)  # on line 4
    if meant == "sample_rate_hz":
        text = text.replace("# sample_rate_hz: 100\n", "# rate checked by hand\n")
    p = rejection(text).problems[0]
    assert p.message == f"unknown metadata key {written!r} at row 4 (did you mean {meant!r}?)"
    assert (p.field, p.row, p.column) == (written, 4, None)


@pytest.mark.parametrize(
    "line",
    [
        "# note: recorded after lunch",
        "# device: BNO055",
        "# operator: J. Doe",
        "# site: clinic A",
        "# firmware_version: 1.3",
        "# x = anterior, z = superior",
        "# see https://example.org/afo-logger",
        "# Sample rate 100 Hz",  # no ':' or '=': not shaped like a metadata line
        "# sample_rate_hz is declared above",
    ],
)
def test_free_text_comments_are_still_comments(line):
    s = load(simple_csv(extra_meta=line))
    assert s.metadata.sample_rate_hz == 100.0


def test_metadata_lines_of_many_spaces_are_read_in_linear_time():
    # the value's trailing-space pattern was quadratic: 20,000 spaces took 2 s, these 4 min
    spaces = " " * 200_000
    t0 = time.perf_counter()
    p = rejection(simple_csv(extra_meta=f"# firmware: a{spaces}b")).problems[0]
    assert (p.field, p.row) == ("firmware", 2) and "200002 characters" in p.message
    assert load_session(
        simple_csv(extra_meta=f"# note: a{spaces}b\n# firmware:{spaces}1.3{spaces}").encode(),
        source_name="s.csv",
    ).metadata.firmware == "1.3"
    assert time.perf_counter() - t0 < 5.0


def test_comments_longer_than_any_close_key_are_not_compared_and_could_not_match() -> None:
    """The shortcut is exact: a key longer than the bound has a difflib ratio under the
    similarity with every metadata key, however much of it it contains."""
    import difflib

    from app.imu import io

    for meta in io.METADATA_KEYS:
        padded = meta + "x" * (io._LONGEST_CLOSE_KEY + 1 - len(meta))
        assert difflib.SequenceMatcher(None, padded, meta).ratio() < io.META_KEY_SIMILARITY
    longest = max(io.METADATA_KEYS, key=len)
    at_bound = longest + "x" * (io._LONGEST_CLOSE_KEY - len(longest))
    assert difflib.SequenceMatcher(None, at_bound, longest).ratio() >= io.META_KEY_SIMILARITY
    assert io._mistyped_metadata_key(f"# {at_bound}: 1") == (at_bound, longest)
    assert io._mistyped_metadata_key("# Observation of the clinician xyzzy: walked ok") is None
