"""Session files that a lenient reader would take one way silently: refused, naming the place.

A metadata number in Python-only syntax, a mistyped CSV metadata key.
"""

from __future__ import annotations

import json
import time

import pytest

from app.imu.io import load_session

from .conftest import simple_csv
from .test_io import _json_doc, assert_same_outcome, load, rejection, set_cell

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
