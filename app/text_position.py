"""Where an offset into a text is, as people read it: the line and the column.

One way to count, for every message that names a line and column: the IMU loader's JSON files
(``app.imu.io``, whose CSV rows end at the same line ends) and the API's request bodies
(``app.api.problems``). A line ends at LF, CRLF or CR (a CRLF is one line end, so a body sent
with CRLF line ends is told the same line as one sent with LF; a CR alone ends a line as
editors show it, where Python's ``json`` counts LF only). Pure code: imports nothing of the
service.
"""

from __future__ import annotations


def line_and_column(text: str, pos: int) -> tuple[int, int]:
    """The 1-based line and character column of ``text[pos]`` (``pos`` a 0-based character
    offset; ``len(text)`` is the end of the text). The LF of a CRLF is on the line the pair
    ends, one column after its CR."""
    end = pos - 1 if 0 < pos < len(text) and text[pos - 1 : pos + 1] == "\r\n" else pos
    line = text.count("\n", 0, end) + text.count("\r", 0, end) - text.count("\r\n", 0, end) + 1
    start = max(text.rfind("\n", 0, end), text.rfind("\r", 0, end)) + 1
    return line, pos - start + 1
