"""The service running the hardware layer's rigs, against real parts: a real uvicorn server whose
configuration lists hardware rig files, a Station on the simulated DAQ at the thesis's 500 Hz, and a
target-link rig talking to ``stagelab emulate-target`` in a separate process over loopback TCP."""

from __future__ import annotations

import contextlib
import itertools
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from importlib import resources
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from backend.client import ApiError, Event, Frame, StagelabClient
from backend.rigs.build import build_rig
from backend.rigs.config import ConfigError, HardwareRigConfig, RigConfig, load_rigs, parse_rigs
from backend.rigs.rig import BlockData, CommandError
from backend.rigs.station_rig import StationRig
from backend.rigs.target_rig import TargetRig
from hardware.link import protocol as p
from hardware.link.emulator import stop_process
from hardware.link.host import Record
from hardware.rigfile import load_rig
from hardware.simdaq import SimulatedDaq
from tests.backend.conftest import RunningServer
from tests.hardware.fake_nidaqmx import FakeNidaqmx

from .helpers import wait_for

READY_TIMEOUT = 300.0  # s: a fresh emulator compiles the simulation kernels before it is ready
CHANNELS = ["position", "command", "model_position", "error"]


def _client(server: RunningServer) -> StagelabClient:
    return StagelabClient(server.base_url, server.token)


def _contiguous(frames: list[Frame]) -> None:
    for a, b in itertools.pairwise(frames):
        assert b.header.first == a.header.first + a.header.samples, (a.header, b.header)


def _post(server: RunningServer, path: str, body: Any = None) -> httpx.Response:
    headers = {"Authorization": f"Bearer {server.token}"}
    return httpx.post(f"{server.base_url}{path}", json=body, headers=headers, timeout=30.0)


# ---- one configuration -----------------------------------------------------------------------------------


def test_a_hardware_entry_takes_its_defaults_from_the_rig_file_and_overrides_io_and_address() -> None:
    piezo, solenoid = parse_rigs(
        '[[rigs]]\nfile = "thesis-piezo"\naddress = "tcp://127.0.0.1:7801"\n\n'
        '[[rigs]]\nfile = "thesis-solenoid"\nio = "simulated"\nid = "sol"\n'
    )
    assert isinstance(piezo, HardwareRigConfig) and isinstance(solenoid, HardwareRigConfig)
    assert piezo.id == "thesis-piezo" and piezo.travel == (-10e-6, 10e-6) and piezo.io_kind == "target"
    assert piezo.rig.io.target.address == "tcp://127.0.0.1:7801"
    assert solenoid.id == solenoid.rig.id == "sol" and solenoid.io_kind == "simulated"
    assert solenoid.initial_position == -0.65e-3 and solenoid.rig.sample_rate == 500.0


def test_the_default_rigs_share_the_rig_files_plants() -> None:
    defaults = {c.id: c for c in load_rigs()}
    for rig_id, file in (("piezo-x", "thesis-piezo"), ("solenoid-x", "thesis-solenoid")):
        config = defaults[rig_id]
        assert isinstance(config, RigConfig) and config.plant == load_rig(file).plant
    assert defaults["piezo-x"].plant.params == {"zeta_2": 0.05, "gain_1": 0.7692, "gain_2": 0.2309}


@pytest.mark.parametrize(
    ("entry", "key"),
    [
        ('file = "no-such-rig"', "rigs[0].file: "),
        ('file = "thesis-solenoid"\nio = "labview"', "rigs[thesis-solenoid].io: "),
        ('file = "thesis-solenoid"\nspeed = 2', "rigs[thesis-solenoid].speed: "),
        ('file = "thesis-piezo"\naddress = "udp://x"', "rigs[thesis-piezo].address: "),
        ('file = "thesis-piezo"\ntravel = [1e-6, -1e-6]', "rigs[thesis-piezo].travel: "),
        (
            'id = "a"\nsample_rate = 1e3\ntravel = [-1e-3, 1e-3]\nsafe_outputs = [0.0]\n'
            'plant = { rig = "no-such-rig" }\ncontroller = { name = "mrc" }',
            "rigs[a].plant.rig: no-such-rig: cannot read",
        ),
    ],
)
def test_a_bad_hardware_entry_names_the_key(entry: str, key: str) -> None:
    with pytest.raises(ConfigError) as e:
        parse_rigs(f"[[rigs]]\n{entry}\n", "rigs.toml")
    assert str(e.value).startswith(f"rigs.toml: {key}"), str(e.value)


def test_a_bad_rig_file_is_named_with_its_entry(tmp_path: Path) -> None:
    solenoid = resources.files("hardware.rigs").joinpath("thesis-solenoid.toml").read_text()
    (tmp_path / "mine.toml").write_text(solenoid.replace("clamp = [0.0, 10.0]", "clamp = [10.0, 0.0]", 1))
    (tmp_path / "rigs.toml").write_text('[[rigs]]\nid = "mine"\nfile = "mine.toml"\n')
    with pytest.raises(ConfigError, match=r"rigs\[mine\]\.file: .*mine\.toml: outputs\[u1\]\.clamp: "):
        load_rigs(tmp_path / "rigs.toml")


# ---- the loop thread of a Station rig, in this process ---------------------------------------------------


def _station_rig(entry: str) -> StationRig:
    rig = build_rig(parse_rigs(f"[[rigs]]\n{entry}\n")[0])
    assert isinstance(rig, StationRig)
    return rig


def test_a_software_timed_card_paces_every_sample_and_a_failing_read_trips_without_ending_the_loop(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    fake = FakeNidaqmx()
    monkeypatch.setitem(sys.modules, "nidaqmx", fake.module)
    monkeypatch.setitem(sys.modules, "nidaqmx.constants", fake.constants)
    fake.readings.extend([3.0] * 400)  # V: the Fotonic near mid-travel, 0.8 s at 500 Hz
    rig = _station_rig('file = "thesis-solenoid"')  # the file's own I/O: NI-DAQmx, software-timed
    blocks: list[BlockData] = []
    rig.subscribe(blocks.append)
    rig.start()
    try:
        wait_for(lambda: rig.samples >= 50, 10.0, "50 samples")
        t0, tick0, n0 = time.monotonic(), _tick(rig), rig.samples
        wait_for(lambda: rig.samples >= 250, 10.0, "250 samples")
        elapsed = time.monotonic() - t0
        status = rig.status()
        assert status["simulated"] is False and status["io"]["kind"] == "nidaqmx"
        # io.wait paces the samples: its ticks follow the wall clock at 500 Hz (late ones are skipped)
        assert 400.0 < (_tick(rig) - tick0) / elapsed < 600.0
        assert (rig.samples - n0) / elapsed < 600.0
        writes = [c for c in fake.calls if c[0] == "stagelab-ao.write"]
        assert writes and all(c[1] == ([0.0, 0.0],) for c in writes)  # disarmed: safe outputs
        trip = wait_for(lambda: rig.trip, 10.0, "the read to fail once the readings run out")
        assert trip["cause"] == "io_error" and "read" in trip["reason"]
        blocks_then, samples_then = rig.stats.blocks, rig.samples
        time.sleep(0.3)
        assert rig.running and rig.samples == samples_then
        assert rig.stats.blocks - blocks_then < 60  # paced at 100 blocks/s while the card fails
        fake.readings.extend([3.0] * 100_000)
        wait_for(lambda: rig.samples > samples_then + 20, 10.0, "the loop to read again")
        assert rig.trip is not None and rig.trip["cause"] == "io_error"  # latched
        _contiguous_blocks(blocks)
    finally:
        rig.stop()
    last_write = [c for c in fake.calls if c[0] == "stagelab-ao.write"][-1]
    assert last_write[1] == ([0.0, 0.0],) and fake.calls[-1] == ("stagelab-ao.close", (), {})


def _tick(rig: StationRig) -> int:
    last = rig.station.last
    assert last is not None
    return last.index


def _contiguous_blocks(blocks: list[BlockData]) -> None:
    filled = [b for b in blocks if b.data.shape[0]]
    for a, b in itertools.pairwise(filled):
        assert b.first == a.first + a.data.shape[0]


def test_a_blocked_loop_thread_is_tripped_by_the_watchdog() -> None:
    rig = _station_rig('file = "example-stage"')  # simulated I/O, stall_timeout 0.2 s
    rig.start()
    try:
        wait_for(lambda: rig.status()["loop"]["watchdog"]["running"], 10.0, "the watchdog")
        rig.arm("test")
        assert rig.armed
        daq = rig.station.io
        assert isinstance(daq, SimulatedDaq)
        daq.stall(0.6)  # the next read blocks the loop thread for 0.6 s
        trip = wait_for(lambda: rig.trip, 5.0, "the watchdog's trip")
        assert trip["cause"] == "loop_stall" and rig.status()["loop"]["watchdog"]["expired"]
        assert list(daq.written) == [0.0]  # the watchdog thread wrote the safe output
        wait_for(lambda: not rig.status()["loop"]["watchdog"]["expired"], 5.0, "the loop to run again")
        with pytest.raises(CommandError):
            rig.set_time_scale(2.0, "test")
        rig.arm("test")  # the loop runs again: the explicit arm clears the trip
        assert rig.trip is None and rig.armed
    finally:
        rig.stop()


def test_a_target_backlog_and_a_telemetry_gap_keep_the_blocks_contiguous_and_the_capture_whole() -> None:
    rig = build_rig(parse_rigs('[[rigs]]\nfile = "thesis-piezo"\n')[0])  # not started: no link needed
    assert isinstance(rig, TargetRig)
    rig.link.set_setpoint = lambda position: None  # type: ignore[method-assign]

    def record(k: int, position: float) -> Record:
        out, inp = np.zeros(1), np.array([position / 2.5e-6])
        return Record(10 * k, position, 1e-6, 1e-6, out, inp, p.FLAG_ARMED)

    for k in range(50):
        rig._on_record(record(k, 0.0))
    rig.step_block()
    rig.set_setpoint(1e-6, "test")  # trigger at record 50
    for k in range(50, 1000):  # a second's backlog, e.g. while the loop waited for an ACK ...
        rig._on_record(record(k, 1e-6 * (1 - np.exp(-(k - 50) / 20))))
    for k in range(1005, 1100):  # ... then five records lost on the way
        rig._on_record(record(k, 1e-6))
    blocks = [rig.step_block() for _ in range(80)]
    assert max(b.data.shape[0] for b in blocks) == 2 * rig.block_samples
    filled = [b for b in blocks if b.data.shape[0]]
    gaps = [b.first - (a.first + a.data.shape[0]) for a, b in itertools.pairwise(filled)]
    assert gaps.count(5) == 1 and set(gaps) == {0, 5}
    (capture,) = rig.captures
    assert capture.trigger == 50 and capture.start == 30 and capture.data.shape[0] == 220
    assert capture.metrics["settling_time"] is not None and rig.armed


# ---- a Station on the simulated DAQ --------------------------------------------------------------------


@pytest.fixture(scope="module")
def daq_server(
    module_server_factory: Callable[..., RunningServer], tmp_path_factory: pytest.TempPathFactory
) -> RunningServer:
    """Three hardware rigs on simulated I/O: the thesis's solenoid file at its 500 Hz, a user's copy of
    it (a path) whose sensor is valid only up to about +0.9 mm, and the example stage at 2 kHz."""
    folder = tmp_path_factory.mktemp("hardware-rigs")
    solenoid = resources.files("hardware.rigs").joinpath("thesis-solenoid.toml").read_text()
    narrow = solenoid.replace('id = "thesis-solenoid"', 'id = "narrow-sensor"')
    (folder / "narrow.toml").write_text(narrow.replace("valid = [1.2, 5.0]", "valid = [1.2, 4.0]"))
    config = folder / "rigs.toml"
    config.write_text(
        '[[rigs]]\nfile = "thesis-solenoid"\nio = "simulated"\nid = "solenoid-daq"\n\n'
        '[[rigs]]\nfile = "narrow.toml"\nio = "simulated"\n\n[[rigs]]\nfile = "example-stage"\n'
    )
    return module_server_factory(STAGELAB_CONFIG=str(config))


def test_a_hardware_rig_refuses_an_identification_it_cannot_play(daq_server: RunningServer) -> None:
    spec = {
        "excitation": {"kind": "multisine", "amplitude": 1e-5, "f_min": 2.0, "f_max": 50.0, "duration": 4.0}
    }
    with _client(daq_server) as lab:
        with pytest.raises(ApiError) as info:
            lab.identify("solenoid-daq", spec)
        assert info.value.status == 503 and info.value.detail[0]["loc"] == ["body", "rig"]
        assert "cannot play an excitation" in info.value.detail[0]["msg"]
        assert lab.rig("solenoid-daq")["armed"] is False  # nothing moved


def test_hardware_rigs_are_listed_with_their_io(daq_server: RunningServer) -> None:
    with _client(daq_server) as lab:
        rigs = {r["id"]: r for r in lab.rigs()}
    assert sorted(rigs) == ["example-stage", "narrow-sensor", "solenoid-daq"]
    rig = rigs["solenoid-daq"]
    assert rig["simulated"] is True and rig["io"] == {
        "kind": "simulated",
        "file": "thesis-solenoid",
        "rate": 500.0,
    }
    assert rig["sample_rate"] == 500.0 and rig["block_samples"] == 5 and rig["plant"] == "dual_solenoid"
    assert rig["channels"] == [*CHANNELS, "control_u1", "control_u2"]
    assert rig["travel"] == [-1.6e-3, 1.6e-3] and rig["controller"]["name"] == "mrzvb"
    assert rig["interlocks"]["tripped"] is False and rig["loop"]["watchdog"]["timeout"] == 0.1


def test_arm_and_setpoint_move_the_stage_with_contiguous_frames_and_a_capture(
    daq_server: RunningServer,
) -> None:
    rig_id = "solenoid-daq"
    with _client(daq_server) as lab, lab.stream(rig_id) as stream:
        assert stream.channels == [*CHANNELS, "control_u1", "control_u2"] and stream.sample_rate == 500.0
        lab.arm(rig_id, force=True)  # the thesis's 500 Hz: MRZVB's sampled loop is unstable (|z| 1.0086)
        record = lab.setpoint(rig_id, 0.3e-3)
        assert record["command"] == "setpoint" and record["new"] == 0.3e-3
        frames: list[Frame] = []
        deadline = time.monotonic() + 30.0
        while sum(f.header.samples for f in frames) < 150 and time.monotonic() < deadline:
            item = stream.recv(5.0)
            if isinstance(item, Frame):
                frames.append(item)
        _contiguous(frames)
        assert all(f.samples.shape[1] == 6 for f in frames)
        moved = wait_for(
            lambda: (s := lab.rig(rig_id))["position"] is not None and s["position"] > 0.1e-3 and s,
            10.0,
            "the plunger to move towards 0.3 mm",
        )
        assert moved["armed"] and moved["trip"] is None
        capture = wait_for(
            lambda: next((c for c in lab.captures(rig_id) if c["trigger"] == record["sample"]), None),
            10.0,
            "the step's capture",
        )
        assert capture["metrics"]["settling_time"] is not None and capture["samples"] == 110
        full = lab.capture(rig_id, capture["id"])
        assert full["channels"] == [*CHANNELS, "control_u1", "control_u2"]
        lab.setpoint(rig_id, -0.65e-3)
        lab.disarm(rig_id)


def test_an_experiment_runs_on_a_hardware_rig(daq_server: RunningServer) -> None:
    controller = {"name": "mrzv", "params": {"k_mp": 2.0}}  # the file's default controller
    spec = {"controller": controller, "setpoints": [0.3e-3], "repeats": 2, "settle_time": 0.3}
    started = _post(daq_server, "/api/rigs/example-stage/experiments", {**spec, "initial_position": 0.0})
    assert started.status_code == 202, started.text
    url = f"{daq_server.base_url}/api/experiments/{started.json()['id']}"
    done = wait_for(
        lambda: (e := httpx.get(url, timeout=10.0).json())["status"] != "running" and e,
        60.0,
        "the experiment",
    )
    assert done["status"] == "completed", done["message"]
    assert [r["status"] for r in done["runs"]] == ["completed", "completed"]
    assert all(r["metrics"]["settling_time"] is not None for r in done["runs"])
    with _client(daq_server) as lab:
        lab.disarm("example-stage")


def test_simulation_only_commands_are_refused_naming_the_field(daq_server: RunningServer) -> None:
    fault = _post(daq_server, "/api/rigs/solenoid-daq/faults", {"kind": "sensor_nan", "duration": 0.1})
    assert fault.status_code == 409, fault.text
    (error,) = fault.json()["detail"]
    assert error["loc"] == ["body", "kind"] and "simulation library" in error["msg"]
    noise = _post(daq_server, "/api/rigs/solenoid-daq/disturbances", {"plant": {"coulomb": 1.0}})
    assert noise.status_code == 409 and noise.json()["detail"][0]["loc"] == ["body", "plant", "coulomb"]


def test_an_invalid_retune_is_refused_and_a_valid_one_applies(daq_server: RunningServer) -> None:
    with _client(daq_server) as lab:
        bad = httpx.patch(
            f"{daq_server.base_url}/api/rigs/solenoid-daq/controller/params",
            json={"params": {"k_mp": "fast"}},
            headers={"Authorization": f"Bearer {daq_server.token}"},
        )
        assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "params", "k_mp"]
        record = lab.patch_params("solenoid-daq", {"k_mp": 0.3})
        assert record["new"]["params"]["k_mp"] == 0.3
        assert lab.rig("solenoid-daq")["controller"]["params"]["k_mp"] == 0.3
        lab.undo_params("solenoid-daq")


def test_a_sensor_out_of_range_trips_latches_and_refuses_a_rearm(daq_server: RunningServer) -> None:
    rig_id = "narrow-sensor"
    with _client(daq_server) as lab, lab.stream(rig_id) as stream:
        lab.arm(rig_id, force=True)  # the thesis's 500 Hz: unstable when sampled
        lab.setpoint(rig_id, 1.2e-3)  # within the travel, beyond where the narrowed sensor is valid
        trip = wait_for(lambda: lab.rig(rig_id)["trip"], 10.0, "a trip")
        assert (
            trip["cause"] == "sensor_range"
            and trip["channel"] == "fotonic"
            and "outside [1.2, 4.0] V" in (trip["reason"])
        )
        event = wait_for(
            lambda: isinstance(e := stream.recv(5.0), Event) and e.get("event") == "trip" and e,
            10.0,
            "the event",
        )
        assert event["cause"] == "sensor_range"
        status = lab.rig(rig_id)
        assert not status["armed"] and status["outputs"] == [0.0, 0.0]
        assert status["interlocks"]["arm_refused_by"]["cause"] == "sensor_range"
        rearm = _post(daq_server, f"/api/rigs/{rig_id}/arm")
        assert rearm.status_code == 409 and rearm.json()["detail"][0]["loc"] == ["body", "trip"]
        assert "sensor_range" in rearm.json()["detail"][0]["msg"]
        assert lab.rig(rig_id)["trip"]["cause"] == "sensor_range"  # still latched


def test_an_estop_trips_at_once_and_an_explicit_arm_clears_it(daq_server: RunningServer) -> None:
    rig_id = "solenoid-daq"
    with _client(daq_server) as lab:
        lab.arm(rig_id, force=True)  # the thesis's 500 Hz: unstable when sampled
        record = lab.estop(rig_id)
        assert record["command"] == "estop"
        status = lab.rig(rig_id)
        assert status["trip"]["cause"] == "estop" and not status["armed"]
        assert status["interlocks"]["trip"]["cause"] == "estop"
        lab.arm(rig_id, force=True)
        assert lab.rig(rig_id)["trip"] is None
        lab.disarm(rig_id)
    log = daq_server.log()
    assert "Traceback" not in log, log


# ---- a target behind the link ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def emulator() -> Iterator[tuple[subprocess.Popen[bytes], str]]:
    """``stagelab emulate-target`` on a free loopback port: ``(process, tcp://HOST:PORT)``."""
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "backend.cli",
            "emulate-target",
            "--tcp",
            "127.0.0.1:0",
            "--loop-margin",
            "60",
            "--host-timeout",
            "2",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
    )
    try:
        assert proc.stdout is not None
        ready, _, _ = select.select([proc.stdout], [], [], READY_TIMEOUT)
        assert ready, "the emulator did not get ready"
        parts = proc.stdout.readline().decode().split()
        assert parts[:2] == ["READY", "tcp"], parts
        yield proc, f"tcp://{parts[2]}:{parts[3]}"
    finally:
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(signal.SIGCONT)
        stop_process(proc)


@pytest.fixture(scope="module")
def target_server(
    module_server_factory: Callable[..., RunningServer],
    tmp_path_factory: pytest.TempPathFactory,
    emulator: tuple[subprocess.Popen[bytes], str],
) -> RunningServer:
    """The thesis's piezo file, its target address pointed at the emulator."""
    config = tmp_path_factory.mktemp("target-rigs") / "rigs.toml"
    config.write_text(f'[[rigs]]\nfile = "thesis-piezo"\naddress = "{emulator[1]}"\ndisplay_unit = "um"\n')
    return module_server_factory(STAGELAB_CONFIG=str(config))


def test_target_rig_streams_telemetry_and_a_setpoint_round_trips(target_server: RunningServer) -> None:
    rig_id = "thesis-piezo"
    with _client(target_server) as lab, lab.stream(rig_id) as stream:
        status = lab.rig(rig_id)
        assert status["simulated"] is False and status["io"]["kind"] == "target"
        assert status["sample_rate"] == 1000.0 and status["link"]["alive"] is True
        assert stream.channels == [*CHANNELS, "control_u"]
        frames = [stream.next_frame(10.0) for _ in range(10)]
        assert sum(f.header.samples for f in frames) >= 10 and all(
            f.header.sample_rate == 1000.0 for f in frames
        )
        wait_for(lambda: _arm(lab, rig_id), 30.0, "the target to arm")
        record = lab.setpoint(rig_id, 1e-6)
        assert record["new"] == 1e-6
        reached = wait_for(
            lambda: (
                (s := lab.rig(rig_id))["position"] is not None and abs(s["position"] - 1e-6) < 0.1e-6 and s
            ),
            30.0,
            "the target to reach 1 um",
        )
        assert reached["armed"] and reached["setpoint"] == 1e-6
        command = wait_for(
            lambda: (f := stream.next_frame(10.0)) and abs(f.column(1)[-1] - 1e-6) < 1e-9 and f,
            10.0,
            "the shaped command to reach 1 um on the stream",
        )
        assert command.header.armed
        capture = wait_for(
            lambda: next((c for c in lab.captures(rig_id) if c["setpoint"] == 1e-6), None), 30.0, "a capture"
        )
        assert capture["metrics"]["settling_time"] is not None
        scaled = httpx.put(
            f"{target_server.base_url}/api/rigs/{rig_id}/time_scale",
            json={"time_scale": 2.0},
            headers={"Authorization": f"Bearer {target_server.token}"},
        )
        assert scaled.status_code == 409 and scaled.json()["detail"][0]["loc"] == ["body", "time_scale"]


def _arm(lab: StagelabClient, rig_id: str) -> bool:
    try:
        lab.arm(rig_id, force=True)  # the thesis's piezo design: unstable when sampled at the rig's rate
    except Exception:
        return False
    return True


def test_killing_the_target_trips_the_rig_with_the_link_cause(
    target_server: RunningServer, emulator: tuple[subprocess.Popen[bytes], str]
) -> None:
    rig_id = "thesis-piezo"
    proc, _ = emulator
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10.0)
    with _client(target_server) as lab:
        trip = wait_for(lambda: lab.rig(rig_id)["trip"], 10.0, "the link trip")
        assert trip["cause"] in ("link_closed", "link_timeout"), trip
        t0 = time.monotonic()
        rearm = _post(target_server, f"/api/rigs/{rig_id}/arm", {"force": True})
        assert time.monotonic() - t0 < 5.0
        assert rearm.status_code == 503 and "link" in rearm.json()["detail"][0]["msg"]  # the link is down
        status = lab.rig(rig_id)
        assert status["link"]["alive"] is False and not status["armed"]
        assert lab.health()["rigs"][rig_id]["running"] is True  # the loop thread survived
