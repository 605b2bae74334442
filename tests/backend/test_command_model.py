"""The command model of a live rig, against a real server (README, "Command model"): motion is refused
while tripped, a re-arm never moves the stage and is refused while its cause persists, a stuck sensor
trips, designs unstable at the rig's rate need ``force``, refusals name the field in the operator's
terms, retunes are serialized, the parameter history undoes and redoes, disturbances are bounded."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from typing import Any

import httpx
import numpy as np
import pytest

from backend.client import StagelabClient
from backend.rigs.config import RigConfig, load_rigs
from backend.rigs.simulated import SimulatedRig
from simulation.plants.base import FloatArray
from tests.backend.conftest import RunningServer
from tests.backend.helpers import wait_for

SOLENOID, PIEZO = "solenoid-x", "piezo-x"
REST = {SOLENOID: -0.65e-3, PIEZO: 0.0}
DEFAULT = {SOLENOID: ("mrzvb", 0.5e-6), PIEZO: ("mrzv", 0.5e-9)}  # backend/rigs/default_rigs.toml


@pytest.fixture(scope="module")
def server(module_server_factory: Callable[..., RunningServer]) -> RunningServer:
    """A server of this module's own: its tests trip, fault and retune the rigs."""
    return module_server_factory()


@pytest.fixture
def lab(server: RunningServer) -> Iterator[StagelabClient]:
    """A client; after the test both rigs are back at their start (see :func:`_restore`)."""
    with StagelabClient(server.base_url, server.token) as client:
        yield client
        for rig_id in DEFAULT:
            _restore(client, rig_id)


def _call(server: RunningServer, method: str, path: str, body: Any = None) -> httpx.Response:
    headers = {"Authorization": f"Bearer {server.token}"}
    return httpx.request(method, f"{server.base_url}{path}", json=body, headers=headers, timeout=30.0)


def _error(response: httpx.Response, code: int) -> dict[str, Any]:
    assert response.status_code == code, response.text
    error: dict[str, Any] = response.json()["detail"][0]
    return error


def _restore(lab: StagelabClient, rig_id: str) -> None:
    """Back to the rig's start: no fault, real time, its sensor noise, disarmed with its default
    controller at rest."""
    controller, noise = DEFAULT[rig_id]
    lab.time_scale(rig_id, 1.0)
    lab.disturbance(rig_id, noise_std=noise)
    wait_for(lambda: not lab.rig(rig_id)["faults"], 10.0, "the faults to clear")
    if lab.rig(rig_id)["trip"] is not None:
        lab.arm(rig_id, force=True)
    lab.set_controller(rig_id, controller, force=True)
    lab.setpoint(rig_id, REST[rig_id])
    lo, hi = lab.rig(rig_id)["travel"]
    wait_for(
        lambda: abs(lab.rig(rig_id)["position"] - REST[rig_id]) < 0.02 * (hi - lo), 10.0, "the rest position"
    )
    lab.disarm(rig_id)  # at rest: a disarm in flight would let the plunger coast into an end stop


def _positions(lab: StagelabClient, rig_id: str, seconds: float) -> np.ndarray:
    with lab.stream(rig_id) as stream:
        frames = [stream.next_frame(10.0)]
        while frames[-1].times()[-1] - frames[0].times()[0] < seconds:
            frames.append(stream.next_frame(10.0))
    return np.concatenate([f.column(0) for f in frames])


def test_motion_commands_are_refused_while_tripped(server: RunningServer, lab: StagelabClient) -> None:
    lab.arm(PIEZO)
    lab.estop(PIEZO)
    before = lab.rig(PIEZO)
    captures = len(lab.captures(PIEZO))
    for method, path, body in (
        ("POST", "setpoint", {"position": 2e-6}),
        ("POST", "trigger", None),
        ("PUT", "controller", {"name": "pi", "params": {}}),
    ):
        error = _error(_call(server, method, f"/api/rigs/{PIEZO}/{path}", body), 409)
        assert error["loc"] == ["body", "trip"] and error["ctx"] == {"cause": "estop"}
        assert "tripped (estop: e-stop)" in error["msg"]
    after = lab.rig(PIEZO)
    assert after["setpoint"] == before["setpoint"] and after["controller"] == before["controller"]
    assert len(lab.captures(PIEZO)) == captures


def test_a_rearm_never_moves_the_stage(lab: StagelabClient) -> None:
    rig_id, target = PIEZO, 3e-6
    lab.arm(rig_id)
    lab.setpoint(rig_id, target)
    wait_for(lambda: abs(lab.rig(rig_id)["position"] - target) < 0.05 * abs(target - REST[rig_id]), 10.0)
    lab.estop(rig_id)  # the safe output: the piezo relaxes to 0
    away = abs(target - REST[rig_id])
    wait_for(lambda: np.ptp(_positions(lab, rig_id, 0.1)) < 0.01 * away, 20.0, "the stage to rest")
    record = lab.arm(rig_id)
    held = record["new"]["setpoint"]
    assert record["old"]["setpoint"] == target and abs(held - target) > 0.8 * away
    assert lab.rig(rig_id)["setpoint"] == held
    moved = _positions(lab, rig_id, 0.5)
    noise = lab.rig(rig_id)["noise_std"]
    assert np.max(np.abs(moved - held)) < 0.01 * away + 10 * noise, (held, moved.min(), moved.max())


@pytest.mark.parametrize(("rig_id", "kind"), [(SOLENOID, "converter_timeout"), (PIEZO, "sensor_nan")])
def test_a_rearm_is_refused_while_the_cause_persists(
    server: RunningServer, lab: StagelabClient, rig_id: str, kind: str
) -> None:
    lab.arm(rig_id)
    lab.fault(rig_id, kind, 1.5)
    trip = wait_for(lambda: lab.rig(rig_id)["trip"], 10.0, "the trip")
    assert trip["cause"] == kind
    error = _error(_call(server, "POST", f"/api/rigs/{rig_id}/arm"), 409)
    assert error["loc"] == ["body", "trip"] and error["ctx"] == {"cause": kind}
    assert error["msg"].startswith(f"arm refused while the cause persists: {kind}: ")
    status = lab.rig(rig_id)
    assert not status["armed"] and status["trip"]["cause"] == kind
    assert status["outputs"] == [0.0] * len(status["outputs"])
    wait_for(lambda: not lab.rig(rig_id)["faults"], 10.0, "the fault to end")
    assert lab.arm(rig_id)["new"]["armed"] is True


def test_a_healthy_noiseless_solenoid_held_by_friction_does_not_trip(lab: StagelabClient) -> None:
    lab.disturbance(SOLENOID, noise_std=0.0)
    lab.arm(SOLENOID)
    for target in (0.3e-3, -0.2e-3):
        lab.setpoint(SOLENOID, target)
        positions = _positions(lab, SOLENOID, 1.0)
        # held by Coulomb friction the noiseless reading is exactly constant for far longer than the
        # window while the rig stays armed
        still = np.flatnonzero(np.diff(positions) != 0)
        assert positions.size - 1 - still[-1] > 2 * lab.rig(SOLENOID)["stuck_check"]["window"] * 1e4
        assert lab.rig(SOLENOID)["armed"], lab.rig(SOLENOID)["trip"]


@pytest.mark.parametrize("rig_id", [SOLENOID, PIEZO])
def test_a_stuck_sensor_at_rest_trips_once_its_noise_should_have_moved_it(
    lab: StagelabClient, rig_id: str
) -> None:
    lab.arm(rig_id)
    status = lab.rig(rig_id)
    since = lab.fault(rig_id, "sensor_stuck", 1.5)["sample"]
    trip = wait_for(lambda: lab.rig(rig_id)["trip"], 20.0, "the trip")
    assert trip["cause"] == "sensor_stuck" and "its noise should have moved it" in trip["reason"], trip
    quiet = status["stuck_check"]["quiet"]  # a healthy reading repeats this long with a chance below 1e-12
    assert 0 <= trip["sample"] - since <= round(quiet * status["sample_rate"]), (
        trip,
        since,
        status["stuck_check"],
    )


@pytest.mark.parametrize("rig_id", [SOLENOID, PIEZO])
def test_a_stuck_sensor_under_a_step_trips_within_its_window(lab: StagelabClient, rig_id: str) -> None:
    lab.disturbance(rig_id, noise_std=0.0)  # a noiseless sensor: only the outputs' motion tells
    lab.arm(rig_id)
    status = lab.rig(rig_id)
    lab.fault(rig_id, "sensor_stuck", 1.5)
    step = lab.setpoint(rig_id, REST[rig_id] + 0.5 * (status["travel"][1] - REST[rig_id]))
    trip = wait_for(lambda: lab.rig(rig_id)["trip"], 20.0, "the trip")
    assert trip["cause"] == "sensor_stuck" and "the outputs moved" in trip["reason"], trip
    window = status["stuck_check"]["window"]
    assert 0 <= trip["sample"] - step["sample"] <= round(window * status["sample_rate"]), (trip, step)


def _stuck_under_a_step(rig_id: str, window: float | None = None) -> tuple[SimulatedRig, FloatArray]:
    """A rig of its own (no loop thread: its blocks run here) with a noiseless sensor, armed, its sensor
    stuck, stepped; its samples until one block after the trip (at most 2 s)."""
    config = next(c for c in load_rigs() if c.id == rig_id)
    assert isinstance(config, RigConfig)
    if window is not None:
        config = config.model_copy(update={"stuck": config.stuck.model_copy(update={"window": window})})
    rig = SimulatedRig(config)
    rig.set_disturbance({"noise_std": 0.0}, "test")
    rig.arm("test")
    rig.inject_fault("sensor_stuck", 1.5, "test")
    rig.set_setpoint(REST[rig_id] + 0.5 * (config.travel[1] - REST[rig_id]), "test")
    blocks = [rig._run_block()[1]]
    while rig.status()["trip"] is None and len(blocks) < 200:
        blocks.append(rig._run_block()[1])
    blocks.append(rig._run_block()[1])
    return rig, np.vstack(blocks)


@pytest.mark.parametrize(("rig_id", "window"), [(SOLENOID, 0.0205), (PIEZO, None)])
def test_a_stuck_sensor_makes_the_outputs_safe_from_the_next_sample(
    rig_id: str, window: float | None
) -> None:
    # issue 10: the check named the sample it fired at, but the outputs went safe only at the end of its block
    # (the solenoid's window of 205 samples ends within a block: its default, 2000, ends with one)
    rig, samples = _stuck_under_a_step(rig_id, window)
    trip = rig.status()["trip"]
    assert trip is not None and trip["cause"] == "sensor_stuck", trip
    k = trip["sample"] - (rig.samples - samples.shape[0])  # the trip's row
    control = [i for i, name in enumerate(rig.channels) if name.startswith("control_")]
    assert k % rig.block_samples != rig.block_samples - 1, "a trip at a block's end would not tell"
    assert np.any(samples[k, control] != rig.safe)  # driven up to the sample the check fired at
    assert np.all(samples[k + 1 :, control] == rig.safe)  # and safe from the next one
    # up to it, the samples are those of the same rig without the check (the block ran again exactly)
    _, unchecked = _stuck_under_a_step(rig_id, window=0.0)
    assert np.array_equal(samples[: k + 1], unchecked[: k + 1])
    assert np.any(unchecked[k + 1 : k + 10, control] != rig.safe)


def test_arming_or_tuning_into_a_design_unstable_at_the_rate_needs_force(
    server: RunningServer, lab: StagelabClient
) -> None:
    unstable = {"k": 11250.0}  # zvb: stable on (4.39) in continuous time, |z| = 1.00002 at 10 kHz
    lab.set_controller(SOLENOID, "zvb", unstable)  # disarmed: accepted, as the status shows
    assert lab.rig(SOLENOID)["stability"]["sampled_stable"] is False
    error = _error(_call(server, "POST", f"/api/rigs/{SOLENOID}/arm"), 409)
    assert error["loc"] == ["body", "controller"]
    assert "zvb is unstable at the rig's 10000 Hz" in error["msg"] and "1.00002" in error["msg"]
    assert not lab.rig(SOLENOID)["armed"]
    forced = _call(server, "POST", f"/api/rigs/{SOLENOID}/arm", {"force": True}).json()
    assert forced["forced"] is True and lab.rig(SOLENOID)["armed"]
    assert lab.patch_params(SOLENOID, {"k": 7500.0})["forced"] is False
    error = _error(
        _call(server, "PATCH", f"/api/rigs/{SOLENOID}/controller/params", {"params": unstable}), 409
    )
    assert error["loc"] == ["body", "controller"] and lab.rig(SOLENOID)["controller"]["params"]["k"] == 7500.0
    switch = {"name": "zvb", "params": unstable}
    assert _error(_call(server, "PUT", f"/api/rigs/{SOLENOID}/controller", switch), 409)["loc"] == [
        "body",
        "controller",
    ]
    assert lab.patch_params(SOLENOID, unstable, force=True)["forced"] is True
    assert lab.rig(SOLENOID)["controller"]["params"]["k"] == 11250.0

    def audited() -> list[dict[str, Any]] | None:
        rows: list[dict[str, Any]] = _call(server, "GET", f"/api/audit?rig={SOLENOID}&limit=20").json()
        latest = rows[0]
        return rows if latest["command"] == "parameters" and latest["new"]["params"]["k"] == 11250.0 else None

    audit = wait_for(audited, what="the forced retune in the audit log")
    retunes = [r["forced"] for r in audit if r["command"] == "parameters"]
    assert retunes[:2] == [True, False]  # the override is an audit column: k = 11250 forced, 7500 not
    assert next(r for r in audit if r["command"] == "arm")["forced"] is True


def test_a_refused_retune_names_the_field_changed_in_its_terms(
    server: RunningServer, lab: StagelabClient
) -> None:
    lab.set_controller(SOLENOID, "zvb", {})
    path = f"/api/rigs/{SOLENOID}/controller/params"
    error = _error(_call(server, "PATCH", path, {"params": {"k": 19350.0}}), 422)
    assert error["loc"] == ["body", "params", "k"] and "zeta" not in error["msg"]
    assert "with bal = 4 V" in error["msg"] and "only K from 1092 to 1.148e+04 V/m" in error["msg"]
    error = _error(_call(server, "PATCH", path, {"params": {"bal": 9.0}}), 422)
    assert error["loc"] == ["body", "params", "bal"] and "with bal = 9 V" in error["msg"]
    assert _error(_call(server, "PATCH", path, {"params": {"k": -19350.0}}), 422)["loc"] == [
        "body",
        "params",
        "k",
    ]
    assert lab.rig(SOLENOID)["controller"]["params"]["k"] == 7500.0
    # the catalog's JSON Schema tells the truth about the sign
    schema = lab.catalog()["plants"]["dual_solenoid"]["controllers"]["zvb"]["schema"]["properties"]
    assert schema["k"]["exclusiveMinimum"] == 0.0 and schema["bal"]["exclusiveMinimum"] == 0.0


def test_concurrent_retunes_of_different_parameters_are_all_applied(server: RunningServer) -> None:
    values = {"bal": 4.1, "k": 7400.0, "k_mo": 0.85, "k_mp": 0.25}
    for round_ in range(3):
        wanted = {key: value * (1 + 0.01 * round_) for key, value in values.items()}
        barrier = threading.Barrier(len(wanted))
        codes: list[int] = []

        def retune(
            key: str, value: float, barrier: threading.Barrier = barrier, codes: list[int] = codes
        ) -> None:
            barrier.wait()
            codes.append(
                _call(
                    server, "PATCH", f"/api/rigs/{SOLENOID}/controller/params", {"params": {key: value}}
                ).status_code
            )

        threads = [threading.Thread(target=retune, args=item) for item in wanted.items()]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert codes == [200] * len(wanted)
        with StagelabClient(server.base_url, server.token) as lab:
            params = lab.rig(SOLENOID)["controller"]["params"]
        assert {key: params[key] for key in wanted} == wanted


def test_concurrent_retunes_on_a_rig_in_its_own_thread_are_all_applied() -> None:
    config = next(c for c in load_rigs() if c.id == SOLENOID)
    assert isinstance(config, RigConfig)
    rig = SimulatedRig(config)
    rig.start()
    try:
        wait_for(rig.ready.is_set, 60.0, "the loop")
        for round_ in range(3):
            wanted = {
                "bal": 4.1 + 0.01 * round_,
                "k": 7400.0 + round_,
                "k_mo": 0.85,
                "k_mp": 0.25 + 0.01 * round_,
            }
            barrier = threading.Barrier(len(wanted))

            def retune(key: str, value: float, barrier: threading.Barrier = barrier) -> None:
                barrier.wait()
                rig.patch_params({key: value}, "test")

            threads = [threading.Thread(target=retune, args=item) for item in wanted.items()]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            assert {key: rig.controller_params[key] for key in wanted} == wanted
    finally:
        rig.stop()


def test_undo_and_redo_walk_the_parameter_history(server: RunningServer, lab: StagelabClient) -> None:
    lab.set_controller(SOLENOID, "mrzvb", {})
    start = lab.rig(SOLENOID)["param_history"]
    for k_mp in (0.1, 0.2, 0.3):
        lab.patch_params(SOLENOID, {"k_mp": k_mp})

    def k_mp_now() -> float:
        return float(lab.rig(SOLENOID)["controller"]["params"]["k_mp"])

    assert lab.rig(SOLENOID)["param_history"] == {"undo": start["undo"] + 3, "redo": 0}
    lab.undo_params(SOLENOID)
    assert k_mp_now() == 0.2 and lab.rig(SOLENOID)["previous_params"]["k_mp"] == 0.1
    lab.undo_params(SOLENOID)
    assert k_mp_now() == 0.1 and lab.rig(SOLENOID)["param_history"]["redo"] == 2
    assert lab.redo_params(SOLENOID)["new"]["params"]["k_mp"] == 0.2
    lab.redo_params(SOLENOID)
    assert k_mp_now() == 0.3
    error = _error(_call(server, "POST", f"/api/rigs/{SOLENOID}/controller/redo"), 409)
    assert error["loc"] == ["body", "history"] and error["msg"] == "there is nothing to redo"
    lab.undo_params(SOLENOID)
    lab.patch_params(SOLENOID, {"k_mp": 0.15})  # a new change drops what could be redone
    assert lab.rig(SOLENOID)["param_history"]["redo"] == 0


@pytest.mark.parametrize(
    ("body", "loc"),
    [
        ({"noise_std": 1e300}, ["body", "noise_std"]),
        ({"noise_std": 0.01}, ["body", "noise_std"]),  # beyond the 3 mm travel span
        ({"plant": {"coulomb": 1e300}}, ["body", "plant", "coulomb"]),
        ({"plant": {"viscous": -1.0}}, ["body", "plant", "viscous"]),
    ],
)
def test_disturbances_have_physical_bounds(
    server: RunningServer, lab: StagelabClient, body: dict[str, Any], loc: list[str]
) -> None:
    before = lab.rig(SOLENOID)
    assert _error(_call(server, "POST", f"/api/rigs/{SOLENOID}/disturbances", body), 422)["loc"] == loc
    after = lab.rig(SOLENOID)
    assert after["noise_std"] == before["noise_std"] and after["plant_params"] == before["plant_params"]


@pytest.mark.parametrize(
    ("method", "path", "body", "loc"),
    [
        ("PUT", "time_scale", {"time_scale": 0.5}, ["body", "time_scale"]),  # faster than real time
        ("PUT", "time_scale", {"time_scale": 1001.0}, ["body", "time_scale"]),
        ("POST", "faults", {"kind": "sensor_nan", "duration": 3601.0}, ["body", "duration"]),
        ("POST", "faults", {"kind": "sensor_nan", "duration": -1.0}, ["body", "duration"]),
        ("POST", "disturbances", {"noise_std": 1e-3}, ["body", "noise_std"]),  # beyond the 10 um span
        ("POST", "disturbances", {"plant": {"omega_1": 1e300}}, ["body", "plant", "omega_1"]),
    ],
)
def test_time_scale_faults_and_piezo_disturbances_have_physical_bounds(
    server: RunningServer,
    lab: StagelabClient,
    method: str,
    path: str,
    body: dict[str, Any],
    loc: list[str],
) -> None:
    before = lab.rig(PIEZO)
    assert _error(_call(server, method, f"/api/rigs/{PIEZO}/{path}", body), 422)["loc"] == loc
    after = lab.rig(PIEZO)
    for key in ("noise_std", "plant_params", "time_scale", "faults"):
        assert after[key] == before[key], key


def test_undo_or_redo_that_would_switch_is_refused_while_tripped(
    server: RunningServer, lab: StagelabClient
) -> None:
    lab.set_controller(PIEZO, "pi", {})
    lab.arm(PIEZO)
    lab.estop(PIEZO)
    error = _error(_call(server, "POST", f"/api/rigs/{PIEZO}/controller/undo"), 409)  # back to mrzv
    assert error["loc"] == ["body", "trip"] and error["ctx"] == {"cause": "estop"}
    assert lab.rig(PIEZO)["controller"]["name"] == "pi"
    lab.patch_params(PIEZO, {"kp": 0.2})  # a retune is still taken while tripped, and so is its undo
    assert lab.undo_params(PIEZO)["new"]["name"] == "pi"


def test_motion_commands_over_the_stream_are_refused_while_tripped(lab: StagelabClient) -> None:
    lab.arm(PIEZO)
    lab.estop(PIEZO)
    before = lab.rig(PIEZO)
    with lab.stream(PIEZO, decimation=100) as stream:
        for command, args in (
            ("setpoint", {"position": 2e-6}),
            ("trigger", {}),
            ("controller", {"name": "pi", "params": {}}),
        ):
            reply = stream.send_command(command, **args)
            assert reply["ok"] is False and reply["error"]["field"] == "trip", (command, reply)
            assert "tripped (estop: e-stop)" in reply["error"]["message"]
    after = lab.rig(PIEZO)
    assert after["setpoint"] == before["setpoint"] and after["controller"] == before["controller"]


def test_a_refusal_by_the_rig_state_is_a_409_on_the_experiment_route_too(
    server: RunningServer, lab: StagelabClient
) -> None:
    lab.arm(SOLENOID)
    spec = {"controller": {"name": "zvb", "params": {"k": 11250.0}}, "setpoints": [0.3e-3], "repeats": 1}
    error = _error(_call(server, "POST", f"/api/rigs/{SOLENOID}/experiments", spec), 409)
    assert error["loc"] == ["body", "controller"] and "unstable" in error["msg"]  # checked before any motion
