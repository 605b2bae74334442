"""POST /api/replays (issue 12): a stored capture re-executed in simulation beside the measurement, on a
real server whose piezo rig is linear and noise-free, so that its own model must replay it exactly and a
wrong model must show its error."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from tests.backend.conftest import RunningServer

RIGS = """
[[rigs]]
id = "piezo-linear"
sample_rate = 10000.0
display_unit = "um"
travel = [-5e-6, 5e-6]
safe_outputs = [0.0]
capture_post = 0.05
controller = { name = "mrzv", params = {} }
plant = { model = "piezo_cruciform", params = { zeta_2 = 0.05, gain_1 = 0.7692, gain_2 = 0.2309 } }
"""
STEP = 1e-6  # m


@pytest.fixture(scope="module")
def api(
    module_server_factory: Callable[..., RunningServer], tmp_path_factory: pytest.TempPathFactory
) -> Iterator[httpx.Client]:
    config = Path(tmp_path_factory.mktemp("replay-rigs")) / "rigs.toml"
    config.write_text(RIGS)
    server = module_server_factory(STAGELAB_CONFIG=str(config), STAGELAB_SCENE="false")
    headers = {"Authorization": f"Bearer {server.token}"}
    with httpx.Client(base_url=f"{server.base_url}/api", headers=headers, timeout=30) as client:
        yield client


def stored_capture(api: httpx.Client, position: float) -> dict[str, Any]:
    """Step the rig from rest to ``position``; the stored capture of that step."""
    time.sleep(0.3)  # rest: the previous motion has settled
    trigger = api.post("/rigs/piezo-linear/setpoint", json={"position": position}).json()["sample"]
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        found = [
            c
            for c in api.get("/captures", params={"rig": "piezo-linear"}).json()
            if c["trigger_sample"] == trigger
        ]
        if found:
            return found[0]
        time.sleep(0.1)
    raise AssertionError(f"no stored capture of the step at sample {trigger}")


@pytest.fixture(scope="module")
def capture(api: httpx.Client) -> dict[str, Any]:
    """The stored capture of a step of STEP from rest."""
    assert api.post("/rigs/piezo-linear/arm").status_code == 200
    try:
        return stored_capture(api, STEP)
    finally:
        api.post("/rigs/piezo-linear/disarm")


def test_a_capture_replays_on_its_own_model_and_a_wrong_model_shows_its_error(
    api: httpx.Client, capture: dict[str, Any]
) -> None:
    same = api.post("/replays", json={"capture": capture["id"]})
    assert same.status_code == 200, same.text
    body = same.json()
    assert (body["source"], body["id"], body["rig"], body["setpoint"]) == (
        "capture",
        capture["id"],
        "piezo-linear",
        STEP,
    )
    assert body["controller"]["name"] == "mrzv" and body["plant"]["model"] == "piezo_cruciform"
    assert body["t"][0] == 0.0 and len(body["t"]) == len(body["measured"]) == len(body["simulated"])
    assert len(body["t"]) == round(0.05 * 10_000) and not body["tripped"]
    # the rig's loop is the simulation's: its own model replays the capture to float32 storage precision
    assert body["max_error"] < 1e-5 * STEP
    measured, simulated = body["metrics"]["measured"], body["metrics"]["simulated"]
    assert simulated["overshoot_percent"] == pytest.approx(measured["overshoot_percent"], abs=1e-3)
    assert measured["overshoot_percent"] == pytest.approx(capture["metrics"]["overshoot_percent"], abs=1e-3)

    omega_1 = body["plant"]["params"]["omega_1"]
    wrong = api.post(
        "/replays", json={"capture": capture["id"], "plant_params": {"omega_1": 0.8 * omega_1}}
    ).json()
    assert wrong["plant"]["params"]["omega_1"] == pytest.approx(0.8 * omega_1)
    assert wrong["max_error"] > 0.01 * STEP and wrong["rms_error"] > 100 * body["rms_error"]
    assert wrong["metrics"]["measured"] == body["metrics"]["measured"]
    assert wrong["metrics"]["simulated"] != body["metrics"]["simulated"]


def test_a_model_that_diverges_replays_as_tripped_without_metrics(
    api: httpx.Client, capture: dict[str, Any]
) -> None:
    """A model under which the loop is unstable: the replay answers (a 500 before), tripped, its
    simulated trace cut where it diverged and its step metrics undefined."""
    body = {"capture": capture["id"], "plant_params": {"gain_1": 5 * 0.7692}}
    response = api.post("/replays", json=body)
    assert response.status_code == 200, response.text
    replayed = response.json()
    assert replayed["tripped"] is True
    assert set(replayed["metrics"]["simulated"].values()) == {None}
    assert replayed["metrics"]["measured"]["overshoot_percent"] is not None


def test_a_replay_that_cannot_run_names_the_field(api: httpx.Client, capture: dict[str, Any]) -> None:
    def loc(body: dict[str, Any]) -> list[Any]:
        response = api.post("/replays", json=body)
        assert response.status_code == 422, response.text
        return list(response.json()["detail"][0]["loc"])

    assert loc({}) == ["body", "capture"]
    assert loc({"capture": 1, "run": 1}) == ["body", "capture"]
    assert loc({"capture": 10**9}) == ["body", "capture"]
    assert loc({"run": 10**9}) == ["body", "run"]
    bad = {"capture": capture["id"], "plant_params": {"omega_1": -1.0}}
    assert loc(bad) == ["body", "plant_params", "omega_1"]
    assert loc({**bad, "plant_params": {"no_such": 1.0}})[:2] == ["body", "plant_params"]


def test_the_spectrum_of_the_error_at_rest_holds_its_variance(api: httpx.Client) -> None:
    """GET /api/captures/{id}/psd: with sensor noise on, the error before a step is the loop's answer to
    the noise; its density integrates to its variance (Parseval, within the Welch estimate's scatter)."""
    noise = 20e-9
    assert api.post("/rigs/piezo-linear/disturbances", json={"noise_std": noise}).status_code == 200
    assert api.post("/rigs/piezo-linear/arm").status_code == 200
    try:
        time.sleep(0.5)  # the pre-trigger window fills with noise at rest
        capture = stored_capture(api, -STEP)
    finally:
        api.post("/rigs/piezo-linear/disarm")
        api.post("/rigs/piezo-linear/disturbances", json={"noise_std": 0.0})
    response = api.get(f"/captures/{capture['id']}/psd", params={"channel": "error", "part": "before"})
    assert response.status_code == 200, response.text
    spectrum = response.json()
    assert spectrum["unit"] == "m^2/Hz" and spectrum["part"] == "before" and spectrum["samples"] > 100
    assert {"position", "command", "error"} <= set(spectrum["channels"])
    f, density = np.array(spectrum["frequencies"]), np.array(spectrum["psd"])
    assert f[0] == 0.0 and f[-1] == pytest.approx(5000.0) and spectrum["resolution"] == pytest.approx(f[1])
    assert 0.5 * noise < spectrum["rms"] < 5 * noise
    assert float(density.sum() * spectrum["resolution"]) == pytest.approx(spectrum["rms"] ** 2, rel=0.2)

    def refused(**query: Any) -> list[Any]:
        answer = api.get(f"/captures/{capture['id']}/psd", params=query)
        assert answer.status_code == 422, answer.text
        return list(answer.json()["detail"][0]["loc"])

    assert refused(channel="nope") == ["query", "channel"]
    assert refused(resolution=-1)[-1] == "resolution"
    assert api.get("/captures/999999999/psd").status_code == 404
