"""Filter stages retuned live on a real server, and the controller's internals on the rig's stream."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import httpx
import numpy as np
import pytest

from backend.client import StagelabClient
from backend.rigs.rig import INTERNALS
from tests.backend.conftest import RunningServer
from tests.backend.helpers import wait_for

PIEZO = "piezo-x"
LEAD = {"kind": "lead_lag", "zero": 1000.0, "pole": 2000.0}  # mrzv on the rig's plant: |z| 0.993 -> 0.978
LAG = {"kind": "low_pass", "frequency": 2500.0, "damping": 0.7}  # |z| = 1.013: unstable


@pytest.fixture(scope="module")
def server(module_server_factory: Callable[..., RunningServer]) -> RunningServer:
    """A server of this module's own: its tests retune the piezo rig."""
    return module_server_factory()


@pytest.fixture
def lab(server: RunningServer) -> Iterator[StagelabClient]:
    """A client; after the test the piezo rig is back on its default controller, disarmed at 0."""
    with StagelabClient(server.base_url, server.token) as client:
        yield client
        client.set_controller(PIEZO, "mrzv", force=True)
        client.setpoint(PIEZO, 0.0)
        wait_for(lambda: abs(client.rig(PIEZO)["position"]) < 1e-7, 10.0, "the rest position")
        client.disarm(PIEZO)


def _patch(server: RunningServer, params: dict[str, Any]) -> httpx.Response:
    headers = {"Authorization": f"Bearer {server.token}"}
    url = f"{server.base_url}/api/rigs/{PIEZO}/controller/params"
    return httpx.patch(url, json={"params": params}, headers=headers, timeout=30.0)


def _columns(lab: StagelabClient, seconds: float) -> dict[str, np.ndarray]:
    """Each channel's samples over ``seconds`` of the stream."""
    with lab.stream(PIEZO) as stream:
        frames = [stream.next_frame(10.0)]
        while frames[-1].times()[-1] - frames[0].times()[0] < seconds:
            frames.append(stream.next_frame(10.0))
        names = stream.channels
    return {name: np.concatenate([f.column(k) for f in frames]) for k, name in enumerate(names)}


def test_the_stream_carries_the_controllers_internals_after_the_controls(lab: StagelabClient) -> None:
    with lab.stream(PIEZO) as stream:
        assert stream.channels == ["position", "command", "model_position", "error", "control_u", *INTERNALS]
        units = stream.units
    assert units["integrator_e"] == units["integrator_m"] == "m s"
    assert units["output_unfiltered"] == units["output_filtered"] == units["control_u"] != ""


def test_filter_stages_retune_live_and_bad_ones_are_refused_naming_the_field(
    server: RunningServer, lab: StagelabClient
) -> None:
    lab.arm(PIEZO)
    lab.setpoint(PIEZO, 1e-6)
    before = _columns(lab, 0.2)
    assert np.array_equal(before["output_filtered"], before["output_unfiltered"])  # no stages yet
    assert np.any(before["integrator_m"] != 0.0)  # mrzv's K_mi integrates y_m - y

    unstable = _patch(server, {"filters": [LAG]})
    assert unstable.status_code == 409 and "largest |z| is 1.01298" in unstable.json()["detail"][0]["msg"]
    assert lab.rig(PIEZO)["controller"]["params"]["filters"] == []
    reply = lab.patch_params(PIEZO, {"filters": [LEAD]})
    assert reply["forced"] is False and lab.rig(PIEZO)["stability"]["max_pole_magnitude"] < 0.98
    lab.setpoint(PIEZO, 2e-6)
    after = _columns(lab, 0.3)
    moving = np.abs(np.diff(after["output_unfiltered"])) > 0
    assert np.any(moving) and np.any(after["output_filtered"] != after["output_unfiltered"])
    # the plant receives the filtered output (the stream is float32: to its rounding)
    np.testing.assert_allclose(after["control_u"], after["output_filtered"], rtol=1e-6, atol=1e-9)

    too_fast = _patch(server, {"filters": [{"kind": "notch", "frequency": 6000.0}]})
    assert too_fast.status_code == 422, too_fast.text
    error = too_fast.json()["detail"][0]
    assert [str(p) for p in error["loc"]] == ["body", "params", "filters", "0", "frequency"]
    assert "Nyquist frequency 5000 Hz" in error["msg"]
    missing = _patch(server, {"filters": [{"kind": "lead_lag", "zero": 100.0}]})
    assert missing.status_code == 422 and [str(p) for p in missing.json()["detail"][0]["loc"]][-1] == "pole"
    assert lab.rig(PIEZO)["controller"]["params"]["filters"] == [
        {**LEAD, "frequency": None, "depth": None, "damping": None}
    ]  # the refused retunes left the stages in force
