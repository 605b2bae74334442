"""Property-based requests over the whole OpenAPI schema (schemathesis) against a live server: whatever
a client sends, with or without the token, the service never answers with a server error and the rigs'
loops keep running."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings

from tests.backend.conftest import RunningServer


@pytest.fixture(scope="module")
def fuzzed_server(module_server_factory: Callable[..., RunningServer]) -> RunningServer:
    """A server of its own: the fuzzing moves set points, switches controllers and trips rigs."""
    return module_server_factory()


def _checker(strategy: Any, name: str, headers: dict[str, str], failures: list[str]) -> Callable[[], None]:
    """A hypothesis test of one operation, called with and without the operator token."""

    @settings(max_examples=12, deadline=None, suppress_health_check=list(HealthCheck), database=None)
    @given(case=strategy)
    def check(case: Any) -> None:
        for auth in (headers, {}):
            response = case.call(headers=auth, timeout=30)
            if response.status_code >= 500:
                failures.append(f"{name} -> {response.status_code}: {response.text[:200]}")

    return check


def test_no_request_makes_a_server_error(fuzzed_server: RunningServer) -> None:
    schema = schemathesis.openapi.from_url(f"{fuzzed_server.base_url}/openapi.json")
    headers = {"Authorization": f"Bearer {fuzzed_server.token}"}
    failures: list[str] = []
    checked = 0
    for operation in schema.get_all_operations():
        op = operation.ok()
        strategy = op.as_strategy()

        _checker(strategy, f"{op.method.upper()} {op.path}", headers, failures)()
        checked += 1
    assert checked >= 20
    assert failures == [], "\n".join(sorted(set(failures)))
    health = httpx.get(f"{fuzzed_server.base_url}/api/health", timeout=10).json()
    assert all(rig["running"] for rig in health["rigs"].values())
    assert "Traceback" not in fuzzed_server.log()
