"""Reading IMU session files (CSV or JSON) into a validated :class:`ImuSession`.

Formats: docs/session-format.md; JSON Schema: docs/schemas/session.schema.json (a copy ships
as ``app/imu/session.schema.json``). Every failure raises :class:`app.errors.InputError` naming
the file and the row (CSV: the file's line number, 1-based; JSON: the 0-based sample index,
or for a syntax error and a key given twice the line, with the character column), the column
or the field. Size and duration limits carry ``status_hint=413``. Nothing is
returned unless the whole file is valid.
"""

from __future__ import annotations

import csv
import difflib
import itertools
import json
import math
import re
import sys
import unicodedata
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, date, datetime, timedelta
from email.message import Message
from functools import cache
from importlib import resources
from typing import Any, TypedDict

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from app.errors import InputError, Problem
from app.imu.csv_numeric import parse_fixed_point, plain_decimal
from app.imu.session import PLACEMENTS, SIDES, ImuSession, SessionMetadata
from app.text_position import line_and_column
from app.text_rules import reject_control_characters, reject_invisible_characters

G_M_S2 = 9.80665
RAD_TO_DEG = 180.0 / math.pi


@dataclass(frozen=True)
class SessionLimits:
    """Configurable limits of an upload (defaults: 50 MB, 1 h)."""

    max_bytes: int = 50 * 1024 * 1024
    max_duration_s: float = 3600.0
    min_duration_s: float = 3.0
    """Shorter recordings cannot hold 3 gait cycles (the pipeline checks the cycles found)."""
    max_gap_samples: float = 3.0
    """A time step longer than this many nominal sample periods is a gap."""
    rate_tolerance: float = 0.05
    """Allowed relative difference between the declared and the measured sampling rate."""
    min_rate_hz: float = 10.0
    """Slowest measured sampling rate: below it a walking session cannot be analysed (a gait
    cycle of about 1 s would hold a handful of samples), and it is almost always timestamps in
    the wrong unit (a sample counter, or milliseconds in a column of seconds)."""
    max_rate_hz: float = 10000.0
    """Fastest measured sampling rate (the declared rate's upper bound): above it the
    timestamps are seconds in a column of milliseconds or microseconds."""
    metadata_text_rule: bool = True
    """Refuse a control or invisible character in a metadata value (``app.text_rules``), as
    an upload does. False for a file the service already stored: one accepted before the rule
    (2026-12-25) must still be analysed (:data:`STORED_LIMITS`)."""


DEFAULT_LIMITS = SessionLimits()
STORED_LIMITS = SessionLimits(metadata_text_rule=False)
"""The limits a stored session is read again with (the worker's analysis): as it was accepted."""

# ---------------------------------------------------------------------------------------------
# Columns: canonical names, aliases (lower case) and the factor to canonical units.

AXES = ("x", "y", "z")
CANONICAL_COLUMNS: tuple[str, ...] = (
    "t_s",
    *(f"acc_{a}_m_s2" for a in AXES),
    *(f"gyr_{a}_deg_s" for a in AXES),
    *(f"mag_{a}_uT" for a in AXES),
    "yaw_deg",
    "pitch_deg",
    "roll_deg",
    "qw",
    "qx",
    "qy",
    "qz",
)
GROUPS: dict[str, tuple[str, ...]] = {
    "time": ("t_s",),
    "acc": tuple(f"acc_{a}_m_s2" for a in AXES),
    "gyr": tuple(f"gyr_{a}_deg_s" for a in AXES),
    "mag": tuple(f"mag_{a}_uT" for a in AXES),
    "euler": ("yaw_deg", "pitch_deg", "roll_deg"),
    "quat": ("qw", "qx", "qy", "qz"),
}
REQUIRED_GROUPS = ("time", "acc", "gyr")
UNIT_LABEL = {
    1.0: "canonical",
    1e-3: "ms",
    1e-6: "us",
    G_M_S2: "g",
    RAD_TO_DEG: "rad/s",
}


def _alias_table() -> dict[str, tuple[str, float]]:
    table: dict[str, tuple[str, float]] = {}

    def add(names: list[str], canonical: str, scale: float = 1.0) -> None:
        for n in names:
            table[n.lower()] = (canonical, scale)

    add(["t_s", "time_s", "timestamp_s", "time [s]", "time (s)"], "t_s")
    add(["t_ms", "time_ms", "timestamp_ms", "time [ms]", "time (ms)"], "t_s", 1e-3)
    add(["t_us", "time_us", "timestamp_us"], "t_s", 1e-6)
    for a in AXES:
        A = a.upper()
        add(
            [
                f"acc_{a}_m_s2",
                f"acc_{a}",
                f"accel_{a}",
                f"acc{a}",
                f"acc_{a}_mps2",
                f"accelerometer_{a}",
                f"acc {a} (m/s^2)",
                f"acc_{A}",
                f"Acc{A}",
            ],
            f"acc_{a}_m_s2",
        )
        add([f"acc_{a}_g", f"accel_{a}_g"], f"acc_{a}_m_s2", G_M_S2)
        add(
            [
                f"gyr_{a}_deg_s",
                f"gyr_{a}",
                f"gyro_{a}",
                f"gyr{a}",
                f"gyro{a}",
                f"gyr_{a}_dps",
                f"gyro_{a}_dps",
                f"gyroscope_{a}",
                f"gyr {a} (dps)",
            ],
            f"gyr_{a}_deg_s",
        )
        add(
            [f"gyr_{a}_rad_s", f"gyro_{a}_rad_s", f"gyr_{a}_rps", f"gyro_{a}_rps"],
            f"gyr_{a}_deg_s",
            RAD_TO_DEG,
        )
        add(
            [f"mag_{a}_ut", f"mag_{a}", f"mag{a}", f"magnetometer_{a}", f"mag {a} (ut)"],
            f"mag_{a}_uT",
        )
    add(
        ["yaw_deg", "yaw", "heading_deg", "heading", "euler_heading", "eul_heading", "euler_x"],
        "yaw_deg",
    )
    add(["pitch_deg", "pitch", "euler_pitch", "eul_pitch", "euler_z"], "pitch_deg")
    add(["roll_deg", "roll", "euler_roll", "eul_roll", "euler_y"], "roll_deg")
    for c in "wxyz":
        add([f"q{c}", f"quat_{c}", f"quaternion_{c}", f"qua_{c}"], f"q{c}")
    return table


ALIASES: dict[str, tuple[str, float]] = _alias_table()
REFUSED = {
    "lia_": "linear acceleration (gravity removed) is not accepted; export the raw accelerometer",
    "grv_": "the gravity vector is not accepted; export the raw accelerometer",
}

METADATA_KEYS = (
    "device_serial",
    "sample_rate_hz",
    "placement",
    "side",
    "firmware",
    "start_time",
    "acc_range_m_s2",
    "gyr_range_deg_s",
)
# Physical ranges (canonical units): a sample beyond these is no sensor's reading (a corrupted
# cell, or a unit the header does not say) and is refused naming its row and column. Generous:
# MEMS IMUs reach +/-16 g (157 m/s^2) and +/-4000 deg/s; impact accelerometers 200 g. The
# declared full-scale ranges (metadata) are bounded by the same values. docs/session-format.md.
PHYSICAL_LIMITS: dict[str, float] = {
    "acc": 2000.0,  # m/s^2, about 200 g
    "gyr": 20000.0,  # deg/s
    "mag": 10000.0,  # uT (the Earth's field is 25-65 uT)
    "euler": 360.0,  # deg
}
MAX_TIMESTAMP_S = 1e16
"""Largest timestamp magnitude (s, after unit conversion); beyond it no clock's time: a
corrupted cell (``1e308``), refused naming its row before the order of the timestamps is
checked (a lone huge timestamp was reported as the next row's "timestamp goes backwards").
Generous: Unix time is about 1.8e9 s, and microseconds of Unix time written in a column of
seconds (about 1.8e15) still reach the rate check, which names their unit."""
# Saturation: a run of >= 3 samples stuck at a channel's extreme, beyond these magnitudes.
SATURATION_RUN = 3
SATURATION_FLOOR = {"acc": 15.0, "gyr": 200.0, "mag": 500.0}


@dataclass(frozen=True)
class _Table:
    """Parsed columns before validation: canonical name -> (values, source column name)."""

    columns: dict[str, np.ndarray]
    source_columns: dict[str, str]
    scales: dict[str, float]
    row_of: Any  # callable: sample index -> reported row number
    metadata: dict[str, Any]
    metadata_place: Any  # callable: metadata key -> its location (InputError keywords)
    cell: Any
    """callable: (canonical column, sample index) -> the value as the file writes it (CSV: the
    cell's text), or None when only its parsed number is known (a JSON number that does not
    fit a double). Called on the error path only."""


# ---------------------------------------------------------------------------------------------
# Entry point


def load_session(
    raw: bytes,
    *,
    source_name: str,
    content_type: str | None = None,
    limits: SessionLimits | None = None,
) -> ImuSession:
    """Parse and validate one session file (CSV or JSON) into an :class:`ImuSession`."""
    limits = limits or DEFAULT_LIMITS
    if len(raw) > limits.max_bytes:
        raise InputError(
            f"file is {len(raw) / 1e6:.1f} MB, over the limit of {limits.max_bytes / 1e6:.1f} MB",
            source=source_name,
            status_hint=413,
        )
    if not raw or raw.isspace():  # = not raw.strip(), without copying the body
        raise InputError("file is empty", source=source_name)
    charset = declared_charset(content_type)
    if _charset_changes_meaning(charset, content_type, raw):
        raise InputError(
            f"the content type declares charset={charset}; sessions are read as UTF-8, and in "
            f"{charset} this file's bytes mean other characters: re-encode the file as UTF-8 (a "
            "spreadsheet's 'CSV UTF-8' export) or declare charset=utf-8",
            source=source_name, field="content_type", status_hint=415,
        )
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        before = raw[: exc.start]
        row = before.count(b"\n") + 1
        column = exc.start - (before.rfind(b"\n") + 1) + 1
        raise InputError(
            f"not UTF-8 text: byte 0x{raw[exc.start]:02x} at byte {column} of the line (byte "
            f"{exc.start} of the file); expected a CSV or JSON session in UTF-8 (a "
            "spreadsheet's 'CSV UTF-8' export)",
            source=source_name, row=row,
        ) from None
    kind = _detect_kind(text, source_name, content_type)
    if kind == "json":
        table = _parse_json(text, source_name)
    else:
        table = _parse_csv(text, source_name, raw=raw)
    return _validate(table, source_name, limits)


UTF8_CHARSETS = frozenset({"utf-8", "utf8", "csutf8", "unicode-1-1-utf-8", "us-ascii",
                           "ascii", "csascii"})
"""Declared charsets a session is read under as it is (UTF-8 and its aliases, and its ASCII
subset)."""
WIDE_CHARSETS = ("utf-16", "utf-32", "ucs-2", "ucs-4", "csunicode", "iso-10646-ucs")
"""Charsets (by prefix) whose text of ASCII characters is not ASCII bytes (zero bytes between
them), refused whatever the bytes: read as UTF-8 they would give control characters."""


def declared_charset(content_type: str | None) -> str | None:
    """The ``charset`` parameter of a Content-Type (RFC 2045 parameter syntax, quoting
    included), lower-cased and stripped, or None (the upload route passes it on with the media
    type, :func:`load_session` checks it)."""
    if not content_type or ";" not in content_type:
        return None
    message = Message()
    message["Content-Type"] = content_type
    value = message.get_param("charset")
    if isinstance(value, tuple):  # an RFC 2231 form
        value = value[2]
    text = str(value).strip().strip("'\"").strip().lower() if value is not None else ""
    return text or None


def _charset_changes_meaning(charset: str | None, content_type: str | None, raw: bytes) -> bool:
    """Whether a declared charset would read ``raw`` otherwise than UTF-8 does (the session is
    read as UTF-8 whatever the label): never for JSON, whose media type has no charset
    parameter (RFC 8259: it "has no effect on compliant recipients"); always for the wide
    charsets (:data:`WIDE_CHARSETS`); for any other charset unless the bytes are plain ASCII,
    which read the same in every ASCII-compatible one."""
    if charset is None or charset in UTF8_CHARSETS or _is_json(_media_type(content_type)):
        return False
    return charset.startswith(WIDE_CHARSETS) or not raw.isascii()


def _media_type(content_type: str | None) -> str:
    """A Content-Type's media type, lower-cased, without its parameters ('' for none)."""
    return (content_type or "").split(";")[0].strip().lower()


def _is_json(media: str) -> bool:
    """Whether a media type (:func:`_media_type`) declares JSON."""
    return media in ("application/json", "text/json") or media.endswith("+json")


def _detect_kind(text: str, source_name: str, content_type: str | None) -> str:
    ct = _media_type(content_type)
    looks_json = text.lstrip().startswith("{")
    if _is_json(ct):
        kind = "json"
    elif ct in ("text/csv", "application/csv", "text/plain"):
        kind = "csv"
    elif ct in ("", "application/octet-stream"):
        name = source_name.lower()
        kind = "json" if name.endswith(".json") or looks_json else "csv"
    else:
        raise InputError(
            f"unsupported content type {content_type!r}; use text/csv or application/json",
            source=source_name,
            field="content_type",
        )
    if kind == "csv" and looks_json:
        raise InputError(
            "content looks like JSON but was declared CSV", source=source_name, field="content_type"
        )
    return kind


# ---------------------------------------------------------------------------------------------
# Header resolution (shared by CSV and JSON)


class _Place(TypedDict, total=False):
    column: str
    field: str


def _place(where: str, name: str, index: int | None = None) -> _Place:
    """Where a header problem is: the CSV ``column``; in JSON the ``field`` ``channels.<name>``
    (an object's key), or ``columns[<index>]`` (an array's entry; ``columns`` itself for a
    column that is missing)."""
    if where == "column":
        return {"column": name}
    if where == "columns":
        return {"field": "columns" if index is None else f"columns[{index}]"}
    return {"field": f"{where}.{name}"}


MAX_COLUMN_PROBLEMS = 20
"""Unknown or duplicate columns listed one by one; past these the rest are counted in one
last problem, so an error answer stays the size of a few of them (a header of 20,000 unknown
names was an 11 MB answer to a 250 kB upload)."""


def resolve_columns(
    names: list[str], source_name: str, *, where: str = "column"
) -> tuple[list[str], dict[str, float]]:
    """Map header names to canonical columns; reject unknown, duplicate and partial groups
    (the first :data:`MAX_COLUMN_PROBLEMS` listed, the rest counted)."""
    problems: list[InputError] = []
    canonical: list[str] = []
    scales: dict[str, float] = {}
    seen: dict[str, str] = {}
    for i, name in enumerate(names):
        if len(name) > MAX_COLUMN_NAME:  # a CSV header was checked already; a JSON key here
            what = "channel" if where == "channels" else "column"
            raise InputError(
                f"{what} name {_shown(name)} is longer than {MAX_COLUMN_NAME} characters",
                source=source_name,
                **_place(where, name[:MAX_COLUMN_NAME], i),
            )
        key = name.strip().lower()
        if not key:  # a CSV header's empty cell is refused with its row before this
            what = "channel" if where == "channels" else "column"
            at = f"{where}[{i}]" if where == "columns" else where
            problems.append(InputError(f"empty {what} name", source=source_name, field=at))
            canonical.append("")
            continue
        hit = ALIASES.get(key)
        loc = _place(where, name, i)
        if hit is None:
            reason = next((msg for p, msg in REFUSED.items() if key.startswith(p)), None)
            message = reason or (
                "unknown column; accepted: "
                + ", ".join(CANONICAL_COLUMNS)
                + " (and the aliases in docs/session-format.md)"
            )
            problems.append(InputError(message, source=source_name, **loc))
            canonical.append("")
            continue
        canon, scale = hit
        if canon in seen:
            problems.append(
                InputError(
                    f"duplicate column: {seen[canon]!r} and {name!r} both give {canon}",
                    source=source_name,
                    **loc,
                )
            )
        seen[canon] = name
        canonical.append(canon)
        scales[canon] = scale
    if problems:
        listed = [p for e in problems[:MAX_COLUMN_PROBLEMS] for p in e.problems]
        if len(problems) > MAX_COLUMN_PROBLEMS:
            more = len(problems) - MAX_COLUMN_PROBLEMS
            what = {"column": "columns", "channels": "channel names"}.get(where, "column names")
            listed.append(
                InputError(
                    f"and {more} more unknown or duplicate {what} (the first "
                    f"{MAX_COLUMN_PROBLEMS} of {len(problems)} are listed)",
                    source=source_name,
                ).problems[0]
            )
        raise InputError(problems=listed)
    present = set(canonical)
    for group, members in GROUPS.items():
        have = [m for m in members if m in present]
        if group in REQUIRED_GROUPS or have:
            missing = [m for m in members if m not in present]
            if missing:
                raise InputError(
                    f"missing column {missing[0]}"
                    + ("" if group in REQUIRED_GROUPS else f" (the {group} group is incomplete)"),
                    source=source_name,
                    **_place(where, missing[0]),
                )
            units = {scales[m] for m in members}
            if len(units) > 1:
                labels = ", ".join(
                    f"{seen[m]} ({UNIT_LABEL.get(scales[m], scales[m])})" for m in members
                )
                raise InputError(
                    f"unit mismatch within the {group} channels: {labels}",
                    source=source_name,
                    **_place(where, seen[members[0]], names.index(seen[members[0]])),
                )
    return canonical, scales


# ---------------------------------------------------------------------------------------------
# CSV

MAX_COLUMN_NAME = 64
"""Longest header cell; every accepted name (docs/session-format.md) is far shorter."""

_META_LINE = re.compile(r"#[ \t]*([A-Za-z_][A-Za-z0-9_]*)[ \t]*[:=](.*)")
"""``# key: value`` or ``# key = value`` (the value is trimmed of spaces and tabs after the
match: a lazy ``(.*?)[ \t]*$`` took quadratic time on a value of many spaces)."""
_META_LIKE = re.compile(r"#[ \t]*([A-Za-z_][A-Za-z0-9_ \t-]{0,63})[:=]")
"""A ``#`` line shaped like a metadata line whose key may also hold spaces and hyphens
(``# Sample rate: 100 Hz``); its key is compared with :data:`METADATA_KEYS`."""
META_KEY_SIMILARITY = 0.8
"""``difflib`` ratio from which a ``# key: value`` line's unknown key is taken for a mistyped
metadata key and refused (docs/session-format.md lists what is and is not)."""


_LONGEST_CLOSE_KEY = int(max(map(len, METADATA_KEYS)) * (2 - META_KEY_SIMILARITY)
                         / META_KEY_SIMILARITY)
"""The longest key difflib can find close to a metadata key: its ratio 2M / (a + b) is at most
2 min(a, b) / (a + b), under META_KEY_SIMILARITY once a > b (2 - s) / s (1.5 b at 0.8); a
free-text comment such as '# Observation of the clinician: walked well' is not compared."""


def _mistyped_metadata_key(line: str) -> tuple[str, str] | None:
    """(key as written, the metadata key it resembles) when ``line`` (a ``#`` line trimmed of
    spaces and tabs) looks like a metadata line whose key is not one of :data:`METADATA_KEYS`
    but close to one; None for a free-text comment."""
    m = _META_LIKE.match(line)
    if m is None:
        return None
    written = m.group(1).strip(_BLANKS)
    key = re.sub(r"[ \t-]+", "_", written.lower())
    if len(key) > _LONGEST_CLOSE_KEY:  # no metadata key can reach the similarity: skip difflib
        return None
    close = difflib.get_close_matches(key, METADATA_KEYS, n=1, cutoff=META_KEY_SIMILARITY)
    return (written, close[0]) if close else None


# A line ends at LF, CRLF or CR only, as in pyarrow's reader (the fast path) and RFC 4180 -
# not also at VT, FF, FS, GS, RS, NEL, U+2028 or U+2029 like str.splitlines - so a row is the
# file's line number as any editor counts it (docs/session-format.md).
_LINE = re.compile(r"([^\r\n]*)(\r\n|\r|\n|$)")
_LINE_END = re.compile(r"\r\n|\r|\n")
_BLANKS = " \t"
"""What a blank line (or the space around a cell or a metadata value) may hold."""
_ASCII_CONTROL = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f]")
"""ASCII control characters other than tab and the line ends."""
_INVISIBLE = frozenset({"Cc", "Cf", "Zl", "Zp", "Zs"})
"""Unicode categories of the characters a header cell or data row may not hold (beyond ASCII):
controls (C1, NEL), format characters (U+200B, U+FEFF, bidi marks), line and paragraph
separators and non-ASCII spaces (U+00A0, U+3000): numpy would strip or skip them silently."""
_CONTROL_NAMES = {
    0x00: "NUL",
    0x0B: "VERTICAL TAB",
    0x0C: "FORM FEED",
    0x1A: "SUBSTITUTE",
    0x1B: "ESCAPE",
    0x1C: "FILE SEPARATOR",
    0x1D: "GROUP SEPARATOR",
    0x1E: "RECORD SEPARATOR",
    0x1F: "UNIT SEPARATOR",
    0x7F: "DELETE",
    0x85: "NEXT LINE",
}


def _first_invisible(text: str) -> int | None:
    """Index of the first control, format, separator or non-ASCII space character in ``text``
    (tab and the ASCII space are allowed), or None."""
    m = _ASCII_CONTROL.search(text)
    end = m.start() if m else len(text)
    if not text.isascii():
        for k in range(end):
            ch = text[k]
            if ch > "\x7f" and unicodedata.category(ch) in _INVISIBLE:
                return k
    return m.start() if m else None


def _describe_char(ch: str) -> str:
    """``control character U+000C (FORM FEED)``, ``invisible character U+200B (ZERO WIDTH
    SPACE)``."""
    kind = "control character" if unicodedata.category(ch) == "Cc" else "invisible character"
    name = _CONTROL_NAMES.get(ord(ch)) or unicodedata.name(ch, "")
    return f"{kind} U+{ord(ch):04X}" + (f" ({name})" if name else "")


def _preamble(text: str) -> tuple[list[str], int]:
    """The lines up to and including the header row (the first line that is neither blank nor
    a ``#`` comment), and the offset in ``text`` where the line after it starts; all lines and
    ``len(text)`` when there is no header."""
    lines: list[str] = []
    pos = 0
    while pos < len(text):
        m = _LINE.match(text, pos)
        assert m is not None
        lines.append(m.group(1))
        pos = m.end()
        stripped = m.group(1).strip(_BLANKS)
        if stripped and not stripped.startswith("#"):
            break
    return lines, pos


def _parse_csv(text: str, source_name: str, raw: bytes | None = None) -> _Table:
    head, body_at = _preamble(text)
    metadata: dict[str, Any] = {}
    metadata_rows: dict[str, int] = {}
    header_index = None
    for i, line in enumerate(head):
        stripped = line.strip(_BLANKS)
        if not stripped:
            continue
        if stripped.startswith("#"):
            m = _META_LINE.match(stripped)
            if m and m.group(1).lower() in METADATA_KEYS:
                key = m.group(1).lower()
                if key in metadata:
                    raise InputError(
                        f"metadata {key!r} given twice", source=source_name, row=i + 1, field=key
                    )
                metadata[key] = m.group(2).strip(_BLANKS)
                metadata_rows[key] = i + 1
                continue
            mistyped = _mistyped_metadata_key(stripped)
            if mistyped is not None:
                written, meant = mistyped
                raise InputError(
                    f"unknown metadata key {written!r} at row {i + 1} (did you mean {meant!r}?)",
                    source=source_name,
                    row=i + 1,
                    field=written,
                )
            continue  # a free-text comment
        header_index = i
        break
    if header_index is None:
        raise InputError("no header row found", source=source_name)
    header_line = head[header_index]
    delimiter = max((",", ";", "\t"), key=header_line.count)
    try:
        header = next(csv.reader([header_line], delimiter=delimiter))
    except csv.Error as exc:  # e.g. a cell over csv's field size limit (128 KiB)
        raise InputError(
            f"the header row could not be read ({exc}); column names are at most "
            f"{MAX_COLUMN_NAME} characters", source=source_name, row=header_index + 1,
        ) from None
    for j, name in enumerate(header):
        if len(name) > MAX_COLUMN_NAME:
            raise InputError(
                f"column name {_shown(name)} is longer than {MAX_COLUMN_NAME} characters",
                source=source_name, row=header_index + 1, column=name[:MAX_COLUMN_NAME],
            )
        at = _first_invisible(name)
        if at is not None:
            raise InputError(
                f"column name {_shown(name)} at header column {j + 1} holds "
                f"{'an' if unicodedata.category(name[at]) != 'Cc' else 'a'} "
                f"{_describe_char(name[at])}",
                source=source_name, row=header_index + 1, column=name,
            )
        if not name.strip(_BLANKS):  # e.g. a delimiter ending the header line
            raise InputError(
                f"empty column name at header column {j + 1}"
                + (" (the header line ends in a delimiter)" if j == len(header) - 1 else ""),
                source=source_name, row=header_index + 1,
            )
    canonical, scales = resolve_columns(header, source_name)
    first_row = header_index + 2  # 1-based line number of the first data row

    values = None
    if raw is not None and text.isascii():
        # ASCII: character offsets are byte offsets (after a UTF-8 BOM, which decoding dropped)
        bom = len(raw) - len(text)
        values = _fast_numeric_block(raw, bom + body_at, delimiter, len(header))
    if values is None:
        data = _general_numeric_block(text[body_at:], header, delimiter, first_row, source_name)
        values = [data[:, k] for k in range(data.shape[1])]
    # x * 1.0 == x bit for bit, so canonical columns are used as they are (no copy)
    columns = {c: _converted(v, scales[c]) for v, c in zip(values, canonical, strict=True)}

    def cell(canon: str, k: int) -> str | None:
        pos = body_at  # data row k is line k after the header (no blank line comes before it)
        for _ in range(k):
            m = _LINE.match(text, pos)
            assert m is not None
            pos = m.end()
        m = _LINE.match(text, pos)
        assert m is not None
        cells = m.group(1).split(delimiter)
        j = canonical.index(canon)
        return cells[j] if j < len(cells) else None

    return _Table(
        columns=columns,
        source_columns=dict(zip(canonical, header, strict=True)),
        scales=scales,
        row_of=lambda k: first_row + int(k),
        metadata=metadata,
        metadata_place=lambda key: (
            {"field": key, "row": metadata_rows[key]} if key in metadata_rows else {"field": key}
        ),
        cell=cell,
    )


def _converted(values: np.ndarray, scale: float) -> np.ndarray:
    """``values`` in canonical units; one that overflows (1e308 g) becomes infinite and is
    named by :func:`_validate` as out of range."""
    if scale == 1.0:
        return values
    with np.errstate(over="ignore"):
        return values * scale


_FAST_BYTES = b"0123456789.+-\r\n"


def _fast_numeric_block(
    raw: bytes, start: int, delimiter: str, width: int
) -> list[np.ndarray] | None:
    """The data rows (``raw`` from byte ``start`` on) as ``width`` float64 columns, parsed
    in one vectorised pass by ``pyarrow.csv`` when every byte of them is a digit, a point, a
    sign, the delimiter or a line end, every row has ``width`` cells and every cell is a number;
    None otherwise, and then the general path (numpy's ``loadtxt`` with the cell-by-cell
    location of the first problem) reads the rows again and names what is wrong. Only strings
    that Python's ``float`` also reads come through here (no quotes, blanks, exponents,
    ``nan``/``inf`` or underscores), and pyarrow rounds them the same way (correctly), so a
    file gives the same numbers either way (tests/unit/imu/test_io.py compares the two paths).
    The body is not copied."""
    end = len(raw)
    while end > start and raw[end - 1] in b"\r\n":  # trailing line ends (blank last lines)
        end -= 1
    if end == start or raw[start] in b"\r\n":  # no rows, or a blank row after the header
        return None
    columns = parse_fixed_point(raw, start, end, delimiter, width)
    if columns is not None:  # only plain fixed-point cells: the same numbers for a third of the CPU
        return columns
    allowed = _FAST_BYTES + delimiter.encode()
    # bytes outside ``allowed`` in the rows = those in the whole file - those before the rows
    outside = len(raw.translate(None, allowed)) - len(raw[:start].translate(None, allowed))
    if outside:
        return None
    names = [f"c{k}" for k in range(width)]
    try:
        table = pacsv.read_csv(
            pa.py_buffer(memoryview(raw)[start:end]),
            read_options=pacsv.ReadOptions(
                column_names=names, use_threads=False, block_size=max(1 << 20, end + 1)
            ),
            parse_options=pacsv.ParseOptions(
                delimiter=delimiter,
                quote_char=False,
                double_quote=False,
                escape_char=False,
                newlines_in_values=False,
                ignore_empty_lines=False,
            ),
            convert_options=pacsv.ConvertOptions(
                column_types={n: pa.float64() for n in names},
                null_values=[],
                true_values=[],
                false_values=[],
                strings_can_be_null=False,
                quoted_strings_can_be_null=False,
                check_utf8=False,
            ),
        )
    except (pa.ArrowInvalid, pa.ArrowTypeError, ValueError):
        return None
    if table.num_columns != width or table.num_rows == 0:
        return None
    columns = []
    for column in table.columns:
        if column.null_count:
            return None
        if column.num_chunks == 1:  # a view of pyarrow's buffer (read-only)
            columns.append(column.chunk(0).to_numpy(zero_copy_only=True))
        else:
            columns.append(column.to_numpy())
    return columns


def _general_numeric_block(
    body_text: str, header: list[str], delimiter: str, first_row: int, source_name: str
) -> np.ndarray:
    """The data rows read line by line (any text the fast path does not take); raises the
    :class:`InputError` naming the first bad row or cell."""
    body = _LINE_END.split(body_text)
    while body and not body[-1].strip(_BLANKS):
        body.pop()
    if not body:
        raise InputError("no data rows after the header", source=source_name, row=first_row)
    # numpy skips or strips FF, VT, the information separators, U+2028, U+00A0, ... around a
    # number: the rows are checked for them first (and once, when there are none)
    invisible = _ASCII_CONTROL.search(body_text) is not None or not body_text.isascii()
    for j, line in enumerate(body):
        if not line.strip(_BLANKS):
            raise InputError("empty row inside the data", source=source_name, row=first_row + j)
        at = _first_invisible(line) if invisible else None
        if at is not None:
            k = line.count(delimiter, 0, at)
            raise InputError(
                f"{_describe_char(line[at])} in a data row (only LF, CRLF or CR end a line, "
                "and a cell holds a plain number)",
                source=source_name,
                row=first_row + j,
                column=header[k] if k < len(header) else None,
            )
    try:
        data = np.loadtxt(
            body, delimiter=delimiter, dtype=float, ndmin=2, comments=None, encoding=None
        )
        if data.shape[1] != len(header):
            raise ValueError("width")
    except ValueError:
        _locate_csv_problem(body, header, delimiter, first_row, source_name)
        raise  # pragma: no cover - _locate_csv_problem always raises
    return data


def _locate_csv_problem(
    body: list[str], header: list[str], delimiter: str, first_row: int, source_name: str
) -> None:
    """Find and raise the first malformed cell (slow path, only after the fast parse failed).

    Cells are split on the delimiter as ``np.loadtxt`` splits them (no quoting, no cell-size
    limit, unlike :mod:`csv`), and a cell is refused where ``loadtxt`` refuses it: not a
    number, or a number Python reads but a plain CSV number is not (quotes, underscores,
    non-ASCII digits such as full-width or Arabic-Indic ones): every cell must be a
    :data:`app.imu.csv_numeric.PLAIN_DECIMAL` (or a NaN or infinity, refused as such later)."""
    for j, line in enumerate(body):
        row = first_row + j
        cells = line.split(delimiter)
        if len(cells) != len(header):
            comment = line.lstrip(_BLANKS).startswith("#")
            raise InputError(
                f"expected {len(header)} values, found {len(cells)}"
                + ("; a '#' line among the data rows (comments and metadata go before the "
                   "header row)" if comment else ""),
                source=source_name, row=row,
            )
        for name, cell in zip(header, cells, strict=True):
            shown = _shown(cell.strip())
            if '"' in cell:
                raise InputError(
                    f"quoted value {shown}; numbers must not be quoted",
                    source=source_name, row=row, column=name,
                )
            if not cell.isascii():
                raise InputError(
                    f"not a plain number: {shown} (only ASCII digits 0-9 are numbers)",
                    source=source_name, row=row, column=name,
                )
            text = cell.strip(_BLANKS)
            if plain_decimal(text) is not None or _non_finite_word(text):
                continue  # NaN and infinity are named later, as such
            try:
                float(text)
            except ValueError:
                comma = re.fullmatch(r"[+-]?[0-9]+,[0-9]+", text) is not None
                raise InputError(
                    f"not a number: {shown}"
                    + ("; a decimal comma? numbers take a point (0.5, not 0,5)" if comma else ""),
                    source=source_name, row=row, column=name,
                ) from None
            raise InputError(  # a number to Python only: 1_00
                f"not a plain number: {shown}", source=source_name, row=row, column=name
            )
    raise InputError("could not parse the data rows", source=source_name)


def _non_finite_word(text: str) -> bool:
    """``nan``, ``inf``, ``-Infinity``...: what ``float`` and numpy read as not finite."""
    return text.lower().lstrip("+-") in ("nan", "inf", "infinity")


def _shown(cell: str, limit: int = 40) -> str:
    """A cell for an error message: repr'd, cut to ``limit`` characters, its length said."""
    if len(cell) <= limit:
        return repr(cell)
    return f"{cell[:limit]!r}... ({len(cell)} characters)"


# ---------------------------------------------------------------------------------------------
# JSON


@cache
def session_schema() -> dict:
    """The published JSON Schema of a JSON session (docs/schemas/session.schema.json)."""
    return json.loads(resources.files("app.imu").joinpath("session.schema.json").read_text())


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not valid JSON")


class _LongInteger(int):
    """An integer literal longer than ``int()`` converts (``sys.get_int_max_str_digits``):
    stands in for it as an integer past a double's range, so :func:`_numeric_array` names it
    and its place like any other overflowing integer; ``str()`` gives the literal."""

    literal: str

    def __new__(cls, literal: str) -> _LongInteger:
        obj = super().__new__(cls, 10**400)
        obj.literal = literal
        return obj

    def __str__(self) -> str:
        return self.literal


def _parse_int(literal: str) -> int:
    limit = sys.get_int_max_str_digits()
    if limit and len(literal.lstrip("-")) > limit:  # int() would refuse it naming internals
        return _LongInteger(literal)
    return int(literal)


MAX_JSON_DEPTH = 16
"""A session document needs 4 levels (rows of numbers in an object); deeper is refused."""


def _json_depth(doc: Any, limit: int) -> int:
    """Nesting depth of a parsed JSON value, without recursion; stops once past ``limit``."""
    deepest = 0
    stack: list[tuple[Any, int]] = [(doc, 1)]
    while stack:
        value, depth = stack.pop()
        if isinstance(value, dict):
            children: Any = value.values()
        elif isinstance(value, list):
            children = value
        else:
            continue
        deepest = max(deepest, depth)
        if deepest > limit:
            return deepest
        stack.extend((c, depth + 1) for c in children if isinstance(c, (dict, list)))
    return deepest


_JSON_STRING_OR_BRACKET = re.compile(r'"(?:[^"\\]+|\\.)*"?|[\[\]{}]', re.DOTALL)
"""A JSON string (to skip the brackets in it) or a bracket."""


def json_nesting_exceeded(text: str, limit: int) -> int | None:
    """The 0-based character offset of the first ``[`` or ``{`` of JSON ``text`` that opens a
    level deeper than ``limit`` (brackets inside strings are not counted), or None. For a
    document the (recursive) decoder could not follow, which says only that it is too deep,
    not where: the text up to that point is valid JSON, scanned without recursion."""
    depth = 0
    for m in _JSON_STRING_OR_BRACKET.finditer(text):
        token = m.group()
        if token in ("[", "{"):
            depth += 1
            if depth > limit:
                return m.start()
        elif token in ("]", "}"):
            depth -= 1
    return None


def _nested_too_deeply(text: str, source_name: str) -> InputError:
    """The error for a document nested deeper than :data:`MAX_JSON_DEPTH`, naming the line and
    column of the bracket that opens the level too many."""
    pos = json_nesting_exceeded(text, MAX_JSON_DEPTH)
    message = f"JSON is nested deeper than {MAX_JSON_DEPTH} levels"
    if pos is None:  # pragma: no cover - the decoder and the scan count the same brackets
        return InputError(message, source=source_name)
    line, col = line_and_column(text, pos)
    return InputError(
        f"{message} at line {line}, column {col}",
        source=source_name,
        row=line,
        column=str(col),
    )


class _Decoder(json.JSONDecoder):
    """The session's JSON decoder: NaN/Infinity refused, integers of any length read, and
    ``repeated`` set when an object gives a key twice (``json`` alone keeps the last one).
    The check costs one ``dict`` per object, and a session has a handful of objects."""

    def __init__(self) -> None:
        super().__init__(
            object_pairs_hook=self._object,
            parse_constant=_reject_constant,
            parse_int=_parse_int,
        )
        self.repeated = False

    def _object(self, pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        obj = dict(pairs)
        if len(obj) != len(pairs):
            self.repeated = True
        return obj


_JSON_SPACE = re.compile(r"[ \t\n\r]*")
"""JSON's whitespace (RFC 8259)."""


def _repeated_key(text: str, decoder: _Decoder, source_name: str) -> InputError:
    """The error naming the first key (in the text's order) that repeats an earlier key of
    its object, by path, line and column. Walks ``text`` (valid JSON) into the values that
    hold a repeat only; each key, and every other value, is read by one call of the (C)
    decoder."""

    def ws(pos: int) -> int:  # past the whitespace at pos
        m = _JSON_SPACE.match(text, pos)
        assert m is not None  # it matches the empty string
        return m.end()

    def skip(pos: int) -> tuple[bool, int]:  # does the value at pos hold a repeat; its end
        decoder.repeated = False
        _, end = decoder.raw_decode(text, pos)
        return decoder.repeated, end

    def walk(pos: int, path: list[str | int]) -> InputError:  # the container at pos
        if len(path) >= MAX_JSON_DEPTH:
            return _nested_too_deeply(text, source_name)
        closing = "}" if text[pos] == "{" else "]"
        seen: dict[str, int] = {}
        pos = ws(pos + 1)
        index = 0
        while text[pos] != closing:
            at: list[str | int] = [*path, index]
            if closing == "}":
                key, after = decoder.raw_decode(text, pos)
                at = [*path, key]
                if key in seen:
                    line, col = line_and_column(text, pos)
                    first, _ = line_and_column(text, seen[key])
                    field = _json_path(
                        [p[:MAX_COLUMN_NAME] if isinstance(p, str) else p for p in at]
                    )
                    return InputError(
                        f"duplicate key {_shown(_json_path(at) or '', 80)} (first at line "
                        f"{first}): the document is ambiguous, a JSON reader keeps only one "
                        "of the two values",
                        source=source_name,
                        row=line,
                        column=str(col),
                        field=field,
                    )
                seen[key] = pos
                pos = ws(ws(after) + 1)  # past the colon
            holds, end = skip(pos)
            if holds:
                return walk(pos, at)
            pos = ws(end)
            pos = ws(pos + 1) if text[pos] == "," else pos
            index += 1
        raise AssertionError("no repeated key where the decoder saw one")  # pragma: no cover

    return walk(ws(0), [])


_JSON_STRING_OR_CONSTANT = re.compile(r'"(?:[^"\\]+|\\.)*"?|(-?Infinity|NaN)', re.DOTALL)
"""A JSON string (to skip a constant's name in it) or a ``NaN``/``Infinity`` literal."""


def _constant_error(text: str, why: str, source_name: str) -> InputError:
    """The error for a ``NaN``/``Infinity``/``-Infinity`` literal (``why``: ``NaN is not valid
    JSON``), naming its line and character column as a syntax error does: the decoder reads in
    order, so the refused literal is the first one outside a string."""
    found = next((m for m in _JSON_STRING_OR_CONSTANT.finditer(text) if m.group(1)), None)
    if found is None:  # pragma: no cover - the decoder refused one
        return InputError(f"invalid JSON: {why}", source=source_name)
    line, col = line_and_column(text, found.start(1))
    return InputError(
        f"invalid JSON: {why} at line {line}, column {col} (numbers in a session must be finite)",
        source=source_name,
        row=line,
        column=str(col),
    )


def _looks_csv(text: str) -> bool:
    """Whether a text that is not JSON starts like a CSV session: its first line that is not a
    ``#`` comment holds at least two comma-, semicolon- or tab-separated names."""
    for line in text.lstrip("\ufeff").splitlines()[:50]:
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        return any(len([c for c in stripped.split(sep) if c.strip()]) >= 2
                   for sep in (",", ";", "\t"))
    return False


def _parse_json(text: str, source_name: str) -> _Table:
    import jsonschema

    decoder = _Decoder()
    try:
        doc = decoder.decode(text)
    except json.JSONDecodeError as exc:
        line, col = line_and_column(text, exc.pos)
        # a CSV file sent as JSON: say so, as the reverse case does (_kind)
        hint = ("; the content looks like CSV (a header line of delimited names), send it "
                "as text/csv" if not text.lstrip("\ufeff \t\r\n").startswith(("{", "["))
                and _looks_csv(text) else "")
        raise InputError(
            f"invalid JSON: {exc.msg} at line {line}, column {col}{hint}",
            source=source_name,
            row=line,
            column=str(col),
        ) from None
    except ValueError as exc:  # NaN / Infinity (_reject_constant)
        raise _constant_error(text, str(exc), source_name) from None
    except RecursionError:  # deeper than the decoder can follow, far past MAX_JSON_DEPTH
        raise _nested_too_deeply(text, source_name) from None
    if decoder.repeated:
        raise _repeated_key(text, decoder, source_name)
    if not isinstance(doc, dict):
        raise InputError("the JSON document must be an object", source=source_name)
    has_channels = "channels" in doc
    has_rows = "columns" in doc or "rows" in doc
    if has_channels and has_rows:
        raise InputError(
            "give the samples either as 'channels' or as 'columns' + 'rows', not both",
            source=source_name,
            field="channels",
        )
    if not has_channels:
        missing = next((k for k in ("columns", "rows") if k not in doc), None)
        if missing is not None or not has_rows:
            field = "channels" if not has_rows else missing
            raise InputError(
                f"missing required field {field!r}: give the samples either as 'channels' or "
                "as 'columns' + 'rows'",
                source=source_name,
                field=field,
            )
    # Structure is checked by the schema with the (large) sample arrays emptied; the numbers
    # themselves are checked with numpy below, which is faster and names the sample index.
    shallow = dict(doc)
    if isinstance(doc.get("channels"), dict):
        shallow["channels"] = {
            k: ([] if isinstance(v, list) else v) for k, v in doc["channels"].items()
        }
    if isinstance(doc.get("rows"), list):
        shallow["rows"] = [[] if isinstance(r, list) else r for r in doc["rows"][:1]]
    if _json_depth(shallow, MAX_JSON_DEPTH) > MAX_JSON_DEPTH:  # before the (recursive) schema
        raise _nested_too_deeply(text, source_name)
    validator = jsonschema.Draft202012Validator(session_schema())
    errors = sorted(validator.iter_errors(shallow), key=lambda e: list(e.absolute_path))
    if errors:
        problems: list[Problem] = []
        for e in errors:
            for message, path in _schema_problems(e):
                problem = Problem(message, field=path, source=source_name)
                if problem not in problems:
                    problems.append(problem)
        raise InputError(problems=problems[:5])
    metadata = dict(doc["metadata"])
    if "channels" in doc:
        names = list(doc["channels"].keys())
        canonical, scales = resolve_columns(names, source_name, where="channels")
        columns: dict[str, np.ndarray] = {}
        length = None
        for name, canon in zip(names, canonical, strict=True):
            values = doc["channels"][name]
            arr = _numeric_array(values, source_name, f"channels.{name}", canonical=[canon])
            if length is None:
                length = arr.shape[0]
            elif arr.shape[0] != length:
                raise InputError(
                    f"has {arr.shape[0]} samples, expected {length} like {names[0]!r}",
                    source=source_name,
                    field=f"channels.{name}",
                )
            columns[canon] = _converted(arr, scales[canon])
        sources = {c: f"channels.{n}" for c, n in zip(canonical, names, strict=True)}
        name_of = dict(zip(canonical, names, strict=True))

        def cell(canon: str, k: int) -> str | None:
            return _json_cell(doc["channels"][name_of[canon]][k])
    else:
        names = list(doc["columns"])
        canonical, scales = resolve_columns(names, source_name, where="columns")
        rows = doc["rows"]
        for k, r in enumerate(rows):
            if not isinstance(r, list) or len(r) != len(names):
                found = (f"found {len(r)}" if isinstance(r, list)
                         else f"found {_json_type(r)}")
                raise InputError(
                    f"expected a list of {len(names)} values (one per column), {found}",
                    source=source_name,
                    row=k,
                    field=f"rows[{k}]",
                )
        data = _numeric_array(rows, source_name, "rows", width=len(names), canonical=canonical)
        columns = {c: _converted(data[:, j], scales[c]) for j, c in enumerate(canonical)}
        sources = {
            c: f"rows[*][{j}] ({n})" for j, (c, n) in enumerate(zip(canonical, names, strict=True))
        }

        def cell(canon: str, k: int) -> str | None:
            return _json_cell(rows[k][canonical.index(canon)])

    return _Table(
        columns=columns,
        source_columns=sources,
        scales=scales,
        row_of=int,
        metadata=metadata,
        metadata_place=lambda key: {"field": f"metadata.{key}"},
        cell=cell,
    )


def _json_cell(value: Any) -> str | None:
    """A JSON sample as written, when a double holds it (``1e400`` is read as infinity)."""
    try:
        number = float(value)
    except OverflowError:  # pragma: no cover - _numeric_array names such integers
        return None
    return repr(value) if math.isfinite(number) else None


_JSON_TYPES = {
    "object": "an object",
    "array": "an array",
    "string": "a string",
    "number": "a number",
    "integer": "an integer",
    "boolean": "true or false",
    "null": "null",
}


def _json_type(value: Any) -> str:
    if isinstance(value, dict):
        return "an object"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, bool):
        return "a boolean"
    if value is None:
        return "null"
    return "a number"


def _json_path(path: Any) -> str | None:
    """``channels.t_s``, ``columns[3]``, ``metadata.side``: the notation of the samples' own
    problems (``rows[7][2]``)."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or None


def _short(value: Any) -> str:
    """A JSON value for a message: a short scalar as JSON, else its type (never a whole
    object or array; the document's repr was echoed)."""
    if isinstance(value, dict | list):
        return _json_type(value)
    text = json.dumps(value)
    return text if len(text) <= 40 else f"{text[:40]}... ({len(text)} characters)"


def _schema_problems(e: Any) -> list[tuple[str, str | None]]:
    """(message, field path) of one JSON Schema error, in this API's words: a missing or
    unknown property by its full path, a wrong value by what it should be, with the value
    itself shown only when short (jsonschema's own messages hold the instance's repr)."""
    path = _json_path(e.absolute_path)
    value = e.instance
    expected = e.validator_value

    def child(name: str) -> str:
        return f"{path}.{name}" if path else name

    if e.validator == "required" and isinstance(value, dict):
        missing = [k for k in expected if k not in value]
        return [(f"missing required field {child(k)!r}", child(k)) for k in missing]
    if e.validator == "additionalProperties" and isinstance(value, dict):
        known = set(e.schema.get("properties", {}))
        extra = [k for k in value if k not in known]
        return [
            (
                f"unknown field {_shown(child(k), 80)}; allowed: {', '.join(sorted(known))}",
                child(k[:MAX_COLUMN_NAME]),
            )
            for k in extra[:5]
        ]
    if e.validator == "type":
        types = [expected] if isinstance(expected, str) else list(expected)
        wanted = " or ".join(_JSON_TYPES.get(t, t) for t in types)
        return [(f"must be {wanted}, not {_json_type(value)}", path)]
    if e.validator == "const":
        return [(f"must be {json.dumps(expected)}, not {_short(value)}", path)]
    if e.validator == "enum":
        allowed = ", ".join(json.dumps(v) for v in expected)
        return [(f"must be one of {allowed}, not {_short(value)}", path)]
    if e.validator == "maxLength":
        return [(f"is {len(value)} characters long; at most {expected}", path)]
    if e.validator == "minItems":
        return [(f"needs at least {expected} item{'s' if expected != 1 else ''}", path)]
    if e.validator in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"):
        op = {"minimum": ">=", "maximum": "<=", "exclusiveMinimum": ">",
              "exclusiveMaximum": "<"}[e.validator]
        return [(f"{_short(value)} is out of range: must be {op} {expected:g}", path)]
    message = e.message  # any other keyword (none in the schema today): cut, not whole
    return [(message if len(message) <= 200 else f"{message[:200]}...", path)]


_JSON_NUMBER_TYPES = frozenset({int, float})


def _numeric_array(
    values: Any, source_name: str, field: str, width: int | None = None,
    canonical: list[str] | None = None,
) -> np.ndarray:
    """Convert a JSON list (or list of rows) to float64; name the first non-number, or the
    first integer too large for a double (JSON allows any number of digits). ``canonical``:
    the canonical column of each value of a row (of the list: its one entry), whose allowed
    range a number out of range is told (:func:`_allowed_range`)."""

    def allowed(j: int | None) -> str:
        return "" if canonical is None else _allowed_range(canonical[j or 0])

    def bad(v: Any) -> bool:
        return isinstance(v, bool) or not isinstance(v, int | float)

    def where(k: int, j: int | None) -> dict[str, Any]:
        at = f"{field}[{k}]" if j is None else f"{field}[{k}][{j}]"
        return {"source": source_name, "row": k, "field": at}

    def cells() -> Any:
        if width is None:
            return ((k, None, v) for k, v in enumerate(values))
        return ((k, j, v) for k, r in enumerate(values) for j, v in enumerate(r))

    # The usual case checked in C: every value is exactly an int or a float (what json.loads
    # makes of numbers; a bool's type is bool). Otherwise the loop finds the first bad one.
    flat = values if width is None else itertools.chain.from_iterable(values)
    if not set(map(type, flat)) <= _JSON_NUMBER_TYPES:
        for k, j, v in cells():
            if bad(v):
                raise InputError(f"not a number: {_short(v)}", **where(k, j))
    try:
        data = np.asarray(values, dtype=float)
    except OverflowError:
        for k, j, v in cells():
            try:
                float(v)
            except OverflowError:
                digits = str(v)
                raise InputError(
                    f"number out of range: {digits[:20]}... ({len(digits)} digits)"
                    + allowed(j),
                    **where(k, j),
                ) from None
        raise  # pragma: no cover - one of the values overflowed
    if not np.isfinite(data).all():  # NaN and Infinity are not JSON: a literal like 1e400
        k = int(np.flatnonzero(~np.isfinite(data.ravel()))[0])
        k, j = (k, None) if width is None else (k // width, k % width)
        raise InputError(
            "number out of range: beyond a double's range (about +/-1.8e308)" + allowed(j),
            **where(k, j),
        )
    return data if width is None else data.reshape(-1, width)


# ---------------------------------------------------------------------------------------------
# Validation shared by both formats


MAX_METADATA_CHARS = 128
"""Longest metadata value (a serial, a firmware name, a date), as the JSON Schema's maxLength;
longer is refused naming the field."""


EARLIEST_START_TIME = datetime(1990, 1, 1, tzinfo=UTC)
"""No session recorded with an IMU on an AFO is older than this."""
MAX_START_TIME_AHEAD = timedelta(days=1)
"""How far past the current time a recording may say it started (a device clock set a
little ahead, a time zone given wrongly); later is refused."""


def check_start_time(
    text: str,
    source_name: str,
    *,
    now: datetime | None = None,
    place: Mapping[str, Any] | None = None,
) -> datetime:
    """The metadata ``start_time`` in UTC, or an :class:`InputError` naming it (``place``: the
    location of the value, default field ``start_time``).

    A date-time without an offset is UTC, as everywhere in the API (the FHIR ``date`` search
    reads such a value as UTC too). Refused: not an ISO 8601 date-time, a date without a time
    of day (``2026-03-01``: no recording time to store), a time that cannot be expressed in UTC
    (e.g. 9999-12-31T23:00:00-05:00) and one that is not a plausible recording time: before
    :data:`EARLIEST_START_TIME` or more than :data:`MAX_START_TIME_AHEAD` after ``now``
    (default the current time)."""
    where = dict(place or {"field": "start_time"})

    def refuse(why: str) -> InputError:
        return InputError(f"start_time {text!r} {why}", source=source_name, **where)

    try:
        date.fromisoformat(text)
    except ValueError:
        pass  # not a date alone
    else:
        raise refuse(
            "is a date without a time of day; give the date-time the recording started, "
            "with its UTC offset (e.g. 2026-03-01T10:00:00+01:00 or 2026-03-01T09:00:00Z)"
        )
    try:
        parsed = datetime.fromisoformat(text)
    except ValueError:
        raise refuse("is not an ISO 8601 date-time") from None
    try:
        utc = (parsed if parsed.tzinfo is not None else parsed.replace(tzinfo=UTC)).astimezone(UTC)
    except OverflowError:
        raise refuse("cannot be expressed in UTC (it falls outside years 1-9999)") from None
    latest = (now or datetime.now(UTC)) + MAX_START_TIME_AHEAD
    if not EARLIEST_START_TIME <= utc <= latest:
        raise refuse(
            f"is not a plausible recording time ({utc.isoformat().replace('+00:00', 'Z')}); "
            f"it must lie between {EARLIEST_START_TIME:%Y-%m-%d} and one day after the current "
            f"time"
        )
    return utc


def _metadata(meta: dict[str, Any], source_name: str, place: Any,
              text_rule: bool = True) -> SessionMetadata:
    """The checked metadata; ``place(key)``: where the file gives ``key`` (CSV: field ``key``
    and the line's row; JSON: field ``metadata.<key>``), named by every problem with it.
    ``text_rule``: refuse control and invisible characters in its values
    (:attr:`SessionLimits.metadata_text_rule`)."""
    for key, value in meta.items():
        text = value if isinstance(value, str) else None
        if text is not None and len(text) > MAX_METADATA_CHARS:
            raise InputError(
                f"metadata value of {len(text)} characters; at most {MAX_METADATA_CHARS}",
                source=source_name,
                **place(key),
            )
        if text is not None and text_rule:
            # stored with the session and shown: the API's rule for text (app.text_rules);
            # the serial is an identifier, so no invisible space either. The position is
            # the character's in the value trimmed of spaces and tabs (1 = its first)
            try:
                reject_control_characters(text, where=_in_the_value)
                reject_invisible_characters(text, text=key != "device_serial",
                                            where=_in_the_value)
            except ValueError as exc:
                raise InputError(f"metadata value {exc}", source=source_name,
                                 **place(key)) from None

    def number(key: str, lo: float, hi: float) -> float | None:
        v = meta.get(key)
        if v is None:
            return None
        # CSV: the text, in the syntax of a data cell; JSON: a number (the schema checked)
        x = plain_decimal(v) if isinstance(v, str) else None
        if x is None and (isinstance(v, bool) or not isinstance(v, int | float)):
            raise InputError(
                f"not a number: {_shown(v) if isinstance(v, str) else _short(v)} (write a "
                "plain decimal such as 100, 99.5 or 1e2)",
                source=source_name,
                **place(key),
            )
        if x is None:
            try:
                x = float(v)
            except OverflowError:  # a JSON integer of hundreds of digits
                x = math.inf
        if not math.isfinite(x):
            raise InputError(
                f"number out of range: beyond a double's range (about +/-1.8e308); must lie "
                f"in [{lo:g}, {hi:g}]",
                source=source_name,
                **place(key),
            )
        if not (lo <= x <= hi):
            raise InputError(
                f"{x:g} is outside [{lo:g}, {hi:g}]", source=source_name, **place(key)
            )
        return x

    rate = number("sample_rate_hz", 1.0, 10000.0)
    number("acc_range_m_s2", 1.0, PHYSICAL_LIMITS["acc"])
    number("gyr_range_deg_s", 10.0, PHYSICAL_LIMITS["gyr"])
    placement = str(meta.get("placement", "afo_calf")).strip(_BLANKS)
    if placement not in PLACEMENTS:
        raise InputError(
            f"placement {placement!r} is not supported; the IMU must be on the AFO calf "
            f"({', '.join(PLACEMENTS)})",
            source=source_name,
            **place("placement"),
        )
    side = meta.get("side")
    if side is not None:
        side = str(side).strip(_BLANKS).lower()
        if side not in SIDES:
            raise InputError(
                f"side must be left or right, not {side!r}", source=source_name, **place("side")
            )
    start = meta.get("start_time")
    start_utc = None if start is None else check_start_time(
        str(start).strip(_BLANKS), source_name, place=place("start_time")
    )
    return SessionMetadata(
        device_serial=None if meta.get("device_serial") is None else str(meta["device_serial"]),
        sample_rate_hz=rate,
        placement=placement,
        side=side,
        firmware=None if meta.get("firmware") is None else str(meta["firmware"]),
        start_time=None if start is None else str(start).strip(_BLANKS),
        start_time_utc=start_utc,
        places={key: dict(place(key)) for key in meta},
    )


_TIME_UNITS = tuple((name, ALIASES[name][1], unit) for name, unit in (
    ("t_s", "seconds"), ("t_ms", "milliseconds"), ("t_us", "microseconds")))
"""The time columns a column can be renamed to: (name, its factor to seconds as the header
table reads it, unit)."""


TYPICAL_IMU_RATES_HZ = (20.0, 2000.0)
"""The rates a wearable IMU records at; a measured rate that is one of these once rescaled to
another time unit names that unit in the message."""


def _within(rate_hz: float, low: float, high: float) -> bool:
    """``low <= rate_hz <= high`` up to the rounding of timestamps written in decimal (steps of
    0.1 s measure 9.999999999999 Hz)."""
    return low * (1 - 1e-9) <= rate_hz <= high * (1 + 1e-9)


def _time_unit_hint(dt_s: np.ndarray, rate_hz: float, column: str, scale: float,
                    declared_hz: float | None, limits: SessionLimits) -> str:
    """Why a measured rate is off, when the timestamps say it: a sample counter (steps of
    exactly 1 as written), or times in another unit than the column's (``scale``: its factor
    to seconds), i.e. the rate rescaled to that unit matches the declared one or, without a
    declared rate, is a typical IMU rate (:data:`TYPICAL_IMU_RATES_HZ`; a 9.5 Hz sensor is
    slow, not in milliseconds)."""
    if np.allclose(dt_s, scale, rtol=1e-9, atol=0.0):
        return (f"; {column} counts samples (steps of exactly 1): give the time in seconds "
                "(t_s), milliseconds (t_ms) or microseconds (t_us)")
    for name, factor, unit in _TIME_UNITS:
        if factor == scale:
            continue
        rescaled = rate_hz * scale / factor  # the rate, were the numbers in this unit
        fits = (abs(rescaled - declared_hz) <= limits.rate_tolerance * declared_hz
                if declared_hz is not None
                else _within(rescaled, *TYPICAL_IMU_RATES_HZ))
        if fits:
            return (f"; the timestamps look like {unit} ({rescaled:.4g} Hz then): name the "
                    f"column {name}")
    return ""


def _in_the_value(i: int) -> str:
    """A refused metadata character's place, as a person counts it: 1 for the first."""
    return f"at character {i + 1} of the value"


def _validate(table: _Table, source_name: str, limits: SessionLimits) -> ImuSession:
    meta = _metadata(table.metadata, source_name, table.metadata_place,
                     limits.metadata_text_rule)
    cols = table.columns
    src = table.source_columns

    def where(canon: str, k: int | None = None) -> dict[str, Any]:
        loc: dict[str, Any] = {"source": source_name}
        if k is not None:
            loc["row"] = table.row_of(k)
        name = src[canon]
        if name.startswith(("channels.", "rows")):
            loc["field"] = name
        else:
            loc["column"] = name
        return loc

    for canon, values in cols.items():
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            k = int(bad[0])
            raise InputError(_not_finite(table, canon, k), **where(canon, k))
    _check_time_range(table, where)  # before the steps: a huge one is not "going backwards"

    t = cols["t_s"]
    n = t.shape[0]
    if n < 2:  # no row to point at when there is none
        raise InputError(f"needs at least 2 samples, found {n}",
                         **where("t_s", 0 if n else None))
    dt = np.diff(t)
    back = np.flatnonzero(dt <= 0)
    if back.size:
        k = int(back[0]) + 1
        without_before = k == 1 or t[k] > t[k - 2]  # order restored without row k - 1
        without_this = k + 1 >= n or t[k + 1] > t[k - 1]  # ... without row k
        if dt[k - 1] < 0 and without_before and not without_this:
            # the row before is the odd one out (one timestamp ahead of its neighbours, a
            # corrupted cell), not this one going backwards
            before = f" and of the one before ({t[k - 2]:.6g} s)" if k >= 2 else ""
            raise InputError(
                f"timestamp out of sequence: {t[k - 1]:.6g} s is ahead of the next one "
                f"({t[k]:.6g} s){before}",
                **where("t_s", k - 1))
        what = "duplicate timestamp" if dt[k - 1] == 0 else "timestamp goes backwards"
        raise InputError(f"{what} ({t[k]:.6g} s after {t[k - 1]:.6g} s)", **where("t_s", k))
    duration = float(t[-1] - t[0])
    measured_dt = float(np.median(dt))
    measured_rate = 1.0 / measured_dt
    # the rate before the duration: timestamps in the wrong unit are a wrong rate (422, with
    # the unit named), not a session over the duration limit (413)
    if meta.sample_rate_hz is not None:
        rel = abs(measured_rate - meta.sample_rate_hz) / meta.sample_rate_hz
        if rel > limits.rate_tolerance:
            raise InputError(
                f"measured sampling rate {measured_rate:.4g} Hz is {100 * rel:.1f} % off the "
                f"declared {meta.sample_rate_hz:g} Hz (tolerance "
                f"{100 * limits.rate_tolerance:g} %)"
                + _time_unit_hint(dt, measured_rate, src["t_s"], table.scales["t_s"],
                                  meta.sample_rate_hz, limits),
                source=source_name,
                **table.metadata_place("sample_rate_hz"),
            )
        nominal_dt = 1.0 / meta.sample_rate_hz
    else:
        nominal_dt = measured_dt
    if not _within(measured_rate, limits.min_rate_hz, limits.max_rate_hz):
        raise InputError(
            f"measured sampling rate {measured_rate:.4g} Hz (the median step of the timestamps, "
            f"{measured_dt:.4g}) is outside [{limits.min_rate_hz:g}, {limits.max_rate_hz:g}] Hz"
            + _time_unit_hint(dt, measured_rate, src["t_s"], table.scales["t_s"], None, limits),
            **where("t_s", 1),
        )
    if duration > limits.max_duration_s:
        raise InputError(
            f"session lasts {duration:.0f} s, over the limit of {limits.max_duration_s:.0f} s",
            source=source_name,
            field="duration",
            status_hint=413,
        )
    gaps = np.flatnonzero(dt > limits.max_gap_samples * nominal_dt)
    if gaps.size:
        k = int(gaps[0]) + 1
        raise InputError(
            f"gap of {dt[k - 1]:.3f} s ({dt[k - 1] / nominal_dt:.1f} sample periods) before this "
            f"sample; at most {limits.max_gap_samples:g} allowed",
            **where("t_s", k),
        )
    if duration < limits.min_duration_s:
        raise InputError(
            f"session lasts {duration:.2f} s, too short for 3 gait cycles "
            f"(at least {limits.min_duration_s:g} s)",
            source=source_name,
            field="duration",
        )

    acc = np.column_stack([cols[c] for c in GROUPS["acc"]])
    gyr = np.column_stack([cols[c] for c in GROUPS["gyr"]])
    mag = np.column_stack([cols[c] for c in GROUPS["mag"]]) if "mag_x_uT" in cols else None
    _check_physical_ranges(table, where)  # first: one absurd sample skews the unit heuristics
    _check_units(acc, gyr, table, where)
    _check_saturation(table, where, meta_ranges=table.metadata)

    euler = quat = None
    if "yaw_deg" in cols:
        euler = np.column_stack([cols[c] for c in GROUPS["euler"]])
    if "qw" in cols:
        quat = np.column_stack([cols[c] for c in GROUPS["quat"]])
        norm = np.linalg.norm(quat, axis=1)
        off = np.flatnonzero(np.abs(norm - 1.0) > 0.05)
        if off.size:
            k = int(off[0])
            raise InputError(f"quaternion norm {norm[k]:.3f} is not 1", **where("qw", k))
        quat = quat / norm[:, None]
    return ImuSession(
        t_s=np.array(t, dtype=float),
        acc_m_s2=acc,
        gyr_deg_s=gyr,
        mag_uT=mag,
        euler_deg=euler,
        quat_wxyz=quat,
        metadata=meta,
        source_name=source_name,
    )


_UNITS = {"time": "s", "acc": "m/s^2", "gyr": "deg/s", "mag": "uT", "euler": "deg", "quat": ""}


def _group_of(canon: str) -> str:
    return next(g for g, members in GROUPS.items() if canon in members)


def _allowed_range(canon: str) -> str:
    """``; must be a finite number in [-2000, 2000] m/s^2``: the range a sample of ``canon``
    must lie in (canonical units), for the message refusing one; '' for a quaternion (its
    norm is checked)."""
    group = _group_of(canon)
    limit = MAX_TIMESTAMP_S if group == "time" else PHYSICAL_LIMITS.get(group)
    if limit is None:
        return ""
    return f"; must be a finite number in [-{limit:g}, {limit:g}] {_UNITS[group]}"


def _check_time_range(table: _Table, where: Any) -> None:
    """The first timestamp beyond :data:`MAX_TIMESTAMP_S`, by row and column (the values are
    finite here)."""
    t = table.columns["t_s"]
    if t.size == 0 or (t.min() >= -MAX_TIMESTAMP_S and t.max() <= MAX_TIMESTAMP_S):
        return
    k = int(np.flatnonzero(np.abs(t) > MAX_TIMESTAMP_S)[0])
    scale = table.scales.get("t_s", 1.0)
    hint = (f" (the column is read in {UNIT_LABEL.get(scale, f'x{scale:g}')} and converted)"
            if scale != 1.0 else "")
    raise InputError(
        f"number out of range: timestamp {float(t[k]):g} s is outside [-{MAX_TIMESTAMP_S:g}, "
        f"{MAX_TIMESTAMP_S:g}] s, beyond any clock's range{hint}",
        **where("t_s", k),
    )


def _not_finite(table: _Table, canon: str, k: int) -> str:
    """Why sample ``k`` of ``canon`` is not finite: a NaN or infinity the file writes, a number
    too large for a double, or one the conversion to canonical units overflows; with the range
    the sample must lie in (:func:`_allowed_range`)."""
    return _why_not_finite(table, canon, k) + _allowed_range(canon)


def _why_not_finite(table: _Table, canon: str, k: int) -> str:
    text = table.cell(canon, k)
    if text is not None:
        try:
            number = float(text)
        except ValueError:  # pragma: no cover - the parsers read every cell as a number
            number = math.nan
        if _non_finite_word(text.strip(_BLANKS)) or math.isnan(number):
            return "NaN or infinite value"
        if not math.isfinite(number):
            return f"number out of range: {_shown(text.strip(_BLANKS))} is beyond a double's " \
                "range (about +/-1.8e308)"
        scale = table.scales.get(canon, 1.0)
        group = _group_of(canon)
        label = UNIT_LABEL.get(scale, f"x{scale:g}")
        return (
            f"number out of range: {text.strip(_BLANKS)} in {label} overflows when converted to "
            f"{_UNITS[group]}, beyond any sensor's range"
        )
    return "number out of range: beyond a double's range (about +/-1.8e308)"


def _check_physical_ranges(table: _Table, where: Any) -> None:
    """The first sample beyond :data:`PHYSICAL_LIMITS`, by row and column (one pass per
    channel; the file's order of rows decides which is named first)."""
    first: tuple[int, str, float, float, str] | None = None
    for group, limit in PHYSICAL_LIMITS.items():
        for canon in GROUPS[group]:
            v = table.columns.get(canon)
            if v is None:
                continue
            over = np.flatnonzero(np.abs(v) > limit)
            if over.size and (first is None or int(over[0]) < first[0]):
                first = (int(over[0]), canon, float(v[over[0]]), limit, group)
    if first is None:
        return
    k, canon, value, limit, group = first
    unit = _UNITS[group]
    scale = table.scales.get(canon, 1.0)
    if scale != 1.0:
        label = UNIT_LABEL.get(scale, f"x{scale:g}")
        hint = f" (the column is read in {label} and converted; is that its unit?)"
    else:
        hint = " (radians given?)" if group == "euler" else ""
    raise InputError(
        f"{value:g} {unit} is outside [-{limit:g}, {limit:g}] {unit}, beyond any sensor's "
        f"range{hint}",
        **where(canon, k),
    )


def _check_saturation(table: _Table, where: Any, meta_ranges: dict[str, Any]) -> None:
    ranges = {
        "acc": float(meta_ranges["acc_range_m_s2"]) if "acc_range_m_s2" in meta_ranges else None,
        "gyr": float(meta_ranges["gyr_range_deg_s"]) if "gyr_range_deg_s" in meta_ranges else None,
        "mag": None,
    }
    for group in ("acc", "gyr", "mag"):
        for canon in GROUPS[group]:
            if canon not in table.columns:
                continue
            v = table.columns[canon]
            limit = ranges[group]
            if limit is not None:
                over = np.flatnonzero(np.abs(v) >= limit)
                if over.size:
                    k = int(over[0])
                    raise InputError(
                        f"saturated: {v[k]:g} reaches the declared range +/-{limit:g}",
                        **where(canon, k),
                    )
            for extreme in (float(v.max()), float(v.min())):
                if abs(extreme) < SATURATION_FLOOR[group]:
                    continue
                at = (v == extreme).astype(np.int8)
                if at.sum() < SATURATION_RUN:
                    continue
                run = np.convolve(at, np.ones(SATURATION_RUN, dtype=np.int8), mode="valid")
                hit = np.flatnonzero(run == SATURATION_RUN)
                if hit.size:
                    k = int(hit[0])
                    raise InputError(
                        f"saturated: {SATURATION_RUN} or more consecutive samples stuck at "
                        f"{extreme:g}",
                        **where(canon, k),
                    )


def percentile_99_below(values: np.ndarray, limit: float) -> bool:
    """``np.percentile(values, 99) < limit`` (finite values, ``limit > 0``), without the
    partition when more than 1 % of the values clearly reach the limit (moving gyroscopes).

    Exact: numpy interpolates between the order statistics ``a <= b`` at ``lo =
    floor(0.99 (n - 1))`` and ``lo + 1``, as ``a + (b - a) t`` or ``b - (b - a)(1 - t)``; each
    is at least ``a (1 - 2**-52)`` in floating point, so ``a >= limit (1 + 1e-9)`` puts the
    percentile at or above ``limit``. ``a`` is that large when at most ``lo - 1`` values
    (one less, for the rounding of the index) are below it."""
    n = values.size
    lo = int(0.99 * (n - 1)) - 1
    if lo >= 0 and np.count_nonzero(values < limit * (1 + 1e-9)) <= lo:
        return False
    return float(np.percentile(values, 99)) < limit


def _check_units(acc: np.ndarray, gyr: np.ndarray, table: _Table, where: Any) -> None:
    x, y, z = (table.columns[c] for c in GROUPS["acc"])  # the columns of ``acc``
    with np.errstate(over="ignore", invalid="ignore"):
        # = np.linalg.norm(acc, axis=1) bit for bit (it sums the squares in this order), on the
        # contiguous columns without its temporaries: a third of its CPU
        norm = np.sqrt(x * x + y * y + z * z)
        spread = float(np.std(norm))
    median = float(np.median(norm))
    if not 6.0 <= median <= 14.0:
        hint = (
            "; the values look like g: name the columns acc_*_g or convert to m/s^2"
            if 0.6 <= median <= 1.4
            else ""
        )
        raise InputError(
            f"unit mismatch: median accelerometer magnitude {median:.3g} m/s^2 is not near "
            f"gravity (9.81){hint}",
            **where("acc_x_m_s2"),
        )
    gyr_abs = np.abs(gyr)
    if table.scales.get("gyr_x_deg_s") == RAD_TO_DEG:
        peak = float(gyr_abs.max())
        if peak > 2500.0:
            raise InputError(
                f"unit mismatch: gyroscope declared in rad/s reaches {peak / RAD_TO_DEG:.0f} rad/s "
                "(over 2500 deg/s); the values look like deg/s",
                **where("gyr_x_deg_s"),
            )
    elif spread > 1.0 and percentile_99_below(gyr_abs, 8.0):
        raise InputError(
            "unit mismatch: the accelerometer shows movement but the gyroscope stays under "
            "8 deg/s; the values look like rad/s (name the columns gyr_*_rad_s)",
            **where("gyr_x_deg_s"),
        )
