"""On PostgreSQL, which (unlike SQLite) enforces column lengths: a 64-character MRN and a
100-character serial whose case-folded forms are longer (up to three times: 'ß' is 'ss', 'ΐ'
three code points) are stored and their other spellings refused as duplicates; the folded
columns were as long as the identifiers, and such a row was a DataError (a 500)."""

from __future__ import annotations

import uuid

from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from tests.service_helpers import PATIENT, make_clinic
from tests.unit.service.test_identifier_fold_length import (
    check_long_folds_are_stored_and_found_as_duplicates,
)


def test_identifiers_folding_to_up_to_three_times_their_length_are_stored_and_compared(
    it_client: TestClient, it_db: Session
) -> None:
    tag = uuid.uuid4().hex[:6]
    clinic = make_clinic(
        it_client, it_db, f"Long Folds {tag}", patient={**PATIENT, "mrn": f"L-{tag}"}
    )
    check_long_folds_are_stored_and_found_as_duplicates(it_client, it_db, clinic)
