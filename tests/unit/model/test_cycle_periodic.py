"""``simulate`` keeps the periodic-state search's verdict: ``periodic`` is true or false when
the search ran (judged on the forward pass of the state it found: a complete cycle with
E <= PERIODIC_E_MAX, as a what-if point is) and null with an explicit initial state."""

from __future__ import annotations

import numpy as np
import pytest

import app.model.search as search
from app.model.anthropometry import pilot_subject
from app.model.cycle import DEFAULT_REDUCED_STATE, default_initial_state, simulate
from app.model.search import PERIODIC_E_MAX, SearchResult


def test_a_search_that_finds_the_pilots_periodic_gait_says_periodic() -> None:
    doc = simulate(pilot_subject()).to_dict()
    assert doc["status"] == "complete"
    assert doc["global_error"] <= PERIODIC_E_MAX
    assert doc["periodic"] is True


def test_a_search_that_ends_on_a_non_periodic_gait_says_not_periodic(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The search's best state is the documented fallback state (E 36 for the pilot): the
    cycle is complete but does not close, so the document says periodic false."""
    anthropometry = pilot_subject()
    fallback = default_initial_state(anthropometry, "right")

    def best_is_the_fallback(*_: object, **__: object) -> SearchResult:
        return SearchResult(reduced=np.array(list(DEFAULT_REDUCED_STATE.values())),
                            global_error=36.0, method="fast", evaluations=1,
                            initial_state=fallback, periodic=False)

    monkeypatch.setattr(search, "find_periodic_state", best_is_the_fallback)
    doc = simulate(anthropometry).to_dict()
    assert doc["status"] == "complete"
    assert doc["global_error"] > PERIODIC_E_MAX
    assert doc["periodic"] is False


def test_an_explicit_initial_state_runs_no_search_and_has_no_verdict() -> None:
    anthropometry = pilot_subject()
    doc = simulate(anthropometry, initial_state=default_initial_state(anthropometry, "right"))
    assert doc.periodic is None
    assert doc.to_dict()["periodic"] is None
    assert doc.closes_periodically is False  # E 36: what a search would have said
