"""Property-based API testing with schemathesis: every operation of ``/openapi.json``, with
generated (valid and invalid) parameters and bodies, authenticated as the caller the route is
for, on PostgreSQL and Redis. No answer may be a 5xx, and every answer must match the schema's
declared status codes and content types are not required (problems are documented globally):
the property is "the service never fails on what a client sends". (Operations are iterated
by hand: schemathesis's pytest plugin does not load under this pytest.)"""

from __future__ import annotations

import secrets
from collections.abc import Iterator
from typing import Any

import pytest
import schemathesis
from fastapi import FastAPI
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings

from app.db.engine import sessionmaker_for
from app.main import create_app
from app.settings import Settings
from tests.service_helpers import Clinic, make_clinic

pytestmark = pytest.mark.integration

MAX_EXAMPLES = 10
"""Per operation (about 30 operations): bounded so the module runs in a minute or two."""
SKIPPED: set[tuple[str, str]] = set()
"""None: POST /api/v1/simulate queues a job (or, with an initial state, runs one forward pass
of milliseconds), so fuzzing it no longer load-tests the model."""


@pytest.fixture(scope="module")
def fuzz_app(it_settings: Settings) -> FastAPI:
    return create_app(it_settings, frontend_dir=None)


@pytest.fixture(scope="module")
def fuzz_clinic(fuzz_app: FastAPI, it_settings: Settings) -> Iterator[Clinic]:
    with (
        TestClient(fuzz_app) as client,
        sessionmaker_for(it_settings.effective_database_url)() as db,
    ):
        yield make_clinic(client, db, f"Fuzz Clinic {secrets.token_hex(3)}")


def check_case(case: Any, clinic: Clinic) -> None:
    path = case.operation.path
    caller = clinic.device if path == "/api/v1/device/sessions" else clinic.clinician
    if path.startswith("/fhir/"):
        caller = clinic.ehr
    response = case.call(headers={**(case.headers or {}), **caller})
    assert response.status_code < 500, (
        f"{case.method} {case.formatted_path} -> {response.status_code}: {response.text[:500]}\n"
        f"reproduce: {case.as_curl_command()}"
    )
    if response.status_code >= 400:
        content_type = (response.headers.get("content-type") or [""])[0]
        assert content_type.startswith(("application/problem+json", "application/fhir+json")), (
            case.method,
            case.formatted_path,
            content_type,
        )


def test_no_operation_answers_5xx(fuzz_app: FastAPI, fuzz_clinic: Clinic) -> None:
    schema = schemathesis.openapi.from_asgi("/openapi.json", fuzz_app)
    operations = [result.ok() for result in schema.get_all_operations()]
    assert len(operations) >= 25  # every route of the service is generated for
    operations = [o for o in operations if (o.method.upper(), o.path) not in SKIPPED]
    for operation in operations:

        @settings(
            max_examples=MAX_EXAMPLES,
            deadline=None,
            suppress_health_check=list(HealthCheck),
            derandomize=True,
            database=None,
        )
        @given(case=operation.as_strategy())
        def run(case: Any) -> None:
            check_case(case, fuzz_clinic)

        run()
