"""Unit tests hash passwords and client secrets with argon2id at a test cost.

The production hasher (argon2-cffi's RFC 9106 low-memory profile: 3 passes over 64 MiB, 4
lanes) takes about 0.13 s per hash or verification by design, and every clinic a service test
sets up makes six (two users, an EHR client, three logins): minutes of a unit run. Here the
same algorithm runs with one pass over 1 MiB. The services the integration and browser tests
start run in processes of their own and keep the production cost; a test marked
``production_password_cost`` keeps it here too (tests/unit/service/test_password_cost.py)."""

from __future__ import annotations

import pytest
from argon2 import PasswordHasher

from app.security import passwords

TEST_HASHER = PasswordHasher(time_cost=1, memory_cost=1024, parallelism=1)


@pytest.fixture(autouse=True)
def _test_cost_password_hashing(request: pytest.FixtureRequest,
                                monkeypatch: pytest.MonkeyPatch) -> None:
    if request.node.get_closest_marker("production_password_cost") is None:
        monkeypatch.setattr(passwords, "_hasher", TEST_HASHER)
