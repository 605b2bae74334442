"""Named parameter sets on the live server: saved per rig and controller, validated against the
controller's parameter model (422 naming the field), listed (the JSON export), read, deleted; and kept in
the records database across a reopen."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import httpx
import pytest

from backend.records import Store


def call(
    server: tuple[str, str], method: str, path: str, body: Any = None, token: bool = True
) -> httpx.Response:
    base, secret = server
    headers = {"Authorization": f"Bearer {secret}"} if token else {}
    return httpx.request(method, f"{base}{path}", json=body, headers=headers, timeout=30)


SETS = "/api/rigs/solenoid-x/paramsets"


def test_save_list_read_and_delete_a_set(stagelab_server: tuple[str, str]) -> None:
    """A saved set holds every parameter (defaults filled in), who saved it and when; the list filters by
    controller; a reader may read but not write; a deleted set is gone (404)."""
    r = call(stagelab_server, "PUT", f"{SETS}/stiff k", {"controller": "zvb", "params": {"k": 9000.0}})
    assert r.status_code == 200, r.text
    saved = r.json()
    assert saved["rig"] == "solenoid-x" and saved["name"] == "stiff k" and saved["controller"] == "zvb"
    assert saved["params"]["k"] == 9000.0
    assert saved["params"]["bal"] == 4.0  # the default, filled in
    assert saved["who"].startswith("operator@") and saved["created"]
    r = call(stagelab_server, "PUT", f"{SETS}/soft", {"controller": "balance", "params": {"k": 5000.0}})
    assert r.status_code == 200, r.text

    listed = call(stagelab_server, "GET", SETS, token=False)
    assert listed.status_code == 200
    assert [s["name"] for s in listed.json()] == ["soft", "stiff k"]
    only = call(stagelab_server, "GET", f"{SETS}?controller=zvb", token=False).json()
    assert [s["name"] for s in only] == ["stiff k"]
    assert call(stagelab_server, "GET", "/api/rigs/piezo-x/paramsets").json() == []  # per rig
    one = call(stagelab_server, "GET", f"{SETS}/stiff k", token=False)
    assert one.json() == saved

    # saving the same name again replaces it
    again = call(stagelab_server, "PUT", f"{SETS}/stiff k", {"controller": "zvb", "params": {"k": 9500.0}})
    assert again.json()["params"]["k"] == 9500.0
    assert len(call(stagelab_server, "GET", f"{SETS}?controller=zvb").json()) == 1

    assert call(stagelab_server, "PUT", f"{SETS}/x", {"controller": "zvb"}, token=False).status_code == 401
    assert call(stagelab_server, "DELETE", f"{SETS}/soft", token=False).status_code == 401
    assert call(stagelab_server, "DELETE", f"{SETS}/soft").status_code == 200
    assert call(stagelab_server, "GET", f"{SETS}/soft").status_code == 404
    assert call(stagelab_server, "DELETE", f"{SETS}/soft").status_code == 404
    assert call(stagelab_server, "DELETE", f"{SETS}/stiff k").status_code == 200


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"controller": "zvb", "params": {"bal": -1.0}}, ["body", "params", "bal"]),
        ({"controller": "zvb", "params": {"nope": 1.0}}, ["body", "params", "nope"]),
        ({"controller": "zvb", "params": {"k": "stiff"}}, ["body", "params", "k"]),
        ({"controller": "kp", "params": {}}, ["body", "controller"]),
    ],
)
def test_an_invalid_set_is_refused_naming_the_field(
    stagelab_server: tuple[str, str], body: dict[str, Any], field: list[str]
) -> None:
    r = call(stagelab_server, "PUT", f"{SETS}/bad", body)
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == field
    assert call(stagelab_server, "GET", f"{SETS}/bad").status_code == 404


def test_non_finite_and_bad_names_are_422_not_500(stagelab_server: tuple[str, str]) -> None:
    base, secret = stagelab_server
    raw = httpx.put(
        f"{base}{SETS}/inf",
        content=b'{"controller": "zvb", "params": {"k": 1e309}}',
        headers={"Authorization": f"Bearer {secret}", "content-type": "application/json"},
        timeout=30,
    )
    assert raw.status_code == 422, raw.text
    assert raw.json()["detail"][0]["loc"][:3] == ["body", "params", "k"]
    assert call(stagelab_server, "PUT", f"{SETS}/{'x' * 65}", {"controller": "zvb"}).status_code == 422
    assert call(stagelab_server, "GET", f"{SETS}/%20lead").status_code == 422


def test_sets_are_kept_in_the_records_database(tmp_path: Path) -> None:
    """A real SQLite file: saved, replaced, listed per controller, and still there after a reopen."""
    url = f"sqlite:///{tmp_path / 'records.db'}"
    store = Store(url)
    store.save_paramset("rig-a", "fast", "pi", {"kp": 0.3, "ki": 333.0}, "operator@test")
    store.save_paramset("rig-a", "fast", "pi", {"kp": 0.4, "ki": 333.0}, "operator@test")
    store.save_paramset("rig-a", "plain", "p", {"kp": 0.2}, "operator@test")
    store.save_paramset("rig-b", "fast", "p", {"kp": 0.1}, "operator@test")
    store.close()
    store = Store(url)
    try:
        assert [r.name for r in store.paramsets("rig-a")] == ["fast", "plain"]
        assert [r.name for r in store.paramsets("rig-a", "pi")] == ["fast"]
        row = store.paramset("rig-a", "fast")
        assert row is not None and row.params == {"kp": 0.4, "ki": 333.0}
        assert row.created.tzinfo is not None
        assert store.delete_paramset("rig-a", "fast") and not store.delete_paramset("rig-a", "fast")
        assert store.paramset("rig-b", "fast") is not None
    finally:
        store.close()
