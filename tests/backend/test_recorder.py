"""The recorder (issue 12, item 0) on a real server: channel triggers (level, edge, window, single, normal
and auto modes), long recordings streamed to Parquet at the full loop rate, and the exports of captures
and recordings (CSV, .mat, Parquet) with units. The module's last test kills the server."""

from __future__ import annotations

import io
import json
import os
import signal
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import scipy.io

from backend.client import ApiError, StagelabClient
from tests.backend.conftest import RunningServer
from tests.backend.helpers import wait_for

RIG = "piezo-rec"
RATE = 10000.0
RIGS = f"""
[[rigs]]
id = "{RIG}"
sample_rate = {RATE}
travel = [-5e-6, 5e-6]
safe_outputs = [0.0]
controller = {{ name = "mrzv", params = {{}} }}
plant = {{ rig = "thesis-piezo" }}
sensor = {{ noise_std = 0.5e-9, seed = 2 }}
"""
STEP = 1e-6  # m
LEVEL = 0.1 * STEP  # m of error: crossed early in every step, far above the noise


@pytest.fixture(scope="module")
def server(
    module_server_factory: Callable[..., RunningServer], tmp_path_factory: pytest.TempPathFactory
) -> RunningServer:
    config = Path(tmp_path_factory.mktemp("rigs")) / "rigs.toml"
    config.write_text(RIGS)
    return module_server_factory(STAGELAB_CONFIG=str(config))


@pytest.fixture(scope="module")
def lab(server: RunningServer) -> Iterator[StagelabClient]:
    with StagelabClient(server.base_url, server.token) as client:
        client.arm(RIG)
        yield client


def triggered(lab: StagelabClient, since: int) -> list[dict[str, Any]]:
    """The rig's channel-trigger captures with a trigger sample from ``since`` on."""
    return [c for c in lab.captures(RIG) if c["source"] == "trigger" and c["trigger"] >= since]


def crossing(lab: StagelabClient, summary: dict[str, Any], channel: str) -> tuple[np.ndarray, int]:
    """A capture's ``channel`` samples and the trigger's index in them."""
    full = lab.capture(RIG, summary["id"])
    return np.asarray(full["data"][channel]), full["trigger"] - full["start"]


def step(lab: StagelabClient, position: float) -> int:
    time.sleep(0.15)  # the previous motion has settled
    return int(lab.setpoint(RIG, position)["sample"])


def test_single_level_trigger_on_error_fires_once_at_the_crossing(lab: StagelabClient) -> None:
    record = lab.set_trigger(RIG, "error", LEVEL, edge="rising", pre=0.005, post=0.02, mode="single")
    assert record["command"] == "trigger_config" and record["new"]["channel"] == "error"
    since = record["sample"]
    moved = step(lab, STEP)
    (capture,) = wait_for(lambda: triggered(lab, since), 10, "the trigger's capture")
    error, i = crossing(lab, capture, "error")
    assert moved <= capture["trigger"] < moved + 0.05 * RATE
    assert i == round(0.005 * RATE) and error.size == i + round(0.02 * RATE)
    assert np.all(error[:i] < LEVEL) and error[i] >= LEVEL  # the first sample at or above the level
    assert capture["trigger_config"]["cause"] == "level" and capture["trigger_config"]["number"] == 1
    assert set(lab.capture(RIG, capture["id"])["data"]) == set(lab.rig(RIG)["channels"])
    step(lab, 0.0)
    step(lab, STEP)
    time.sleep(0.3)
    assert len(triggered(lab, since)) == 1  # single: fired once
    state = lab.trigger_state(RIG)
    assert state is not None and state["state"] == "done" and state["fired"] == 1
    step(lab, 0.0)
    lab.clear_trigger(RIG)
    assert lab.trigger_state(RIG) is None


def test_normal_trigger_fires_on_every_crossing(lab: StagelabClient) -> None:
    since = lab.set_trigger(RIG, "error", LEVEL, pre=0.002, post=0.01, mode="normal")["sample"]
    steps = [step(lab, p) for p in (STEP, 0.0, STEP, 0.0, STEP, 0.0)]
    time.sleep(0.3)
    lab.clear_trigger(RIG)
    found = triggered(lab, since)
    triggers = np.array([c["trigger"] for c in found])
    for moved in steps[0::2]:  # every up step crosses +LEVEL rising at once
        assert np.count_nonzero((triggers >= moved) & (triggers < moved + 0.002 * RATE)) == 1
    assert np.all(np.diff(triggers) >= 0.012 * RATE)  # the hold-off: a window at least
    for capture in found:
        error, i = crossing(lab, capture, "error")
        assert error[i - 1] < LEVEL <= error[i]
    assert [c["trigger_config"]["number"] for c in found] == list(range(1, len(found) + 1))


def test_auto_trigger_fires_without_an_event(lab: StagelabClient) -> None:
    since = lab.set_trigger(RIG, "control_u", 1e3, mode="auto", auto_timeout=0.2, pre=0.01, post=0.05)[
        "sample"
    ]
    found = wait_for(lambda: (f := triggered(lab, since)) and len(f) >= 3 and f, 10, "three timeouts")
    lab.clear_trigger(RIG)
    assert all(c["trigger_config"]["cause"] == "timeout" for c in found)
    gaps = np.diff([c["trigger"] for c in found[:3]])
    assert np.all(gaps == round(0.2 * RATE))  # each timeout after the last firing


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"channel": "nope", "level": 0.0}, "channel"),
        ({"channel": "error", "level": 0.0, "pre": 1.5, "post": 1.0}, "post"),
        ({"channel": "error", "level": 0.0, "post": 3.0}, "post"),
        ({"channel": "error", "level": 0.0, "edge": "up"}, "edge"),
        ({"channel": "error", "level": 0.0, "mode": "repeat"}, "mode"),
        ({"channel": "error", "level": 0.0, "auto_timeout": 0.0}, "auto_timeout"),
        ({"channel": "error"}, "level"),
    ],
)
def test_a_bad_trigger_is_refused_naming_the_field(
    lab: StagelabClient, body: dict[str, Any], field: str
) -> None:
    response = lab._http.put(f"/api/rigs/{RIG}/trigger/config", json=body)
    assert response.status_code == 422, response.text
    assert response.json()["detail"][0]["loc"] == ["body", field]


def test_captures_export_with_units(lab: StagelabClient, server: RunningServer) -> None:
    since = lab.set_trigger(RIG, "position", 0.5 * STEP, mode="single", pre=0.01, post=0.03)["sample"]
    step(lab, STEP)
    wait_for(lambda: triggered(lab, since), 10, "the trigger's capture")
    step(lab, 0.0)
    lab.clear_trigger(RIG)
    stored = wait_for(
        lambda: [
            c for c in lab.stored_captures(RIG) if c["source"] == "trigger" and c["trigger_sample"] >= since
        ],
        10,
        "the stored triggered capture",
    )[0]
    assert stored["trigger_config"]["channel"] == "position" and stored["units"][0] == "m"
    csv = lab.capture_data(stored["id"], "csv").decode()
    assert csv.splitlines()[0].startswith("t [s],position [m],command [m],model_position [m],error [m]")
    mat = scipy.io.loadmat(io.BytesIO(lab.capture_data(stored["id"], "mat")))
    assert str(mat["units"]["position"][0, 0][0]) == "m"
    table = pq.read_table(pa.BufferReader(lab.capture_data(stored["id"], "parquet")))
    assert table.schema.field("position").metadata[b"unit"] == b"m"
    assert table.schema.field("t").metadata[b"unit"] == b"s"
    about = json.loads(table.schema.metadata[b"stagelab.trace"])
    assert about["source"] == "trigger" and about["sample_rate"] == RATE
    i = stored["trigger_sample"] - stored["start_sample"]
    position = table.column("position").to_numpy()
    assert position[i - 1] < 0.5 * STEP <= position[i] and table.column("t").to_numpy()[i] == 0.0


def consecutive(table: pa.Table) -> np.ndarray:
    sample = table.column("sample").to_numpy()
    assert np.all(np.diff(sample) == 1), "the samples are not consecutive"
    return sample


def test_a_recording_holds_every_sample_and_the_configuration(lab: StagelabClient) -> None:
    started = lab.start_recording(RIG, max_duration=2.0, part_duration=0.5)
    assert started["status"] == "running" and started["channels"] == lab.rig(RIG)["channels"]
    done = wait_for(lambda: (r := lab.recording(started["id"]))["status"] != "running" and r, 20, "its end")
    assert done["status"] == "completed" and done["message"] == "max_duration"
    assert done["samples"] == 2 * RATE and done["gaps"] == [] and done["lost_samples"] == 0
    assert done["parts"] == 4
    table = pq.read_table(pa.BufferReader(lab.recording_data(started["id"])))
    sample = consecutive(table)
    assert sample.size == 2 * RATE and sample[0] == done["start_sample"]
    assert np.allclose(table.column("t").to_numpy(), sample / RATE)
    about = json.loads(table.schema.metadata[b"stagelab.recording"])
    assert about["rig_config"]["id"] == RIG and about["sample_rate"] == RATE
    assert about["controller"]["name"] == "mrzv" and about["controller"]["params"]
    assert about["plant"] == "piezo_cruciform" and about["units"][0] == "m"
    assert json.loads(table.schema.metadata[b"stagelab.status"])["gaps"] == []
    assert table.schema.field("control_u").metadata[b"unit"] == lab.rig(RIG)["input_units"][0].encode()
    audit = [a["command"] for a in lab._call("GET", f"/api/audit?rig={RIG}&limit=20")]
    assert "record" in audit and "record_stop" in audit


def test_a_recording_is_readable_while_it_runs_survives_a_trip_and_exports(
    lab: StagelabClient, server: RunningServer
) -> None:
    started = lab.start_recording(RIG, ["position", "error"], part_duration=0.25)
    with pytest.raises(ApiError) as busy:
        lab.start_recording(RIG)
    assert busy.value.status == 409
    folder = server.data_dir / "recordings" / f"recording-{started['id']:06d}"
    wait_for(lambda: len(list(folder.glob("part-*.parquet"))) >= 3, 10, "three parts")
    running = pq.read_table(folder)  # the parts written so far, while it records
    assert running.column_names == ["sample", "t", "position", "error"]
    consecutive(running)
    lab.estop(RIG)
    time.sleep(0.5)
    assert lab.recording(started["id"])["status"] == "running"
    lab.arm(RIG)
    time.sleep(0.3)
    done = lab.stop_recording(started["id"])
    assert done["status"] == "completed" and done["message"].startswith("stopped by")
    assert "trip" in [e["type"] for e in done["events"]] and done["gaps"] == []
    table = pq.read_table(pa.BufferReader(lab.recording_data(started["id"])))
    assert consecutive(table).size == done["samples"] > 0.75 * RATE
    csv = lab.recording_data(started["id"], "csv").decode().splitlines()
    assert csv[0] == "t [s],sample,position [m],error [m]" and len(csv) == done["samples"] + 1
    mat = scipy.io.loadmat(io.BytesIO(lab.recording_data(started["id"], "mat")))
    assert mat["position"].shape == (done["samples"], 1) and str(mat["units"]["error"][0, 0][0]) == "m"


def test_a_bad_recording_is_refused_naming_the_field(lab: StagelabClient) -> None:
    for body, field in (
        ({"channels": ["position", "nope"]}, ["body", "channels", 1]),
        ({"max_duration": 0.0}, ["body", "max_duration"]),
        ({"part_duration": 100.0}, ["body", "part_duration"]),
    ):
        response = lab._http.post(f"/api/rigs/{RIG}/recordings", json=body)
        assert response.status_code == 422 and response.json()["detail"][0]["loc"] == field, response.text


def test_a_killed_service_loses_no_complete_part(lab: StagelabClient, server: RunningServer) -> None:
    started = lab.start_recording(RIG, part_duration=0.2)
    folder = server.data_dir / "recordings" / f"recording-{started['id']:06d}"
    wait_for(lambda: len(list(folder.glob("part-*.parquet"))) >= 4, 10, "four parts")
    os.kill(server.process.pid, signal.SIGKILL)
    server.process.wait(10)
    table = pq.read_table(folder)
    assert consecutive(table).size >= 4 * 0.2 * RATE
    assert json.loads(table.schema.metadata[b"stagelab.recording"])["rig"] == RIG
