"""Base classes of the API models."""

from __future__ import annotations

import re
import unicodedata
from typing import Annotated, Any, Generic, TypeVar

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, Strict, field_validator

T = TypeVar("T")

# A clinical number in a request body: a JSON number (integers accepted), finite. Strict, so
# ``true`` is not 1.0 and ``"1e1"`` is not 10 (pydantic's lax mode coerces both); NaN and
# 1e999 (inf) are refused as "Input should be a finite number" before any range check.
Number = Annotated[float, Strict(), Field(allow_inf_nan=False)]


_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")


def reject_control_characters(value: str) -> str:
    """A text field or query string: no NUL or other control character (C0, DEL, C1)."""
    m = _CONTROL.search(value)
    if m:
        raise ValueError(
            f"contains the control character U+{ord(m.group()):04X} at position {m.start()}"
        )
    return value


def _invisible(ch: str) -> bool:
    """A character an identifier cannot show: a format character (Unicode category Cf: zero
    width space/joiner, byte order mark, bidi controls, soft hyphen), a line or paragraph
    separator, or a space other than U+0020 (no-break, ideographic, ...)."""
    category = unicodedata.category(ch)
    return category in ("Cf", "Zl", "Zp") or (category == "Zs" and ch != " ")


def reject_invisible_characters(value: str) -> str:
    """An identifier (MRN, device serial): none of the characters that look like nothing or
    like a plain space, so "MRN-001\u200b" cannot be stored beside "MRN-001" (the duplicate
    checks compare exactly)."""
    for i, ch in enumerate(value):
        if _invisible(ch):
            name = unicodedata.name(ch, "unnamed")
            raise ValueError(
                f"contains the invisible character U+{ord(ch):04X} ({name}) at position {i}; "
                f"an identifier may not hold zero-width, format or non-ASCII space characters"
            )
    return value


Identifier = Annotated[str, AfterValidator(reject_invisible_characters)]
"""Text that identifies a record (and is compared exactly for duplicates): also no invisible
characters (:func:`reject_invisible_characters`)."""


class InputModel(BaseModel):
    """Request bodies: unknown fields are rejected, strings trimmed, and control characters
    (NUL, line breaks, ...) refused in every text field."""

    model_config = ConfigDict(extra="forbid", str_strip_whitespace=True)

    @field_validator("*", mode="after")
    @classmethod
    def _no_control_characters(cls, value: Any) -> Any:
        return reject_control_characters(value) if isinstance(value, str) else value


class ReadModel(BaseModel):
    model_config = ConfigDict(from_attributes=True)


class Page(BaseModel, Generic[T]):
    items: list[T]
    total: int
    limit: int
    offset: int
