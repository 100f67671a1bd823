"""One error type for bad input, carrying where the problem is.

Raised by the science and ingestion layers (pure code); the CLI prints it, the API maps it to
an RFC 9457 problem body with status 422 (or 413 for size limits).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace


@dataclass(frozen=True)
class Problem:
    """One thing wrong with an input, and where it is."""

    message: str
    field: str | None = None
    row: int | None = None
    column: str | None = None
    source: str | None = None

    def location(self) -> str:
        parts = []
        if self.source:
            parts.append(self.source)
        if self.row is not None:
            parts.append(f"row {self.row}")
        if self.column:
            parts.append(f"column {self.column!r}")
        if self.field:
            parts.append(f"field {self.field!r}")
        return ", ".join(parts)

    def __str__(self) -> str:
        where = self.location()
        return f"{where}: {self.message}" if where else self.message


@dataclass
class InputError(ValueError):
    """Bad input. ``problems`` lists every problem found (at least one)."""

    problems: list[Problem] = field(default_factory=list)
    status_hint: int = 422

    def __init__(
        self,
        message: str | None = None,
        *,
        field: str | None = None,
        row: int | None = None,
        column: str | None = None,
        source: str | None = None,
        problems: list[Problem] | None = None,
        status_hint: int = 422,
    ) -> None:
        probs = list(problems or [])
        if message is not None:
            probs.insert(0, Problem(message, field=field, row=row, column=column, source=source))
        if not probs:
            raise TypeError("InputError needs a message or problems")
        self.problems = probs
        self.status_hint = status_hint
        super().__init__(str(self))

    def __str__(self) -> str:
        return "; ".join(str(p) for p in self.problems)

    def renamed(self, field_of: Callable[[str | None], str | None]) -> InputError:
        """The same problems with each ``field`` renamed by ``field_of``: a caller naming the
        fields of its own request (``k_afo_nm_per_deg``, ``params.k_112``) rather than those
        of the function it called."""
        return InputError(problems=[replace(p, field=field_of(p.field)) for p in self.problems],
                          status_hint=self.status_hint)

    def to_dict(self) -> dict:
        return {"problems": [asdict(p) for p in self.problems]}
