"""Base classes of the API models."""

from __future__ import annotations

from typing import Annotated, Generic, TypeVar

from pydantic import BaseModel, ConfigDict, Field, Strict

T = TypeVar("T")

# A clinical number in a request body: a JSON number (integers accepted), finite. Strict, so
# ``true`` is not 1.0 and ``"1e1"`` is not 10 (pydantic's lax mode coerces both); NaN and
# 1e999 (inf) are refused as "Input should be a finite number" before any range check.
Number = Annotated[float, Strict(), Field(allow_inf_nan=False)]


class InputModel(BaseModel):
    """Request bodies: unknown fields are rejected, strings trimmed."""

    model_config = ConfigDict(extra="forbid", str_strip_whitespace=True)


class ReadModel(BaseModel):
    model_config = ConfigDict(from_attributes=True)


class Page(BaseModel, Generic[T]):
    items: list[T]
    total: int
    limit: int
    offset: int
