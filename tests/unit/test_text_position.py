"""Lines end at LF, CRLF or CR, a CRLF counting once; columns count characters from 1."""

from __future__ import annotations

import re

import pytest

from app.text_position import line_and_column

LINE_END = re.compile(r"\r\n|\r|\n")


@pytest.mark.parametrize(
    ("text", "pos", "expected"),
    [
        ("abc", 0, (1, 1)),
        ("abc", 2, (1, 3)),
        ("abc", 3, (1, 4)),  # the end of the text
        ("", 0, (1, 1)),
        ("a\nb", 2, (2, 1)),
        ("a\r\nb", 3, (2, 1)),
        ("a\rb", 2, (2, 1)),
        ("a\nb", 1, (1, 2)),  # a line end is on the line it ends
        ("a\r\nb", 1, (1, 2)),  # the CR of a CRLF
        ("a\r\nb", 2, (1, 3)),  # and its LF: the same line, the next column
        ("a\r\r\nb", 4, (3, 1)),  # CR, then CRLF: two line ends
        ("a\n\rb", 3, (3, 1)),  # LF, then CR: two (LF CR is not one line end)
        ("a\n", 2, (2, 1)),  # past a final line end: the next line
        ("\u00e9t\u00e9\nx\u00fcy", 6, (2, 3)),  # characters, not bytes
    ],
)
def test_line_and_column(text: str, pos: int, expected: tuple[int, int]) -> None:
    assert line_and_column(text, pos) == expected


def test_crlf_cr_and_lf_line_ends_give_the_same_line_and_column() -> None:
    lines = ['{"mrn": "a",', ' "display_name": "b",', '  "x": }']
    for ending in ("\n", "\r\n", "\r"):
        text = ending.join(lines)
        pos = text.index("}")
        assert line_and_column(text, pos) == (3, 8), repr(ending)


def test_every_offset_agrees_with_splitting_the_text_at_its_line_ends() -> None:
    """The line and column of each character are those of the lines the text splits into."""
    text = "ab\r\ncd\n\ref\r\r\ngh\n"
    lines = LINE_END.split(text)
    ends = [m.group() for m in LINE_END.finditer(text)] + [""]
    pos = 0
    for number, (line, ending) in enumerate(zip(lines, ends, strict=True), start=1):
        for column in range(1, len(line) + len(ending) + 1):
            assert line_and_column(text, pos) == (number, column), pos
            pos += 1
    assert pos == len(text)
