"""Base classes of the API models."""

from __future__ import annotations

import re
from typing import Annotated, Any, Generic, TypeVar

from pydantic import BaseModel, ConfigDict, Field, Strict, field_validator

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
