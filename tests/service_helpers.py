"""Helpers shared by the service's unit and integration tests (no fixtures here)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.api.service import create_client, create_user

PASSWORD = "correct horse battery"


def imu_csv(*, seconds: float = 6.0, rate_hz: float = 100.0, phase: float = 0.0) -> bytes:
    """A small valid IMU CSV (not walking: it parses, it has no gait cycles)."""
    t = np.arange(int(seconds * rate_hz)) / rate_hz
    gyr = 200.0 * np.sin(2 * np.pi * t + phase)
    lines = ["t_s,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2,gyr_x_deg_s,gyr_y_deg_s,gyr_z_deg_s"]
    for ti, gy in zip(t, gyr, strict=True):
        lines.append(
            f"{ti:.3f},{0.5 * np.sin(ti):.4f},0.1000,{9.80665 + 0.3 * np.cos(3 * ti):.4f},"
            f"1.0,{gy:.3f},-0.5"
        )
    return ("\n".join(lines) + "\n").encode()


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def login(client: TestClient, email: str, password: str = PASSWORD) -> dict[str, str]:
    r = client.post("/api/v1/auth/token", data={"username": email, "password": password})
    assert r.status_code == 200, r.text
    return bearer(r.json()["access_token"])


PATIENT = {
    "mrn": "MRN-001",
    "display_name": "Ada Example",
    "stature_m": 1.72,
    "mass_kg": 68.0,
    "sex": "female",
    "afo_side": "left",
}


@dataclass
class Clinic:
    """An organisation with a clinician, an admin, an EHR client, a patient, an AFO and a
    device, each with the headers that authenticate it."""

    name: str
    clinician: dict[str, str]
    admin: dict[str, str]
    ehr: dict[str, str]
    device: dict[str, str]
    patient_id: str
    afo_id: str
    device_id: str


def make_clinic(
    client: TestClient, db: Session, name: str, *, stiffness: float = 1.2, patient: Any = None
) -> Clinic:
    slug = name.lower().replace(" ", "-")
    create_user(
        db=db, email=f"clin@{slug}.org", password=PASSWORD, role="clinician", organisation=name
    )
    create_user(
        db=db, email=f"admin@{slug}.org", password=PASSWORD, role="admin", organisation=name
    )
    ehr, secret = create_client(db=db, organisation=name, name="EHR")
    db.commit()
    clinician = login(client, f"clin@{slug}.org")
    admin = login(client, f"admin@{slug}.org")
    r = client.post(
        "/api/v1/auth/token",
        data={
            "grant_type": "client_credentials",
            "client_id": ehr.client_id,
            "client_secret": secret,
        },
    )
    assert r.status_code == 200, r.text
    ehr_headers = bearer(r.json()["access_token"])
    r = client.post("/api/v1/patients", json=patient or PATIENT, headers=clinician)
    assert r.status_code == 201, r.text
    patient_id = r.json()["id"]
    r = client.post(
        f"/api/v1/patients/{patient_id}/afos",
        json={"label": "posterior leaf spring", "stiffness_nm_per_deg": stiffness},
        headers=clinician,
    )
    assert r.status_code == 201, r.text
    afo_id = r.json()["id"]
    r = client.post(
        f"/api/v1/patients/{patient_id}/devices",
        json={"serial": f"IMU-{slug}", "afo_id": afo_id},
        headers=clinician,
    )
    assert r.status_code == 201, r.text
    return Clinic(
        name=name,
        clinician=clinician,
        admin=admin,
        ehr=ehr_headers,
        device=bearer(r.json()["token"]),
        patient_id=patient_id,
        afo_id=afo_id,
        device_id=r.json()["id"],
    )
