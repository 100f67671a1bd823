"""A compiled reader for the commonest CSV body: rows of plain fixed-point decimals.

:func:`parse_fixed_point` takes the data rows of a session file when every cell is
``[+-]digits[.digits]`` with at most 15 digits, every row has the header's width and rows end
in LF or CRLF; for anything else it returns None and the caller goes on as before (pyarrow's
reader, then the general path that names the bad cell). Within those bounds the value is exact:
the digits form an integer ``m < 10**15 < 2**53`` and ``10**k`` (``k <= 15``) is a double
exactly, so ``m / 10**k`` is one correctly rounded IEEE division, the double nearest the
decimal: what Python's ``float`` (and pyarrow) give for the same text, bit for bit (``-0`` is
``-0.0``). One pass over the bytes, no Python object per cell: a 10-minute 100 Hz session (4.7
MB) in 6-9 ms of CPU on this machine against about 35 ms for pyarrow's reader.

:data:`PLAIN_DECIMAL` is the number syntax of the whole file, fast path or not: what a data
cell and a CSV metadata value may hold.
"""

from __future__ import annotations

import re

import numpy as np
from numba import njit

from app.numba_cache import use_versioned_numba_cache

PLAIN_DECIMAL = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
"""A plain decimal number: an optional sign, ASCII digits with an optional point (a digit on
at least one side of it) and an optional exponent (``-1.5``, ``100.``, ``.5``, ``1e2``,
``+2.5E-3``). Python's ``float`` reads more - underscores (``1_00`` is 100), ``nan``/``inf``/
``infinity``, non-ASCII digits (full-width, Arabic-Indic) and Unicode spaces around the
number - none of which a CSV user means as a number."""


def plain_decimal(text: str) -> float | None:
    """``text`` (already trimmed) as a float when it is a :data:`PLAIN_DECIMAL`, else None
    (``1e400`` is infinity: range is the caller's check)."""
    return float(text) if PLAIN_DECIMAL.fullmatch(text) else None


MAX_DIGITS = 15
_POW10 = np.array([10.0**k for k in range(MAX_DIGITS + 1)])


use_versioned_numba_cache()  # before the first @njit: one cache per version of the sources


@njit(cache=True, nogil=True)
def _parse(buf, start, end, delim, out, pow10):  # pragma: no cover (compiled)
    """Rows parsed into ``out`` (``width`` x capacity); the number of rows, -1 (not plain) or
    -2 (more rows than ``out`` holds)."""
    width = out.shape[0]
    capacity = out.shape[1]
    i = start
    row = 0
    col = 0
    while i < end:
        negative = buf[i] == 45  # -
        if negative or buf[i] == 43:  # +
            i += 1
        # one loop for the digits on both sides of the point: one unpredictable exit per cell
        m = 0
        digits = 0
        point = -1  # digits before the point, or -1 (no point)
        while i < end:
            d = np.int64(buf[i]) - 48
            if 0 <= d <= 9:
                m = m * 10 + d
                digits += 1
            elif d == -2 and point < 0:  # the first "."
                point = digits
            else:
                break
            i += 1
        # at least one digit on each side of a point; m < 10**15 (m may have wrapped beyond)
        if digits == 0 or digits > 15 or point == 0 or point == digits:
            return -1
        if col >= width:
            return -1
        if row >= capacity:
            return -2
        value = m / pow10[0 if point < 0 else digits - point]
        out[col, row] = -value if negative else value
        col += 1
        if i == end:
            break
        c = buf[i]
        i += 1
        if c == delim:
            if i == end:
                return -1  # an empty last cell
            continue
        if c == 13:  # CR: only as CRLF
            if i >= end or buf[i] != 10:
                return -1
            i += 1
        elif c != 10:
            return -1
        if col != width:
            return -1
        row += 1
        col = 0
    if col != 0:
        if col != width:
            return -1
        row += 1
    return row


def parse_fixed_point(
    raw: bytes, start: int, end: int, delimiter: str, width: int
) -> list[np.ndarray] | None:
    """``raw[start:end]`` (data rows, no trailing line end) as ``width`` float64 columns, or
    None when a cell is not a plain fixed-point decimal of at most 15 digits, a row has another
    width, or a line ends in a lone CR."""
    if end <= start or width < 1 or len(delimiter) != 1:
        return None
    buf = np.frombuffer(raw, dtype=np.uint8)
    # rows estimated from the first row's length (a pass counting the line ends cost 2 ms of
    # 4.7 MB); when the estimate is short, the lines are counted and the rows read again
    first = raw.find(b"\n", start, end)
    per_row = (first if first >= 0 else end) - start + 1
    capacity = (end - start) // per_row * 5 // 4 + 16
    out = np.empty((width, capacity), dtype=np.float64)
    n = _parse(buf, start, end, ord(delimiter), out, _POW10)
    if n == -2:
        out = np.empty((width, raw.count(b"\n", start, end) + 1), dtype=np.float64)
        n = _parse(buf, start, end, ord(delimiter), out, _POW10)
    if n <= 0:
        return None
    return [out[k, :n] for k in range(width)]


def warm_up() -> None:
    """Compile (or load from numba's cache) the reader now, not on the first upload."""
    parse_fixed_point(b"0.5,-1\r\n2,3", 0, 11, ",", 2)
