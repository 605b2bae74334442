"""The OpenAPI schema: every operation's answer is typed, and property-based requests over the whole
schema (schemathesis) against a live server: whatever a client sends, with or without the token, the
service never answers with a server error and the rigs' loops keep running."""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any, get_args

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings

from backend.app import create_app
from backend.rigs.schema import TripCause
from backend.settings import Settings
from hardware.interlocks import Cause
from tests.backend.conftest import RunningServer

JSON = "application/json"


def _openapi(tmp_path: Path) -> dict[str, Any]:
    return create_app(Settings(data_dir=tmp_path, token="openapi-test")).openapi()


def _untyped(spec: dict[str, Any], schema: dict[str, Any]) -> bool:
    """Whether ``schema`` says nothing of what is sent: missing or ``{}``, a bare object (no properties, any
    additional ones), or an array of such."""
    while "$ref" in schema:
        schema = spec["components"]["schemas"][schema["$ref"].rsplit("/", 1)[-1]]
    if not schema:
        return True
    if schema.get("type") == "array":
        return _untyped(spec, schema.get("items", {}))
    if any(key in schema for key in ("anyOf", "oneOf", "allOf")):
        parts = schema.get("anyOf", []) + schema.get("oneOf", []) + schema.get("allOf", [])
        return any(_untyped(spec, part) for part in parts if part.get("type") != "null")
    return (
        schema.get("type") == "object"
        and not schema.get("properties")
        and schema.get("additionalProperties", True) in (True, {})
    )


def untyped_operations(spec: dict[str, Any]) -> list[str]:
    """Every 2xx answer of ``spec`` without a typed schema: JSON whose schema says nothing, or no content
    declared at all (a 204 has none to declare). A download declares its own media type (CSV, .mat)."""
    found = []
    for path, item in spec["paths"].items():
        for method, op in item.items():
            for code, response in op["responses"].items():
                if not code.startswith("2") or code == "204":
                    continue
                content = response.get("content", {})
                where = f"{method.upper()} {path} {code}"
                if not content:
                    found.append(f"{where}: no content")
                elif JSON in content and _untyped(spec, content[JSON].get("schema", {})):
                    found.append(f"{where}: {content[JSON].get('schema')}")
                elif JSON not in content and not all("/" in media for media in content):
                    found.append(f"{where}: {sorted(content)}")
    return found


def test_every_operation_answers_a_typed_schema(tmp_path: Path) -> None:
    spec = _openapi(tmp_path)
    assert len(spec["paths"]) >= 40
    assert untyped_operations(spec) == []


def test_the_stream_messages_are_components_whose_references_resolve(tmp_path: Path) -> None:
    spec = _openapi(tmp_path)
    schemas = spec["components"]["schemas"]
    assert {"StreamMessage", "Hello", "CaptureEvent", "TripEvent", "ReplyOk", "ReplyRefused"} <= set(schemas)
    refs = set(re.findall(r'"\$ref": "#/components/schemas/([^"]+)"', json.dumps(spec)))
    assert refs <= set(schemas)


def test_the_count_sees_an_untyped_answer() -> None:
    bare = {"type": "object", "additionalProperties": True}
    spec: dict[str, Any] = {
        "components": {"schemas": {"Bare": bare, "Typed": {"type": "object", "properties": {"a": {}}}}},
        "paths": {
            "/a": {"get": {"responses": {"200": {"content": {JSON: {"schema": {}}}}}}},
            "/b": {"get": {"responses": {"200": {"content": {JSON: {"schema": {"$ref": "#/x/Bare"}}}}}}},
            "/c": {"post": {"responses": {"202": {"description": "accepted"}}}},
            "/d": {
                "get": {
                    "responses": {"200": {"content": {JSON: {"schema": {"items": bare, "type": "array"}}}}}
                }
            },
            "/e": {"get": {"responses": {"200": {"content": {JSON: {"schema": {"$ref": "#/x/Typed"}}}}}}},
            "/f": {"get": {"responses": {"200": {"content": {"text/csv": {}}}}}},
            "/g": {"delete": {"responses": {"204": {"description": "gone"}}}},
        },
    }
    assert [line.split(":")[0] for line in untyped_operations(spec)] == [
        "GET /a 200",
        "GET /b 200",
        "POST /c 202",
        "GET /d 200",
    ]


def test_rig_trip_causes_name_every_interlock_cause() -> None:
    """The status's one cause vocabulary holds every cause the interlocks and the target link latch."""
    assert {c.name.lower() for c in Cause if c is not Cause.NONE} <= set(get_args(TripCause))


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
