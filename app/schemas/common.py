"""Base classes of the API models."""

from __future__ import annotations

from typing import Annotated, Any, Generic, TypeVar

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, Strict, field_validator

from app.text_rules import reject_control_characters, reject_invisible_characters

T = TypeVar("T")

# A clinical number in a request body: a JSON number (integers accepted), finite. Strict, so
# ``true`` is not 1.0 and ``"1e1"`` is not 10 (pydantic's lax mode coerces both); NaN and
# 1e999 (inf) are refused as "Input should be a finite number" before any range check.
Number = Annotated[float, Strict(), Field(allow_inf_nan=False)]


Identifier = Annotated[str, AfterValidator(reject_invisible_characters)]
"""Text that identifies a record (and is compared exactly for duplicates): also no invisible
characters (:func:`reject_invisible_characters`)."""


class InputModel(BaseModel):
    """Request bodies: unknown fields are rejected, strings trimmed, and in every text field
    control characters (NUL, line breaks, ...) and invisible format characters (bidi
    controls, zero-width space, ...) refused."""

    model_config = ConfigDict(extra="forbid", str_strip_whitespace=True)

    @field_validator("*", mode="after")
    @classmethod
    def _visible_text(cls, value: Any) -> Any:
        if isinstance(value, str):
            reject_control_characters(value)
            reject_invisible_characters(value, text=True)
        return value


class ReadModel(BaseModel):
    model_config = ConfigDict(from_attributes=True)


class Page(BaseModel, Generic[T]):
    items: list[T]
    total: int
    limit: int
    offset: int
