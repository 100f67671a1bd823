"""Session files: the accepted forms, and every rejection with the place it names."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.errors import InputError
from app.imu.io import SessionLimits, load_session, session_schema
from app.imu.synthetic import ImuNoise, imu_from_kinematics, session_to_json

from .conftest import HEADER, simple_csv

ROOT = Path(__file__).resolve().parents[3]


def load(text: str | bytes, name: str = "s.csv", **kw):
    raw = text.encode() if isinstance(text, str) else text
    return load_session(raw, source_name=name, **kw)


def rejection(text: str | bytes, name: str = "s.csv", **kw) -> InputError:
    with pytest.raises(InputError) as info:
        load(text, name, **kw)
    return info.value


def replace_row(text: str, line_no: int, new: str) -> str:
    lines = text.splitlines()
    lines[line_no - 1] = new
    return "\n".join(lines) + "\n"


# --- accepted forms ---------------------------------------------------------------------------


def test_canonical_csv_is_read_in_canonical_units():
    s = load(simple_csv())
    assert s.n_samples == 600
    assert s.sample_rate_hz == pytest.approx(100.0)
    assert s.acc_m_s2[0].tolist() == [0.10, 0.0, 9.81]
    assert s.metadata.sample_rate_hz == 100.0 and s.metadata.placement == "afo_calf"
    assert not s.has_orientation


def test_bno055_header_aliases_milliseconds_and_rad_per_s_are_converted():
    t = np.arange(600) * 10  # ms
    rows = [
        "timestamp_ms,AccX,AccY,AccZ,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,"
        "euler_heading,euler_roll,euler_pitch,quat_w,quat_x,quat_y,quat_z"
    ]
    rows += [f"{ti},0,0,9.81,0.01,1.0,0,90,1,20,1,0,0,0" for ti in t]
    s = load("\n".join(rows))
    assert s.t_s[1] == pytest.approx(0.01)
    assert s.gyr_deg_s[0, 1] == pytest.approx(math.degrees(1.0))
    assert s.euler_deg[0].tolist() == [90.0, 20.0, 1.0]  # yaw, pitch, roll
    assert s.orientation_pitch_deg()[0] == 20.0  # Euler wins over the quaternion


def test_acceleration_declared_in_g_is_converted():
    text = simple_csv().replace("acc_x_m_s2,acc_y_m_s2,acc_z_m_s2", "acc_x_g,acc_y_g,acc_z_g")
    text = text.replace(",0.10,0.00,9.81,", ",0.01,0.00,1.00,")
    assert load(text).acc_m_s2[0, 2] == pytest.approx(9.80665)


def test_semicolon_and_tab_delimiters_are_accepted():
    assert load(simple_csv().replace(",", ";")).n_samples == 600
    assert load(simple_csv().replace(",", "\t")).n_samples == 600


def test_quaternion_pitch_follows_the_seed_sign(walk):
    _, kin = walk
    s = imu_from_kinematics(kin, orientation="quaternion", noise=ImuNoise.none())
    truth = -np.interp(s.t_s + kin.t_s[0], kin.t_s, kin.shank_angle_deg)
    assert np.max(np.abs(s.orientation_pitch_deg() - truth)) < 1e-6


@pytest.mark.parametrize("rows", [False, True])
def test_json_arrays_and_rows_forms_give_the_same_session(walk_csv, rows):
    csv_session = load(walk_csv)
    doc = session_to_json(csv_session, rows=rows)
    doc["metadata"].update(
        device_serial="BNO-1", side="left", firmware="1.2", start_time="2026-12-01T10:00:00Z"
    )
    s = load(json.dumps(doc), "s.json")
    assert np.array_equal(s.gyr_deg_s, csv_session.gyr_deg_s)
    assert np.array_equal(s.euler_deg, csv_session.euler_deg)
    assert s.metadata.device_serial == "BNO-1" and s.metadata.side == "left"


def test_examples_in_docs_load_and_validate_against_the_schema():
    import jsonschema

    # the session examples (docs/examples also holds other files, e.g. lumped parameters)
    examples = sorted((ROOT / "docs" / "examples").glob("walk_*"))
    assert {p.suffix for p in examples} >= {".csv", ".json"}
    for path in examples:
        raw = path.read_bytes()
        if path.suffix == ".json":
            jsonschema.validate(json.loads(raw), session_schema())
        assert load(raw, path.name).n_samples > 100


def test_the_packaged_schema_is_the_published_one():
    published = json.loads((ROOT / "docs" / "schemas" / "session.schema.json").read_text())
    assert session_schema() == published


def test_session_arrays_are_read_only():
    s = load(simple_csv())
    with pytest.raises(ValueError):
        s.gyr_deg_s[0, 0] = 1.0


# --- rejections: every path, with its message and location ------------------------------------

CSV_REJECTIONS = [
    # (description, transform, message fragment, expected (row, column))
    (
        "unknown column",
        lambda s: s.replace("gyr_z_deg_s", "temperature"),
        "unknown column",
        (None, "temperature"),
    ),
    (
        "missing column",
        lambda s: s.replace(",gyr_z_deg_s", "").replace(",-0.10\n", "\n"),
        "missing column gyr_z_deg_s",
        (None, "gyr_z_deg_s"),
    ),
    (
        "duplicate column",
        lambda s: s.replace("gyr_z_deg_s", "gyr_y"),
        "duplicate column",
        (None, "gyr_y"),
    ),
    (
        "mixed gyro units",
        lambda s: s.replace("gyr_y_deg_s", "gyr_y_rad_s"),
        "unit mismatch",
        (None, "gyr_x_deg_s"),
    ),
    (
        "linear acceleration",
        lambda s: s.replace("acc_x_m_s2", "lia_x"),
        "linear acceleration",
        (None, "lia_x"),
    ),
    (
        "text in a cell",
        lambda s: replace_row(s, 10, "0.0800,0.1,0,9.81,abc,0,0"),
        "not a number: 'abc'",
        (10, "gyr_x_deg_s"),
    ),
    (
        "short row",
        lambda s: replace_row(s, 12, "0.1000,0.1,0,9.81"),
        "expected 7 values",
        (12, None),
    ),
    (
        "NaN",
        lambda s: replace_row(s, 20, "0.1800,0.1,0,9.81,nan,0,0"),
        "NaN or infinite",
        (20, "gyr_x_deg_s"),
    ),
    (
        "inf",
        lambda s: replace_row(s, 21, "0.1900,0.1,inf,9.81,0,0,0"),
        "NaN or infinite",
        (21, "acc_y_m_s2"),
    ),
    (
        "duplicate timestamp",
        lambda s: replace_row(s, 30, "0.2600,0.1,0,9.81,0,0,0"),
        "duplicate timestamp",
        (30, "t_s"),
    ),
    (
        "time going back",
        lambda s: replace_row(s, 30, "0.1000,0.1,0,9.81,0,0,0"),
        "goes backwards",
        (30, "t_s"),
    ),
    (
        "gap",
        lambda s: "\n".join(s.splitlines()[:50] + s.splitlines()[60:]) + "\n",
        "gap of 0.110 s",
        (51, "t_s"),
    ),
    ("empty row", lambda s: replace_row(s, 40, ""), "empty row", (40, None)),
    (
        "saturated gyro",
        lambda s: (
            "\n".join(
                line if not (40 <= k < 44) else line.rsplit(",", 3)[0] + ",0,2000,0"
                for k, line in enumerate(s.splitlines())
            )
            + "\n"
        ),
        "saturated",
        (41, "gyr_y_deg_s"),
    ),
    (
        "acc in g but declared m/s^2",
        lambda s: s.replace(",9.81,", ",1.00,"),
        "look like g",
        (None, "acc_x_m_s2"),
    ),
    ("no data", lambda s: "\n".join(s.splitlines()[:2]) + "\n", "no data rows", (3, None)),
    (
        "too short",
        lambda s: "\n".join(s.splitlines()[:200]) + "\n",
        "too short for 3 gait cycles",
        (None, None),
    ),
]


@pytest.mark.parametrize(
    ("what", "transform", "message", "where"), CSV_REJECTIONS, ids=[c[0] for c in CSV_REJECTIONS]
)
def test_csv_rejection_names_the_problem_and_its_place(what, transform, message, where):
    err = rejection(transform(simple_csv()))
    p = err.problems[0]
    assert message in p.message
    assert p.source == "s.csv"
    assert (p.row, p.column) == where
    assert err.status_hint == 422


def test_declared_rate_off_by_more_than_5_percent_is_rejected():
    err = rejection(simple_csv(rate_hz=100.0).replace("sample_rate_hz: 100", "sample_rate_hz: 90"))
    assert err.problems[0].field == "sample_rate_hz"
    assert "11.1 % off the declared 90 Hz" in err.problems[0].message


def test_rate_within_5_percent_is_accepted():
    load(simple_csv().replace("sample_rate_hz: 100", "sample_rate_hz: 104"))


def test_saturation_at_the_declared_range_is_rejected():
    text = simple_csv(extra_meta="# acc_range_m_s2: 9.81")
    err = rejection(text)
    assert "reaches the declared range" in err.problems[0].message
    assert (err.problems[0].row, err.problems[0].column) == (4, "acc_z_m_s2")


def test_gyro_declared_rad_s_holding_deg_s_is_rejected():
    text = simple_csv().replace("_deg_s", "_rad_s").replace(",0.20,", ",60.0,")
    assert "look like deg/s" in rejection(text).problems[0].message


@pytest.mark.parametrize(
    ("meta", "field", "message"),
    [  # placement, side and an unreadable start_time: with their rows, further down
        ("# start_time: 2026-03-01", "start_time", "is a date without a time of day"),
        ("# sample_rate_hz: fast", "sample_rate_hz", "not a number"),
    ],
)
def test_bad_metadata_is_rejected_by_field(meta, field, message):
    err = rejection(
        simple_csv(extra_meta=meta).replace("# sample_rate_hz: 100\n", "")
        if field == "sample_rate_hz"
        else simple_csv(extra_meta=meta)
    )
    assert err.problems[0].field == field
    assert message in err.problems[0].message


@pytest.mark.parametrize(
    ("start", "message"),
    [
        ("9999-12-31T23:00:00-05:00", "cannot be expressed in UTC"),
        ("0001-01-01T00:00:00+05:00", "cannot be expressed in UTC"),
        ("0001-01-01T00:00:00+00:00", "not a plausible recording time"),
        ("1989-12-31T23:59:59Z", "not a plausible recording time"),
        ("9999-12-31T23:59:59.999999+00:00", "not a plausible recording time"),
    ],
)
def test_a_start_time_outside_utc_or_plausible_recording_years_is_refused(start, message):
    p = rejection(simple_csv(extra_meta=f"# start_time: {start}")).problems[0]
    assert p.field == "start_time" and message in p.message and start in p.message


def test_start_time_plausibility_window():
    from datetime import UTC, datetime, timedelta

    from app.imu.io import check_start_time

    now = datetime(2026, 3, 1, 12, 0, tzinfo=UTC)
    earliest = check_start_time("1990-01-01T00:00:00Z", "f", now=now)
    assert earliest == datetime(1990, 1, 1, tzinfo=UTC)
    assert check_start_time("2026-03-02T07:00:00-05:00", "f", now=now) == now + timedelta(days=1)
    assert check_start_time("2026-03-01T10:00:00", "f", now=now).tzinfo is UTC  # read as UTC
    # and kept so: the session's recording time, beside the text as given
    meta = load(simple_csv(extra_meta="# start_time: 2026-03-01T10:00:00 ")).metadata
    assert meta.start_time == "2026-03-01T10:00:00"
    assert meta.start_time_utc == datetime(2026, 3, 1, 10, tzinfo=UTC)
    meta = load(simple_csv(extra_meta="# start_time: 2026-03-01T10:00:00-05:00")).metadata
    assert meta.start_time_utc == datetime(2026, 3, 1, 15, tzinfo=UTC)
    with pytest.raises(InputError, match="plausible"):
        check_start_time("2026-03-02T12:00:01Z", "f", now=now)
    # a recording that started just now loads
    stamp = datetime.now(UTC).isoformat()
    assert load(simple_csv(extra_meta=f"# start_time: {stamp}")).metadata.start_time == stamp


def test_file_over_the_size_limit_is_a_413():
    err = rejection(simple_csv(), limits=SessionLimits(max_bytes=1000))
    assert err.status_hint == 413 and "over the limit" in str(err)


def test_session_over_the_duration_limit_is_a_413():
    err = rejection(simple_csv(), limits=SessionLimits(max_duration_s=5.0))
    assert err.status_hint == 413 and err.problems[0].field == "duration"


@pytest.mark.parametrize(
    ("raw", "message"),
    [(b"", "empty"), (b"\xff\xfe\x00bad", "not UTF-8"), (b"# only a comment\n", "no header")],
)
def test_unreadable_files_are_rejected(raw, message):
    assert message in str(rejection(raw))


def test_unsupported_content_type_is_rejected():
    err = rejection(simple_csv(), content_type="application/zip")
    assert err.problems[0].field == "content_type"


def test_json_declared_as_csv_is_rejected():
    assert "looks like JSON" in str(rejection("{}", content_type="text/csv"))


def _json_doc(n: int = 600) -> dict:
    t = (np.arange(n) / 100.0).tolist()
    ch = {"t_s": t}
    for name, v in [
        ("acc_x_m_s2", 0.1),
        ("acc_y_m_s2", 0.0),
        ("acc_z_m_s2", 9.81),
        ("gyr_x_deg_s", 0.2),
        ("gyr_y_deg_s", 1.0),
        ("gyr_z_deg_s", 0.0),
    ]:
        ch[name] = [v] * n
    return {
        "format": "afogait-imu-session",
        "version": 1,
        "metadata": {"sample_rate_hz": 100, "placement": "afo_calf"},
        "channels": ch,
    }


def _mutate(path: str, value):
    doc = _json_doc()
    target = doc
    keys = path.split(".")
    for k in keys[:-1]:
        target = target[k]
    if value is KeyError:
        del target[keys[-1]]
    else:
        target[keys[-1]] = value
    return doc


JSON_REJECTIONS = [
    (
        "wrong format tag",
        _mutate("format", "other"),
        "format",
        'must be "afogait-imu-session", not "other"',
    ),
    (
        "missing metadata",
        _mutate("metadata", KeyError),
        "metadata",
        "missing required field 'metadata'",
    ),
    (
        "missing rate",
        _mutate("metadata.sample_rate_hz", KeyError),
        "metadata.sample_rate_hz",
        "missing required field 'metadata.sample_rate_hz'",
    ),
    (
        "unknown metadata",
        _mutate("metadata.colour", "red"),
        "metadata.colour",
        "unknown field 'metadata.colour'; allowed: acc_range_m_s2, device_serial,",
    ),
    ("bad placement", _mutate("metadata.placement", "wrist"), "metadata.placement", "afo_calf"),
    ("unknown channel", _mutate("channels.temp", [1.0] * 600), "channels.temp", "unknown column"),
    (
        "missing channel",
        _mutate("channels.gyr_z_deg_s", KeyError),
        "channels.gyr_z_deg_s",
        "missing column",
    ),
    (
        "string sample",
        _mutate("channels.gyr_x_deg_s", [0.0] * 5 + ["x"] + [0.0] * 594),
        "channels.gyr_x_deg_s[5]",
        "not a number",
    ),
    (
        "null sample",
        _mutate("channels.gyr_x_deg_s", [0.0] * 7 + [None] + [0.0] * 592),
        "channels.gyr_x_deg_s[7]",
        "not a number",
    ),
    (
        "length mismatch",
        _mutate("channels.gyr_x_deg_s", [0.0] * 599),
        "channels.gyr_x_deg_s",
        "has 599 samples",
    ),
    (
        "channel not a list",
        _mutate("channels.gyr_x_deg_s", 3),
        "channels.gyr_x_deg_s",
        "must be an array, not a number",
    ),
]


@pytest.mark.parametrize(
    ("what", "doc", "field", "message"), JSON_REJECTIONS, ids=[c[0] for c in JSON_REJECTIONS]
)
def test_json_rejection_names_the_field(what, doc, field, message):
    err = rejection(json.dumps(doc), "s.json")
    assert any(message in p.message for p in err.problems), err
    assert err.problems[0].field == field


def test_json_nan_literal_and_syntax_errors_are_rejected():
    assert "NaN is not valid JSON" in str(rejection('{"a": NaN}', "s.json"))
    err = rejection('{"a": \n 1,,}', "s.json")
    assert "invalid JSON" in str(err) and err.problems[0].row == 2


def test_json_rows_form_names_the_bad_row():
    doc = _json_doc()
    cols = list(doc["channels"])
    rows = [list(r) for r in zip(*doc["channels"].values(), strict=True)]
    rows[42] = rows[42][:3]
    doc2 = {k: doc[k] for k in ("format", "version", "metadata")} | {"columns": cols, "rows": rows}
    err = rejection(json.dumps(doc2), "s.json")
    assert err.problems[0].row == 42
    assert "expected a list of 7 values (one per column), found 3" in str(err)
    rows[42] = {"t_s": 1.0}
    err = rejection(json.dumps(doc2 | {"rows": rows}), "s.json")
    assert "expected a list of 7 values (one per column), found an object" in str(err)


def test_a_session_with_no_samples_says_so_without_a_row_that_does_not_exist():
    """A JSON session whose channels are all empty was located at "row 0"."""
    doc = _json_doc()
    doc["channels"] = {name: [] for name in doc["channels"]}
    (problem,) = rejection(json.dumps(doc), "s.json").problems
    assert problem.message == "needs at least 2 samples, found 0"
    assert problem.row is None and problem.field == "channels.t_s"
    doc["channels"] = {name: values[:1] for name, values in _json_doc()["channels"].items()}
    (problem,) = rejection(json.dumps(doc), "s.json").problems
    assert problem.message == "needs at least 2 samples, found 1"


def test_a_csv_file_declared_as_json_is_told_so():
    """The reverse of "content looks like JSON but was declared CSV"."""
    err = rejection(simple_csv(), "walk.csv", content_type="application/json")
    (problem,) = err.problems
    assert problem.message.startswith("invalid JSON: Expecting value at line 1, column 1")
    assert problem.message.endswith("; the content looks like CSV (a header line of "
                                    "delimited names), send it as text/csv")
    # a leading blank line, a spreadsheet's quoted header, semicolons: CSV all the same
    for csv_text in ("\n" + simple_csv(), '"t_s","acc_x"\n0,1\n', "t_s;acc_x\n0;1\n"):
        err = rejection(csv_text, "walk.csv", content_type="application/json")
        assert "looks like CSV" in str(err), csv_text[:20]
    # broken JSON is not taken for CSV
    assert "looks like CSV" not in str(rejection('{"a": \n 1,,}', "s.json"))


def test_a_declared_charset_other_than_utf8_is_refused_where_it_would_change_the_meaning():
    """A session is read as UTF-8; a CSV label saying otherwise is refused (415, field
    content_type) when it could change what the bytes mean: on bytes that are not plain ASCII,
    and always for the wide charsets (UTF-16/32, whose ASCII text has zero bytes between the
    characters). Harmless on plain ASCII in an ASCII-compatible charset, and ignored for JSON,
    whose media type has no charset parameter (RFC 8259)."""
    text = simple_csv()
    assert load(text, content_type='text/csv; charset="ISO-8859-1"').n_samples > 0  # ASCII
    latin = "# firmware: caf\u00e9\n" + text  # non-ASCII (UTF-8 bytes)
    err = rejection(latin.encode(), content_type="text/csv; charset=iso-8859-1")
    (problem,) = err.problems
    assert err.status_hint == 415 and problem.field == "content_type"
    assert problem.message.startswith("the content type declares charset=iso-8859-1; sessions "
                                      "are read as UTF-8")
    for label in ("utf-16", "UTF-16LE", "utf-32"):
        err = rejection(text, content_type=f"text/csv; charset={label}")
        assert err.status_hint == 415 and f"charset={label.lower()}" in str(err)
    # UTF-8 however it is written
    for label in ("UTF-8", '" utf-8 "', "'utf-8'", "csUTF8"):
        assert load(latin.encode(), content_type=f"text/csv; charset={label}").n_samples > 0
    assert load(latin.encode(), content_type='text/csv; x="a;charset=latin1"; charset=utf-8'
                ).n_samples > 0
    doc = json.dumps(_json_doc() | {"metadata": {**_json_doc()["metadata"],
                                                 "firmware": "caf\u00e9"}})
    assert load(doc.encode(), "s.json",
                content_type="application/json; charset=ISO-8859-1").n_samples > 0


def test_json_with_both_forms_is_rejected():
    doc = _json_doc()
    doc["columns"] = list(doc["channels"])
    doc["rows"] = [[0.0] * 7]
    assert "not both" in str(rejection(json.dumps(doc), "s.json"))
    del doc["channels"], doc["columns"], doc["rows"]
    assert "either as 'channels'" in str(rejection(json.dumps(doc), "s.json"))


# --- fuzzing ----------------------------------------------------------------------------------

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FUZZ
@given(st.binary(max_size=2000))
def test_arbitrary_bytes_either_load_or_raise_input_error(raw):
    for name in ("f.csv", "f.json"):
        try:
            load(raw, name)
        except InputError as exc:
            assert exc.problems and all(p.message for p in exc.problems)


cell = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["", " ", "x", "1e999", "-", "0x1", "1_0", '"1"', "1,2"]),
    st.integers(-(10**6), 10**6).map(str),
)


@FUZZ
@given(st.lists(st.tuples(st.integers(0, 599), st.integers(0, 6), cell), max_size=4))
def test_corrupted_cells_in_a_valid_csv_are_located_or_accepted(edits):
    lines = simple_csv().splitlines()
    for row, col, value in edits:
        cells = lines[row + 2].split(",")
        cells[col] = value
        lines[row + 2] = ",".join(cells)
    text = "\n".join(lines) + "\n"
    try:
        s = load(text)
    except InputError as exc:
        p = exc.problems[0]
        assert p.source == "s.csv" and p.message
        if p.row is not None:
            assert 3 <= p.row <= 602
    else:
        assert np.all(np.isfinite(s.acc_m_s2)) and np.all(np.diff(s.t_s) > 0)


json_value = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=False) | st.text(max_size=5) | st.integers(),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3)
    ),
    max_leaves=10,
)


@FUZZ
@given(
    st.sampled_from(
        [
            "format",
            "version",
            "metadata",
            "channels",
            "metadata.side",
            "metadata.sample_rate_hz",
            "channels.gyr_y_deg_s",
            "channels.t_s",
            "columns",
            "rows",
        ]
    ),
    json_value,
)
def test_json_with_any_field_replaced_loads_or_raises_input_error(path, value):
    doc = _mutate(path, value)
    try:
        s = load(json.dumps(doc), "s.json")
    except InputError as exc:
        assert exc.problems[0].source == "s.json"
    else:
        assert s.n_samples == 600


def test_header_line_alone_is_rejected():
    assert "no data rows" in str(rejection(HEADER + "\n"))


# --- the remaining rejection paths, one line each -------------------------------------------


def _with_orientation(kind: str, bad_row: int) -> str:
    lines = simple_csv().splitlines()
    cols = ",yaw_deg,pitch_deg,roll_deg" if kind == "euler" else ",qw,qx,qy,qz"
    good = ",0,10,0" if kind == "euler" else ",1,0,0,0"
    bad = ",0,400,0" if kind == "euler" else ",1,1,0,0"
    lines[1] += cols
    for k in range(2, len(lines)):
        lines[k] += bad if k == bad_row - 1 else good
    return "\n".join(lines) + "\n"


MORE_REJECTIONS = [
    (
        "metadata twice",
        simple_csv(extra_meta="# sample_rate_hz: 100"),
        "given twice",
        (2, None, "sample_rate_hz"),
    ),
    (
        "rate out of range",
        simple_csv().replace("sample_rate_hz: 100", "sample_rate_hz: 0.5"),
        "outside [1, 10000]",
        (1, None, "sample_rate_hz"),  # the metadata line's row
    ),
    (
        "a single sample",
        "\n".join(simple_csv().splitlines()[:3]) + "\n",
        "at least 2 samples",
        (3, "t_s", None),
    ),
    (
        "underscore number",
        replace_row(simple_csv(), 9, "0.0700,1_0,0,9.81,0,0,0"),
        "not a plain number",
        (9, "acc_x_m_s2", None),
    ),
    (
        "Euler angle in radians?",
        _with_orientation("euler", 50),
        "outside [-360, 360]",
        (50, "pitch_deg", None),
    ),
    (
        "quaternion not unit",
        _with_orientation("quat", 60),
        "quaternion norm 1.414",
        (60, "qw", None),
    ),
    (
        "gyro deg/s holding rad/s",
        simple_csv()
        .replace(",0.20,", ",0.01,")
        .replace(",0.10,0.00,9.81,", ",9.00,0.00,9.81,", 300),
        "look like rad/s",
        (None, "gyr_x_deg_s", None),
    ),
    (
        "accelerometer nowhere near g",
        simple_csv().replace(",9.81,", ",40.0,"),
        "not near gravity",
        (None, "acc_x_m_s2", None),
    ),
]


@pytest.mark.parametrize(
    ("what", "text", "message", "where"), MORE_REJECTIONS, ids=[c[0] for c in MORE_REJECTIONS]
)
def test_more_rejections_name_the_problem_and_its_place(what, text, message, where):
    p = rejection(text).problems[0]
    assert message in p.message
    assert (p.row, p.column, p.field) == where


def test_json_rejections_of_shape():
    assert "must be an object" in str(rejection("[1, 2]", "s.json"))
    doc = _json_doc()
    cols = list(doc["channels"])
    rows = [list(r) for r in zip(*doc["channels"].values(), strict=True)]
    rows[7][2] = "x"
    doc2 = {k: doc[k] for k in ("format", "version", "metadata")} | {"columns": cols, "rows": rows}
    p = rejection(json.dumps(doc2), "s.json").problems[0]
    assert p.message == 'not a number: "x"' and p.field == "rows[7][2]" and p.row == 7


@pytest.mark.parametrize(("value", "shown"), [
    (None, "not a number: null"), (True, "not a number: true"),
    (list(range(100_000)), "not a number: an array"),
    ({"v": "y" * 100_000}, "not a number: an object"),
    ("y" * 100_000, 'not a number: "' + "y" * 39 + '... (100002 characters)'),
])
def test_a_sample_that_is_no_number_is_named_in_json_and_never_echoed_whole(value, shown):
    """docs/session-format.md: a value is shown only when short, never a whole array (a
    100,000-element list in one cell was echoed into a 1.4 MB error), in JSON's spelling."""
    doc = _json_doc()
    doc["channels"]["gyr_y_deg_s"][5] = value
    p = rejection(json.dumps(doc), "s.json").problems[0]
    assert p.message == shown and p.field == "channels.gyr_y_deg_s[5]" and p.row == 5
    assert len(str(rejection(json.dumps(doc), "s.json"))) < 400


# --- the fast CSV path (pyarrow) and the general one (loadtxt + location) agree -------------


def _outcome(raw: bytes, general: bool):
    """(arrays, None) of a loaded session or (None, problems) of a rejection; with
    ``general`` the fast path is switched off."""
    from contextlib import nullcontext
    from unittest import mock

    import app.imu.io as io_mod

    off = mock.patch.object(io_mod, "_fast_numeric_block", return_value=None)
    try:
        with off if general else nullcontext():
            s = load_session(raw, source_name="s.csv")
    except InputError as exc:
        return None, [(p.message, p.row, p.column, p.field) for p in exc.problems]
    return (s.t_s, s.acc_m_s2, s.gyr_deg_s), None


def assert_same_outcome(raw: bytes) -> None:
    fast, fast_err = _outcome(raw, general=False)
    slow, slow_err = _outcome(raw, general=True)
    assert fast_err == slow_err
    if fast is not None:
        for a, b in zip(fast, slow, strict=True):
            assert a.shape == b.shape
            # bit for bit, so -0.0 and 0.0 differ too
            assert a.tobytes() == b.tobytes()


def test_plain_numeric_rows_take_the_fast_path():
    from app.imu.io import _fast_numeric_block

    text = simple_csv()
    body = text.split(HEADER + "\n", 1)[1].encode()
    columns = _fast_numeric_block(body, 0, ",", 7)
    assert columns is not None
    data = np.column_stack(columns)
    assert data.shape == (600, 7)
    assert data[0].tolist() == [0.0, 0.10, 0.0, 9.81, 0.20, 0.0, -0.10]
    assert_same_outcome(text.encode())


@pytest.mark.parametrize(
    "body",
    [
        b"0.0,1e3,0,9.81,0,0,0\n",  # exponent
        b'0.0,"1",0,9.81,0,0,0\n',  # quoted
        b"0.0, 1,0,9.81,0,0,0\n",  # blank inside a cell
        b"0.0,nan,0,9.81,0,0,0\n",
        b"0.0,inf,0,9.81,0,0,0\n",
        b"0.0,1_0,0,9.81,0,0,0\n",
        b"0.0,,0,9.81,0,0,0\n",  # empty cell
        b"0.0,1,0,9.81,0,0\n",  # short row
        b"0.0,1,0,9.81,0,0,0,0\n",  # long row
        b"0.0,1,0,9.81,0,0,0\n\n0.01,1,0,9.81,0,0,0\n",  # empty row inside
        b"\n0.0,1,0,9.81,0,0,0\n",  # empty row right after the header
        b"0.0,1.2.3,0,9.81,0,0,0\n",
        b"0.0,-,0,9.81,0,0,0\n",
        b"0.0,1-2,0,9.81,0,0,0\n",
        b"0.0,.,0,9.81,0,0,0\n",
        b"",
        b"\n\n",
    ],
)
def test_anything_but_plain_numbers_leaves_the_fast_path(body):
    from app.imu.io import _fast_numeric_block

    assert _fast_numeric_block(body, 0, ",", 7) is None


@pytest.mark.parametrize(
    "transform",
    [
        lambda t: t.replace("\n", "\r\n"),  # CRLF
        lambda t: t.replace("\n", "\r"),  # old Mac line ends
        lambda t: "\ufeff" + t,  # UTF-8 BOM
        lambda t: t + "\n\n\r\n",  # trailing blank lines
        lambda t: t + "  \n",  # a trailing line of blanks (general path)
        lambda t: t.replace(HEADER + "\n", HEADER + "\n\n"),  # empty row after the header
        lambda t: t.replace(",", ";"),
        lambda t: t.replace(",", "\t"),
        lambda t: t.replace("0.10,", "+.10,").replace(",-0.10", ",-.1"),
        lambda t: t.replace("0.00,9.81", "-0,9.81"),  # negative zero
        lambda t: t.replace("9.81", "9.8100000000000000000000001"),  # more digits than a double
        lambda t: "# comment\n\n# firmware: 1.2\n" + t,
        lambda t: t.replace("\n5.9900,", "\n5.9900e0,"),  # one cell for the general path
        lambda t: t.rstrip("\n"),  # no final line end
    ],
)
def test_fast_and_general_paths_give_the_same_session(transform):
    assert_same_outcome(transform(simple_csv()).encode())


plain_cell = st.text(alphabet="0123456789.+-", max_size=7)


@FUZZ
@given(
    st.lists(st.tuples(st.integers(0, 599), st.integers(0, 6), plain_cell), max_size=4),
    st.sampled_from(["\n", "\r\n"]),
)
def test_fast_and_general_paths_agree_on_corrupted_numeric_cells(edits, newline):
    lines = simple_csv().splitlines()
    for row, col, value in edits:
        cells = lines[row + 2].split(",")
        cells[col] = value
        lines[row + 2] = ",".join(cells)
    assert_same_outcome((newline.join(lines) + newline).encode())


def file_lines(text: str) -> list[str]:
    """``text``'s lines as a session file's: ended by LF, CRLF or CR only."""
    import re

    lines = re.split(r"\r\n|\r|\n", text)
    return lines[:-1] if lines[-1] == "" else lines


@FUZZ
@given(st.text(alphabet="a# \t\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029", max_size=40))
def test_the_preamble_is_split_into_lines_at_lf_crlf_and_cr_only(text):
    from app.imu.io import _preamble

    head, body_at = _preamble(text)
    lines = file_lines(text)
    assert head == lines[: len(head)]
    assert file_lines(text[body_at:]) == lines[len(head) :]


def replace_line(text: str, line_no: int, new: str) -> str:
    """:func:`replace_row` splitting at line feeds only."""
    lines = text.split("\n")
    lines[line_no - 1] = new
    return "\n".join(lines)


# The characters str.splitlines also breaks at, and others numpy would strip from a number.
NOT_LINE_ENDS = ["\x0b", "\x0c", "\x1c", "\x1d", "\x1e", "\x85", "\u2028", "\u2029"]


@pytest.mark.parametrize("ch", NOT_LINE_ENDS)
def test_only_lf_crlf_and_cr_end_a_line_so_rows_are_line_numbers(ch):
    # in comments before the header: text, the header and rows unmoved
    text = simple_csv(extra_meta=f"# operator: J{ch}Doe\n# note: 1.2{ch}beta")
    session = load(text)
    assert session.n_samples == 600
    p = rejection(replace_line(text, 12, "0.0800,0.1,0,9.81,abc,0,0")).problems[0]
    assert (p.row, p.column, p.message) == (12, "gyr_x_deg_s", "not a number: 'abc'")
    # in a metadata value (stored, so refused: app.text_rules) the refusal names its line
    p = rejection(simple_csv(extra_meta=f"# operator: J{ch}Doe\n# firmware: 1.2{ch}beta")
                  ).problems[0]
    assert (p.field, p.row) == ("firmware", 3) and "character U+" in p.message


@pytest.mark.parametrize("ch", [*NOT_LINE_ENDS, "\x00", "\x1a", "\x7f", "\u200b", "\ufeff",
                                "\u00a0", "\u3000"])
@pytest.mark.parametrize("at", ["end", "start", "middle"])
def test_a_control_or_invisible_character_in_a_data_row_is_refused_by_row_and_column(ch, at):
    # HEADER is line 2 (after the rate line); line 8 is the sixth data row
    line = simple_csv().splitlines()[7]
    cells = line.split(",")
    if at == "end":  # after the last cell (a form feed ending the line)
        edited, column = line + ch, "gyr_z_deg_s"
    elif at == "start":
        edited, column = ch + line, "t_s"
    else:
        cells[4] = cells[4] + ch
        edited, column = ",".join(cells), "gyr_x_deg_s"
    text = replace_row(simple_csv(), 8, edited)
    p = rejection(text).problems[0]
    assert (p.row, p.column) == (8, column)
    assert f"U+{ord(ch):04X}" in p.message and "in a data row" in p.message
    assert_same_outcome(text.encode())


def test_a_form_feed_ending_a_data_line_is_named_not_an_empty_row():
    text = replace_row(simple_csv(), 8, simple_csv().splitlines()[7] + "\x0c")
    p = rejection(text).problems[0]
    assert (p.row, p.column) == (8, "gyr_z_deg_s")
    assert p.message.startswith("control character U+000C (FORM FEED) in a data row")


def test_a_control_character_in_a_header_name_is_refused_by_row_and_column():
    p = rejection(simple_csv().replace(HEADER, HEADER + "\x00")).problems[0]
    assert (p.row, p.column) == (2, "gyr_z_deg_s\x00")
    assert "at header column 7 holds a control character U+0000 (NUL)" in p.message
    p = rejection(simple_csv().replace("acc_y_m_s2", "acc_y\u200b_m_s2")).problems[0]
    assert (p.row, p.column) == (2, "acc_y\u200b_m_s2")
    assert "holds an invisible character U+200B (ZERO WIDTH SPACE)" in p.message


@pytest.mark.parametrize("form", ["channels", "rows"])
def test_json_integer_too_large_for_a_double_is_named(walk_csv, form):
    doc = json.loads(json.dumps(session_to_json(load(walk_csv), rows=form == "rows")))
    if form == "rows":
        doc["rows"][7][1] = 10**400
        field = "rows[7][1]"
    else:
        doc["channels"]["acc_x_m_s2"][7] = 10**400
        field = "channels.acc_x_m_s2[7]"
    err = rejection(json.dumps(doc), "s.json")
    p = err.problems[0]
    assert "out of range" in p.message and "401 digits" in p.message
    assert p.field == field and p.row == 7


def test_json_numbers_of_any_int_or_float_mix_load():
    from app.imu.io import _numeric_array

    assert _numeric_array([1, 2.5, -3], "s.json", "x").tolist() == [1.0, 2.5, -3.0]
    assert _numeric_array([[1, 2.0], [3, 4]], "s.json", "rows", width=2).shape == (2, 2)
    with pytest.raises(InputError) as info:
        _numeric_array([1, True, 3], "s.json", "x")
    assert info.value.problems[0].field == "x[1]"
    with pytest.raises(InputError) as info:
        _numeric_array([[1, 2], [3, "4"]], "s.json", "rows", width=2)
    assert info.value.problems[0].field == "rows[1][1]"


# --- cells and names no reader should choke on: located, never a csv/int internals error -----

LOCATED = [
    (
        "data cell over csv's 128 KiB field limit",
        replace_row(simple_csv(), 9, "0.0700," + "x" * 140_000 + ",0,9.81,0,0,0"),
        "(140000 characters)",
        (9, "acc_x_m_s2", None),
    ),
    (
        "quoted valid number",
        replace_row(simple_csv(), 12, '0.1000,0.10,0.00,9.81,0.20,"1.5",-0.10'),
        "numbers must not be quoted",
        (12, "gyr_y_deg_s", None),
    ),
    (
        "full-width digits",
        replace_row(simple_csv(), 12, "0.1000,0.10,0.00,9.81,0.20,\uff11\uff12,-0.10"),
        "only ASCII digits",
        (12, "gyr_y_deg_s", None),
    ),
    (
        "Arabic-Indic digit",
        replace_row(simple_csv(), 12, "0.1000,0.10,0.00,\u0663,0.20,0.5,-0.10"),
        "only ASCII digits",
        (12, "acc_z_m_s2", None),
    ),
    (
        "header cell over csv's field limit",
        simple_csv().replace(HEADER, HEADER + "," + "x" * 140_000),
        "the header row could not be read",
        (2, None, None),
    ),
    (
        "header cell long but under the csv limit",
        simple_csv().replace(HEADER, HEADER + "," + "x" * 1000),
        "longer than 64 characters",
        (2, "x" * 64, None),
    ),
]


@pytest.mark.parametrize(
    ("what", "text", "message", "where"), LOCATED, ids=[c[0] for c in LOCATED]
)
def test_unreadable_cells_and_names_are_located(what, text, message, where):
    p = rejection(text).problems[0]
    assert message in p.message
    assert (p.row, p.column, p.field) == where
    assert len(p.message) < 300  # the cell is not echoed whole


def test_json_integer_of_thousands_of_digits_is_named_without_interpreter_internals(walk_csv):
    doc = json.loads(json.dumps(session_to_json(load(walk_csv), rows=True)))
    doc["rows"][3][1] = 123456789.5
    text = json.dumps(doc).replace("123456789.5", "9" * 5000)
    message = str(rejection(text, "s.json"))
    assert "(5000 digits)" in message and "set_int_max_str_digits" not in message
    assert rejection(text, "s.json").problems[0].field == "rows[3][1]"


# --- a single sample beyond any sensor's range (io.PHYSICAL_LIMITS) --------------------------


def set_cell(text: str, line_no: int, column: int, value: str) -> str:
    lines = text.splitlines()
    cells = lines[line_no - 1].split(",")
    cells[column] = value
    lines[line_no - 1] = ",".join(cells)
    return "\n".join(lines) + "\n"


PHYSICAL = [
    ("acceleration 1e30", 40, 3, "1e30", "acc_z_m_s2", "m/s^2"),
    ("acceleration -2001", 41, 1, "-2001", "acc_x_m_s2", "m/s^2"),
    ("angular rate 1e30", 408, 5, "1e30", "gyr_y_deg_s", "deg/s"),
    ("angular rate 20001", 50, 4, "-20001", "gyr_x_deg_s", "deg/s"),
]


@pytest.mark.parametrize(
    ("what", "row", "col", "value", "column", "unit"), PHYSICAL, ids=[c[0] for c in PHYSICAL]
)
def test_a_single_sample_beyond_any_sensors_range_is_located(what, row, col, value, column, unit):
    p = rejection(set_cell(simple_csv(), row, col, value)).problems[0]
    assert "beyond any sensor's range" in p.message and unit in p.message
    assert (p.row, p.column) == (row, column)


def test_the_physical_limits_themselves_are_accepted(walk_csv):
    text = walk_csv.decode()
    header = next(k for k, line in enumerate(text.splitlines(), 1) if line.startswith("t_s"))
    names = text.splitlines()[header - 1].split(",")
    row = header + 100
    text = set_cell(text, row, names.index("acc_x_m_s2"), "2000")
    text = set_cell(text, row, names.index("gyr_x_deg_s"), "-20000")
    session = load(text)
    assert session.acc_m_s2[99, 0] == 2000.0 and session.gyr_deg_s[99, 0] == -20000.0


def test_acceleration_in_g_is_bounded_after_conversion():
    text = simple_csv().replace(HEADER, HEADER.replace("_m_s2", "_g"))
    text = set_cell(text.replace(",9.81,", ",1.0,"), 30, 3, "204")  # 204 g = 2000.5 m/s^2
    p = rejection(text).problems[0]
    assert "beyond any sensor's range" in p.message and (p.row, p.column) == (30, "acc_z_g")


@pytest.mark.parametrize("key", ["device_serial", "firmware", "start_time", "side"])
def test_a_metadata_value_over_128_characters_is_refused_by_field(key):
    p = rejection(simple_csv(extra_meta=f"# {key}: " + "A" * 1_000_000)).problems[0]
    assert "1000000 characters; at most 128" in p.message and p.field == key
    assert load(simple_csv(extra_meta="# device_serial: " + "A" * 128)).metadata.device_serial


def test_a_long_json_metadata_value_is_refused_by_the_schema():
    doc = _json_doc()
    doc["metadata"]["device_serial"] = "A" * 129
    assert rejection(json.dumps(doc), "s.json").problems[0].field == "metadata.device_serial"


def test_unknown_columns_past_the_first_20_are_counted_not_listed():
    from app.imu.io import MAX_COLUMN_PROBLEMS

    names = [f"x{i}" for i in range(20_000)]
    text = ",".join(names) + "\n" + ",".join("1" for _ in names) + "\n"
    err = rejection(text)
    assert len(err.problems) == MAX_COLUMN_PROBLEMS + 1 == 21
    assert [p.column for p in err.problems[:3]] == ["x0", "x1", "x2"]
    last = err.problems[-1]
    assert last.message == (
        "and 19980 more unknown or duplicate columns (the first 20 of 20000 are listed)")
    assert len(str(err)) < 20 * 300 + 200
    # the same in a JSON document's channels
    doc = _json_doc()
    doc["channels"].update({f"c{i}": [] for i in range(50_000)})
    err = rejection(json.dumps(doc), "s.json")
    assert len(err.problems) == 21 and "49980 more unknown or duplicate channel names" in (
        err.problems[-1].message)
    # 20 problems are all listed, with no count
    err = rejection(",".join(names[:20]) + "\n" + ",".join("1" * 20) + "\n")
    assert len(err.problems) == 20 and "more" not in err.problems[-1].message


def test_a_huge_json_channel_name_is_refused_without_echoing_it():
    doc = _json_doc()
    doc["channels"]["z" * 1_000_000] = [1, 2]
    p = rejection(json.dumps(doc), "s.json").problems[0]
    assert p.field == "channels." + "z" * 64
    assert "(1000000 characters) is longer than 64 characters" in p.message
    assert len(p.message) < 200


# --- errors name the place: header cells, JSON structure, metadata, numbers out of range ----


@pytest.mark.parametrize(
    ("header", "column"),
    [(HEADER + ",", 8), (HEADER.replace(",acc_x_m_s2", ",,acc_x_m_s2"), 2),
     (HEADER.replace("t_s,", " \t,"), 1)],
)
def test_an_empty_header_name_is_refused_with_its_header_column_and_row(header, column):
    text = simple_csv().replace(HEADER, header)
    p = rejection(text).problems[0]
    assert p.message.startswith(f"empty column name at header column {column}")
    assert (p.row, p.column, p.field) == (2, None, None)
    text = simple_csv(extra_meta="# a comment\n\n").replace(HEADER, header)
    assert rejection(text).problems[0].row == 5


def _rows_doc(**drop) -> dict:
    doc = _json_doc()
    cols = list(doc["channels"])
    rows = [list(r) for r in zip(*doc["channels"].values(), strict=True)]
    doc2 = {k: doc[k] for k in ("format", "version", "metadata")} | {"columns": cols, "rows": rows}
    return {k: v for k, v in doc2.items() if k not in drop}


@pytest.mark.parametrize("missing", ["rows", "columns"])
def test_json_rows_form_missing_a_part_names_it_without_echoing_the_document(missing):
    err = rejection(json.dumps(_rows_doc(**{missing: True})), "s.json")
    assert len(err.problems) == 1
    p = err.problems[0]
    assert p.field == missing and p.message.startswith(f"missing required field {missing!r}")
    assert len(str(err)) < 200 and "afogait-imu-session" not in str(err)


def test_json_schema_errors_never_echo_a_large_value():
    doc = _json_doc()
    doc["channels"] = [0.5] * 100_000  # not an object
    p = rejection(json.dumps(doc), "s.json").problems[0]
    assert (p.field, p.message) == ("channels", "must be an object, not an array")
    doc = _json_doc()
    doc["metadata"]["side"] = "x" * 10_000
    p = rejection(json.dumps(doc), "s.json").problems[0]
    assert p.field == "metadata.side" and p.message.startswith('must be one of "left", "right"')
    assert len(p.message) < 150
    doc = _rows_doc()
    doc["columns"][3] = 7
    p = rejection(json.dumps(doc), "s.json").problems[0]
    assert (p.field, p.message) == ("columns[3]", "must be a string, not a number")
    doc["columns"][3] = " "
    p = rejection(json.dumps(doc), "s.json").problems[0]
    assert (p.field, p.message) == ("columns[3]", "empty column name")



def test_a_problem_with_an_entry_of_the_columns_array_names_its_index():
    """``columns`` is an array: its problems are at ``columns[i]`` (the duplicate at the second
    of the two entries), a missing column at ``columns`` itself; ``channels`` is an object,
    whose problems are at ``channels.<name>``."""
    def first(doc: dict) -> object:
        return rejection(json.dumps(doc), "s.json").problems[0]

    doc = _rows_doc()
    i = doc["columns"].index("gyr_y_deg_s")
    doc["columns"][i] = "gyr_w_deg_s"
    assert first(doc).field == f"columns[{i}]"
    doc = _rows_doc()
    j = doc["columns"].index("gyr_z_deg_s")
    doc["columns"][j] = "gyr_y_deg_s"
    p = first(doc)
    assert p.field == f"columns[{j}]" and "duplicate column" in p.message
    doc = _rows_doc()
    doc["columns"][i] = "gyr_y_rad_s"
    p = first(doc)
    x = doc["columns"].index("gyr_x_deg_s")
    assert "unit mismatch" in p.message and p.field == f"columns[{x}]"
    doc = _json_doc()
    doc["channels"]["gyr_w_deg_s"] = doc["channels"].pop("gyr_y_deg_s")
    assert first(doc).field in ("channels.gyr_w_deg_s",)


@pytest.mark.parametrize(
    ("meta", "field", "message"),
    [
        ({"start_time": "yesterday"}, "metadata.start_time", "not an ISO 8601 date-time"),
        ({"start_time": "2026-03-01"}, "metadata.start_time", "a date without a time of day"),
        ({"start_time": "1970-01-01T00:00:00Z"}, "metadata.start_time", "not a plausible"),
        ({"acc_range_m_s2": 5000}, "metadata.acc_range_m_s2", "outside [1, 2000]"),
        ({"sample_rate_hz": 50}, "metadata.sample_rate_hz", "% off the declared 50 Hz"),
    ],
)
def test_json_metadata_checks_name_the_field_as_the_schema_does(meta, field, message):
    doc = _json_doc()
    doc["metadata"].update(meta)
    p = rejection(json.dumps(doc), "s.json").problems[0]
    assert (p.field, p.row) == (field, None) and message in p.message


@pytest.mark.parametrize(
    ("meta", "field", "message"),
    [
        ("# placement: wrist", "placement", "not supported"),
        ("# side: middle", "side", "left or right"),
        ("# start_time: yesterday", "start_time", "ISO 8601"),
        ("# acc_range_m_s2: fast", "acc_range_m_s2", "not a number"),
        ("# firmware: " + "A" * 200, "firmware", "200 characters; at most 128"),
    ],
)
def test_csv_metadata_errors_name_the_line_of_the_value(meta, field, message):
    text = simple_csv(extra_meta="# a comment\n\n" + meta)  # the value is on line 4
    p = rejection(text).problems[0]
    assert (p.field, p.row) == (field, 4) and message in p.message


def test_a_declared_rate_off_the_samples_names_its_metadata_line():
    p = rejection(simple_csv().replace("sample_rate_hz: 100", "sample_rate_hz: 50")).problems[0]
    assert (p.field, p.row) == ("sample_rate_hz", 1) and "off the declared 50 Hz" in p.message


def _in_g(text: str) -> str:
    text = text.replace(HEADER, HEADER.replace("_m_s2", "_g"))
    return text.replace(",0.10,0.00,9.81,", ",0.01,0.00,1.00,")


@pytest.mark.parametrize(
    ("what", "make", "column", "message"),
    [
        ("1e308 g", lambda: set_cell(_in_g(simple_csv()), 30, 1, "1e308"), "acc_x_g",
         "number out of range: 1e308 in g overflows when converted to m/s^2"),
        ("-1e307 rad/s", lambda: set_cell(simple_csv().replace("_deg_s", "_rad_s").replace(
            ",0.20,", ",0.0035,"), 30, 4, "-1e307"), "gyr_x_rad_s",
         "number out of range: -1e307 in rad/s overflows when converted to deg/s"),
        ("400 digits", lambda: set_cell(simple_csv(), 30, 5, "9" * 400), "gyr_y_deg_s",
         "number out of range: '" + "9" * 40 + "'... (400 characters) is beyond a double's"),
        ("1e400", lambda: set_cell(simple_csv(), 30, 5, "-1e400"), "gyr_y_deg_s",
         "number out of range: '-1e400' is beyond a double's range"),
        ("a NaN is still a NaN", lambda: set_cell(simple_csv(), 30, 5, "NaN"), "gyr_y_deg_s",
         "NaN or infinite value"),
        ("and infinity", lambda: set_cell(simple_csv(), 30, 5, "-Infinity"), "gyr_y_deg_s",
         "NaN or infinite value"),
    ],
)
def test_a_finite_number_that_overflows_is_out_of_range_not_nan(what, make, column, message):
    import warnings

    text = make()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy overflow warning on the way
        p = rejection(text).problems[0]
    assert (p.row, p.column) == (30, column)
    assert p.message.startswith(message), p.message
    assert_same_outcome(text.encode())


@pytest.mark.parametrize("form", ["channels", "rows"])
def test_a_json_number_beyond_a_double_is_out_of_range_not_nan(form):
    if form == "channels":
        doc, field = _json_doc(), "channels.acc_z_m_s2[7]"
        doc["channels"]["acc_z_m_s2"][7] = 123.25
    else:
        doc, field = _rows_doc(), "rows[7][3]"
        doc["rows"][7][3] = 123.25
    p = rejection(json.dumps(doc).replace("123.25", "1e400"), "s.json").problems[0]
    assert (p.row, p.field) == (7, field) and p.message.startswith("number out of range")
    # a finite sample that overflows in its unit's conversion
    doc = _json_doc()
    doc["channels"] = {k.replace("_m_s2", "_g"): v for k, v in doc["channels"].items()}
    doc["channels"]["acc_z_g"] = [1.0] * 600
    doc["channels"]["acc_x_g"][9] = 1e308
    p = rejection(json.dumps(doc), "s.json").problems[0]
    assert p.row == 9 and p.field == "channels.acc_x_g"
    assert p.message.startswith("number out of range: 1e+308 in g overflows when converted")


# --- timestamps in the wrong unit ------------------------------------------------------------
def _csv_with_times(times: list[float], column: str = "t_s", rate: str | None = None) -> str:
    lines = ([f"# sample_rate_hz: {rate}"] if rate else []) + [HEADER.replace("t_s", column, 1)]
    lines += [f"{t:.6g},0.10,0.00,9.81,0.20,1.0,-0.10" for t in times]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize(("times", "column", "rate", "says", "where"), [
    # a sample counter, undeclared: 1 Hz, outside the plausible rates, the counter named
    ([float(k) for k in range(600)], "t_s", None, "t_s counts samples", (3, "t_s", None)),
    # the same with a declared rate: off the declaration, the counter named
    ([float(k) for k in range(600)], "t_s", "100", "t_s counts samples",
     (1, None, "sample_rate_hz")),
    # milliseconds in a column of seconds, declared 100 Hz: a rate problem, not a 6,000 s
    # session over the duration limit (413)
    ([10.0 * k for k in range(600)], "t_s", "100",
     "the timestamps look like milliseconds (100 Hz then): name the column t_ms",
     (1, None, "sample_rate_hz")),
    # seconds in a column of milliseconds, undeclared: 100 kHz
    ([k / 100 for k in range(600)], "t_ms", None,
     "the timestamps look like seconds (100 Hz then): name the column t_s", (3, "t_ms", None)),
    # an hour of seconds in a column of microseconds: 1 MHz
    ([k / 100 for k in range(360_000)][:600], "t_us", None,
     "the timestamps look like seconds", (3, "t_us", None)),
])
def test_timestamps_in_the_wrong_unit_are_a_422_naming_the_unit(times, column, rate, says, where):
    """A measured rate outside [10, 10000] Hz (or off the declared one) is refused before the
    duration limit, with the unit the timestamps look like; a counter is named as such."""
    e = rejection(_csv_with_times(times, column, rate))
    p = e.problems[0]
    assert says in p.message, p.message
    assert e.status_hint != 413
    assert (p.row, p.column, p.field) == where


def test_a_plausible_rate_without_a_declaration_is_accepted_at_both_ends():
    assert load(_csv_with_times([k / 10 for k in range(600)])).n_samples == 600  # 10 Hz
    assert load(_csv_with_times([k / 2000 for k in range(20_000)])).n_samples == 20_000
    p = rejection(_csv_with_times([k / 9.5 for k in range(600)])).problems[0]
    assert p.message.startswith("measured sampling rate 9.497 Hz") and p.column == "t_s"
    assert p.message.endswith("is outside [10, 10000] Hz")  # slow, not in another unit


def test_a_file_that_is_not_utf8_names_the_line_and_the_byte():
    text = simple_csv().encode()
    at = text.index(b"\n0.1000,") + 1  # the start of the line of t = 0.1 s
    bad = text[:at + 3] + b"\xe9" + text[at + 4:]
    e = rejection(bad)
    p = e.problems[0]
    line = text[:at].count(b"\n") + 1
    assert p.row == line
    assert p.message.startswith(f"not UTF-8 text: byte 0xe9 at byte 4 of the line (byte {at + 3}")


def test_a_comment_line_among_the_data_rows_says_where_comments_go():
    text = replace_line(simple_csv(), 20, "# operator: J. Doe")
    p = rejection(text).problems[0]
    assert p.row == 20 and p.message == (
        "expected 7 values, found 1; a '#' line among the data rows (comments and metadata go "
        "before the header row)")


def test_a_decimal_comma_is_named_as_such():
    text = simple_csv().replace(",", ";").replace("\n0.1000;0.10;", "\n0,1000;0.10;", 1)
    p = rejection(text).problems[0]
    assert p.column == "t_s" and p.message == (
        "not a number: '0,1000'; a decimal comma? numbers take a point (0.5, not 0,5)")


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [("device_serial", "IMU\x00-1", "control character U+0000 at character 4 of the value"),
     ("firmware", "v1\x1b[31m", "control character U+001B at character 3 of the value"),
     ("firmware", "v1\u202e.2", "invisible character U+202E (RIGHT-TO-LEFT OVERRIDE)"),
     ("device_serial", "IMU\u200b-1", "invisible character U+200B (ZERO WIDTH SPACE)"),
     ("device_serial", "IMU\u00a01", "an identifier may not hold zero-width, format or "
                                      "non-ASCII space characters")],
)
def test_a_metadata_value_with_a_control_or_invisible_character_is_refused_by_field(
    key, value, message
):
    """The metadata is stored with the session and shown (a NUL cannot even be stored in a
    PostgreSQL text); the API's rule for text (app.text_rules), the serial an identifier."""
    p = rejection(simple_csv(extra_meta=f"# {key}: {value}")).problems[0]
    assert (p.field, p.row) == (key, 2) and message in p.message
    doc = _json_doc()
    doc["metadata"][key] = value
    p = rejection(json.dumps(doc), "s.json").problems[0]
    assert p.field == f"metadata.{key}" and message in p.message


def test_a_stored_session_is_read_as_it_was_accepted():
    """The metadata text rule is an upload's (2026-12-25): a file the service stored before it
    (a tab or a line separator in its firmware, say) is still read by the worker's analysis
    (STORED_LIMITS) and by the recording-time backfill."""
    from app.analysis.session import prepare_session
    from app.imu.io import STORED_LIMITS

    text = simple_csv(extra_meta="# firmware: afo-logger\t1.3\u2028beta")
    assert "U+0009 at character 11 of the value" in rejection(text).problems[0].message
    assert load(text, limits=STORED_LIMITS).metadata.firmware == "afo-logger\t1.3\u2028beta"
    walk = (ROOT / "docs/examples/walk_canonical.csv").read_bytes().replace(
        b"# firmware: afo-logger 1.3", "# firmware: afo-logger\t1.3\u2028beta".encode())
    assert prepare_session(walk, source_name="s.csv", afo_side="left", stored=True).cycles
    with pytest.raises(InputError) as refused:  # a new upload, or `afogait analyze`: refused
        prepare_session(walk, source_name="s.csv", afo_side="left")
    assert refused.value.problems[0].field == "firmware"


def test_metadata_text_in_any_script_with_its_spaces_is_kept():
    meta = "# firmware: Prüfung 2.1 (βeta) Mehr\u200cdad\u3000x\n# device_serial: IMU-0001-ÄÖ"
    session = load(simple_csv(extra_meta=meta))
    assert session.metadata.firmware == "Prüfung 2.1 (βeta) Mehr\u200cdad\u3000x"
    assert session.metadata.device_serial == "IMU-0001-ÄÖ"
