"""A valid identifier whose case-folded form is longer than the identifier itself is stored
and compared like any other: case folding can write one character as up to three ('ß' is
'ss', 'ΐ' is three code points), so ``mrn_folded`` / ``serial_folded`` hold three times the
64 / 100 characters an MRN / serial may have (migration 0006). Here on the embedded SQLite
database; tests/integration/test_identifier_fold_length.py runs the same on PostgreSQL, which
refused such a row with a DataError while the columns were as long as the identifiers."""

from __future__ import annotations

import sqlalchemy as sa
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.db.models import Device, Patient
from tests.service_helpers import PATIENT, Clinic, make_clinic

IOTA, IOTA_OXIA = "\u0390", "\u1fd3"  # ΐ, ΐ: both fold to the same 3 code points
UPSILON, UPSILON_OXIA = "\u03b0", "\u1fe3"  # ΰ, ΰ: likewise
SHARP_S, CAPITAL_SHARP_S = "\u00df", "\u1e9e"  # ß, ẞ: both fold to 'ss'

MRNS = [(SHARP_S * 64, CAPITAL_SHARP_S * 64), (IOTA * 64, IOTA_OXIA * 64)]
"""(stored, sent): 64-character MRNs (the longest valid) folding to 128 and 192 characters."""
SERIALS = [(SHARP_S * 100, CAPITAL_SHARP_S * 100), (UPSILON * 100, UPSILON_OXIA * 100)]
"""(stored, sent): 100-character serials folding to 200 and 300 characters."""


def check_long_folds_are_stored_and_found_as_duplicates(
    client: TestClient, db: Session, clinic: Clinic
) -> None:
    """Each stored identifier is created (201), kept as sent, folded in full, and the other
    spelling is a 409 naming it."""
    assert [len(s.casefold()) for s, _ in MRNS] == [128, 192]  # the premise: longer folded
    assert [len(s.casefold()) for s, _ in SERIALS] == [200, 300]
    url = "/api/v1/patients"
    for stored, sent in MRNS:
        first = client.post(url, json={**PATIENT, "mrn": stored}, headers=clinic.clinician)
        assert first.status_code == 201, first.text
        held = first.json()["id"]
        again = client.post(url, json={**PATIENT, "mrn": sent}, headers=clinic.clinician)
        assert again.status_code == 409, again.text
        assert again.json()["detail"] == (
            f"a patient with MRN {stored!r} exists already (patient {held}); MRNs are "
            f"compared ignoring case, {sent!r} was sent"
        )
        db.rollback()
        assert db.execute(
            sa.select(Patient.mrn, Patient.mrn_folded).where(Patient.mrn_folded == sent.casefold())
        ).all() == [(stored, stored.casefold())]
    devices = f"{url}/{clinic.patient_id}/devices"
    for stored, sent in SERIALS:
        body = {"serial": stored, "afo_id": clinic.afo_id}
        first = client.post(devices, json=body, headers=clinic.clinician)
        assert first.status_code == 201, first.text
        held = first.json()["id"]
        again = client.post(devices, json={**body, "serial": sent}, headers=clinic.clinician)
        assert again.status_code == 409, again.text
        assert again.json()["detail"] == (
            f"a device with serial {stored!r} exists already (device {held}); serials are "
            f"compared ignoring case, {sent!r} was sent"
        )
        db.rollback()
        assert db.execute(
            sa.select(Device.serial, Device.serial_folded).where(
                Device.serial_folded == sent.casefold()
            )
        ).all() == [(stored, stored.casefold())]


def test_identifiers_folding_to_up_to_three_times_their_length_are_stored_and_compared(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Long Folds")
    check_long_folds_are_stored_and_found_as_duplicates(client, db, clinic)
