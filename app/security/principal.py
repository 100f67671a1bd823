"""Who is calling: a user (clinician/admin), an EHR client, or a device; ``system`` is the
service itself acting inside one organisation (workers, a device's own upload bookkeeping)."""

from __future__ import annotations

import uuid
from dataclasses import dataclass
from typing import Literal

SCOPE_API_READ = "api.read"
SCOPE_FHIR_READ = "fhir.read"
CLIENT_SCOPES = frozenset({SCOPE_API_READ, SCOPE_FHIR_READ})


@dataclass(frozen=True)
class Principal:
    kind: Literal["user", "client", "device", "system"]
    id: uuid.UUID
    organisation_id: uuid.UUID
    role: str | None = None
    scopes: frozenset[str] = frozenset()
    patient_id: uuid.UUID | None = None  # devices only
    afo_id: uuid.UUID | None = None  # devices only

    @property
    def is_user(self) -> bool:
        return self.kind == "user"

    def can_read(self, scope: str) -> bool:
        """Users read everything in their organisation; clients only within their scopes."""
        return self.kind == "user" or (self.kind == "client" and scope in self.scopes)
