"""Passwords and client secrets are stored as argon2id hashes at the production cost, and a
hash made at another cost (an older or a test parameter set) still verifies."""

from __future__ import annotations

import pytest

from app.security.passwords import hash_password, verify_password
from tests.unit.conftest import TEST_HASHER


@pytest.mark.production_password_cost
def test_passwords_are_hashed_with_argon2id_at_rfc_9106_low_memory_cost() -> None:
    stored = hash_password("correct horse battery")
    assert stored.startswith("$argon2id$v=19$m=65536,t=3,p=4$")
    assert verify_password("correct horse battery", stored)
    assert not verify_password("correct horse batter", stored)
    assert not verify_password("correct horse battery", None)  # unknown user: dummy hash


@pytest.mark.production_password_cost
def test_a_hash_made_at_another_cost_verifies_by_its_own_parameters() -> None:
    stored = TEST_HASHER.hash("s3cret")
    assert stored.startswith("$argon2id$v=19$m=1024,t=1,p=1$")
    assert verify_password("s3cret", stored)
    assert not verify_password("s3cret!", stored)


def test_unit_tests_hash_at_the_test_cost() -> None:
    assert hash_password("x").startswith("$argon2id$v=19$m=1024,t=1,p=1$")
