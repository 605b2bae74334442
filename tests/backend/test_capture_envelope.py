"""GET /api/rigs/{id}/captures/{capture_id}: the predicted model-reference error envelope ``error_bound`` on a
real server whose piezo rig is linear and noise-free, so that its measured error must lie inside it."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from backend.client import Event, StagelabClient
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
# RK4 sub-steps of 25 us against the exact ZOH discretization of the prediction differ by ~5e-6 of the step
TOLERANCE = 1e-4 * STEP


@pytest.fixture(scope="module")
def lab(
    module_server_factory: Callable[..., RunningServer], tmp_path_factory: pytest.TempPathFactory
) -> Iterator[httpx.Client]:
    config = Path(tmp_path_factory.mktemp("rigs")) / "rigs.toml"
    config.write_text(RIGS)
    server = module_server_factory(STAGELAB_CONFIG=str(config))
    headers = {"Authorization": f"Bearer {server.token}"}
    with httpx.Client(
        base_url=f"{server.base_url}/api/rigs/piezo-linear", headers=headers, timeout=30
    ) as client:
        yield client


def step_capture(lab: httpx.Client, position: float) -> dict[str, Any]:
    """Step to ``position`` from rest and return the full capture of that step."""
    time.sleep(0.3)  # rest: the previous motion has settled (the loop's slowest pole: ~20 ms)
    trigger = lab.post("/setpoint", json={"position": position}).json()["sample"]
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        found = [c for c in lab.get("/captures").json() if c["trigger"] == trigger]
        if found:
            full: dict[str, Any] = lab.get(f"/captures/{found[0]['id']}").json()
            return full
        time.sleep(0.05)
    raise AssertionError(f"no capture of the step at sample {trigger}")


def test_error_bound_contains_the_measured_model_error(lab: httpx.Client) -> None:
    assert lab.post("/arm").status_code == 200
    try:
        c = step_capture(lab, STEP)
        bound = c["error_bound"]
        assert c["error_bound_unit"] == "m"
        assert c["controller"]["name"] == "mrzv"
        assert len(bound) == c["samples"] == len(c["data"]["position"])
        bound = np.array(bound)
        error = np.array(c["data"]["model_position"]) - np.array(c["data"]["position"])
        assert np.all(np.abs(error) <= bound + TOLERANCE)
        assert np.all(np.diff(bound[bound > 0]) <= 0)  # an envelope: non-increasing after the step
        assert 1e-3 * STEP < bound.max() < 0.1 * STEP  # the sampled loop's error: 18 nm per um of step
        assert np.abs(error).max() > 0.99 * bound.max()  # a tight prediction, not a vacuous bound
        pre = round(c["pre_trigger"] * 1e4)
        assert np.all(bound[:pre] == 0)

        assert lab.put("/controller", json={"name": "p", "params": {}}).status_code == 200
        without = step_capture(lab, 0.0)
        assert without["controller"]["name"] == "p"
        assert without["error_bound"] is None
    finally:
        lab.post("/disarm")


def _measured_excess(c: dict[str, Any], tolerance: float = TOLERANCE) -> tuple[float, float | None]:
    """From the capture's own samples and ``error_bound``: the largest ``|e| - e_max`` (m) and the first time
    (s after the trigger) ``|e|`` passes ``e_max`` by more than ``tolerance`` (m)."""
    error = np.abs(np.array(c["data"]["model_position"]) - np.array(c["data"]["position"]))
    over = error - np.array(c["error_bound"])
    t = np.arange(c["samples"]) / 1e4 - c["pre_trigger"]
    beyond = np.flatnonzero(over > tolerance)
    return float(over.max()), (float(t[beyond[0]]) if beyond.size else None)


def _step_event(lab: httpx.Client, position: float) -> tuple[dict[str, Any], dict[str, Any]]:
    """Step to ``position`` (after the stage rested) and return the stream's capture event and the capture."""
    token = lab.headers["Authorization"].removeprefix("Bearer ")
    base = f"{lab.base_url.scheme}://{lab.base_url.host}:{lab.base_url.port}"
    time.sleep(0.3)  # rest: the pre-trigger readings measure the sensor's noise
    with StagelabClient(base, token) as api, api.stream("piezo-linear", decimation=100) as stream:
        step = api.setpoint("piezo-linear", position)
        deadline = time.monotonic() + 30
        for item in stream:  # frames arrive every block: the deadline is checked often
            assert time.monotonic() < deadline, "no capture event of the step on the stream"
            ours = isinstance(item, Event) and item.get("trigger") == step["sample"]
            if ours and item["event"] == "capture":
                return item, lab.get(f"/captures/{item['id']}").json()
    raise AssertionError("the stream ended")


def test_a_model_error_beyond_the_envelope_is_flagged_on_the_capture(lab: httpx.Client) -> None:
    # Issue 10: a 140 um model error beside a printed "bound at most 3.624 um" was not flagged. Sensor noise
    # is in every measured error but not in the prediction: it widens the tolerance by 6 rms (measured on
    # the pre-trigger readings) and is never reported as model error; a plant unlike the model is flagged
    assert lab.put("/controller", json={"name": "mrzv", "params": {}}).status_code == 200
    assert lab.post("/arm").status_code == 200
    try:
        inside = step_capture(lab, STEP)
        flag = inside["envelope"]
        assert flag["exceeded"] is False and flag["first_exceeded"] is None
        assert flag["excess"] == pytest.approx(_measured_excess(inside)[0], abs=1e-15)
        assert flag["excess"] < TOLERANCE
        assert flag["bound_max"] == pytest.approx(max(inside["error_bound"]), rel=1e-12)
        assert flag["noise"] < 1e-12 and flag["tolerance"] == pytest.approx(TOLERANCE, abs=1e-11)

        noise = 20e-9  # m rms: the largest of 1e4 samples is about 4 rms, 80 nm, beyond the 18 nm envelope
        assert lab.post("/disturbances", json={"noise_std": noise}).status_code == 200
        event, noisy = _step_event(lab, 0.0)
        assert _measured_excess(noisy)[0] > 2 * noise  # the measured error leaves the noise-free envelope
        flag = noisy["envelope"]
        # the spread of the 200 pre-trigger readings at rest: the sensor's noise and the motion it drives
        pre = np.array(noisy["data"]["position"][: round(noisy["pre_trigger"] * 1e4)])
        k = np.arange(pre.size)
        spread = np.std(pre - np.polyval(np.polyfit(k, pre, 1), k), ddof=2)
        assert flag["noise"] == pytest.approx(spread, rel=1e-6)
        assert 0.8 * noise < flag["noise"] < 2 * noise
        assert flag["tolerance"] == pytest.approx(TOLERANCE + 6 * flag["noise"], rel=1e-9)
        assert flag["exceeded"] is False, flag  # ... by no more than noise explains
        assert flag["excess"] == pytest.approx(_measured_excess(noisy)[0], rel=1e-9)

        # the plant's gain 30 % above the model's: a model error of about 0.2 um per um, under the same noise
        assert lab.post("/disturbances", json={"plant": {"gain_1": 1.0}}).status_code == 200
        event, c = _step_event(lab, 4 * STEP)
        excess, first = _measured_excess(c, c["envelope"]["tolerance"])
        assert excess > 0.3 * STEP and first is not None, c["envelope"]
        assert c["envelope"]["exceeded"] is True
        assert c["envelope"]["excess"] == pytest.approx(excess, rel=1e-9)
        assert c["envelope"]["first_exceeded"] == pytest.approx(first, abs=1e-9)
        assert event["envelope"] == c["envelope"]  # the stream's event carries it
        listed = [s for s in lab.get("/captures").json() if s["id"] == c["id"]]
        assert listed[0]["envelope"] == c["envelope"]  # and so does the list

        assert lab.put("/controller", json={"name": "p", "params": {}}).status_code == 200
        without = step_capture(lab, STEP)
        assert without["error_bound"] is None and without["envelope"] is None
    finally:
        lab.post("/disturbances", json={"noise_std": 0.0, "plant": {"gain_1": 0.7692}})
        lab.put("/controller", json={"name": "mrzv", "params": {}})
        lab.post("/setpoint", json={"position": 0.0})
        lab.post("/disarm")
