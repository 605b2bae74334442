"""A live rig driven block by block (its loop thread would call step_block at the wall clock)."""

from __future__ import annotations

import numpy as np
import pytest

from backend.rigs.config import ConfigError, load_rigs, parse_rigs
from backend.rigs.rig import CommandError
from backend.rigs.simulated import SimulatedRig


def _rig(rig_id: str) -> SimulatedRig:
    return SimulatedRig(next(c for c in load_rigs() if c.id == rig_id))


def _blocks(rig: SimulatedRig, n: int) -> list[np.ndarray]:
    return [rig.step_block().data for _ in range(n)]


def test_cold_start_is_disarmed_with_safe_outputs() -> None:
    rig = _rig("solenoid-x")
    _blocks(rig, 3)
    assert not rig.armed
    assert np.all(rig.loop.outputs == 0.0)


@pytest.mark.parametrize(("rig_id", "target"), [("solenoid-x", 0.3e-3), ("piezo-x", 1e-6)])
def test_default_rigs_are_stable_with_their_default_controllers(rig_id: str, target: float) -> None:
    rig = _rig(rig_id)
    rig.arm("test")
    rig.set_setpoint(target, "test")
    _blocks(rig, 40)
    capture = rig.captures[-1]
    assert rig.trip is None
    assert capture.metrics["settling_time"] is not None
    assert abs(capture.metrics["steady_state_error"]) < 0.1 * abs(target - rig.config.initial_position)


def test_sensor_nan_trips_within_one_sample_and_latches() -> None:
    rig = _rig("piezo-x")
    rig.arm("test")
    _blocks(rig, 2)
    applied = rig.inject_fault("sensor_nan", 0.001, "test")["sample"]
    block = rig.step_block()
    assert rig.trip is not None and rig.trip["sample"] == applied
    # from the trip sample on the outputs are the safe ones, and no NaN leaves the rig
    u = block.data[:, 4]
    assert np.all(u[applied - block.first :] == 0.0)
    assert np.all(np.isfinite(block.data))
    _blocks(rig, 5)
    assert rig.trip is not None and not rig.armed  # latched after the fault cleared
    rig.arm("test")
    assert rig.trip is None and rig.armed


def test_converter_timeout_and_estop_trip_at_the_next_sample() -> None:
    for command in ("converter_timeout", "estop"):
        rig = _rig("solenoid-x")
        rig.arm("test")
        _blocks(rig, 2)
        record = rig.estop("test") if command == "estop" else rig.inject_fault(command, 0.01, "test")
        block = rig.step_block()
        assert rig.trip is not None and rig.trip["sample"] == record["sample"] == block.first
        assert np.all(block.data[:, 4:] == 0.0)


def test_invalid_retune_is_refused_and_the_old_parameters_stay() -> None:
    rig = _rig("solenoid-x")
    before = dict(rig.controller_params)
    with pytest.raises(CommandError) as err:
        rig.patch_params({"k_mp": "fast"}, "test")
    assert err.value.field == "params.k_mp"
    with pytest.raises(CommandError) as err:
        rig.patch_params({"no_such": 1.0}, "test")
    assert err.value.field == "params.no_such"
    assert rig.controller_params == before


def test_retune_takes_effect_within_one_block() -> None:
    rig = _rig("solenoid-x")
    rig.arm("test")
    rig.set_controller("balance", {}, "test")
    _blocks(rig, 20)
    record = rig.patch_params({"bal": 5.0}, "test")
    block = rig.step_block()
    assert record["sample"] == block.first
    # balance law u1 + u2 = 2 Bal from the first sample of the block on
    assert np.allclose(block.data[:, 4] + block.data[:, 5], 10.0)


def test_step_capture_has_pre_trigger_samples_and_metrics() -> None:
    rig = _rig("solenoid-x")
    rig.arm("test")
    _blocks(rig, 5)
    record = rig.set_setpoint(0.3e-3, "test")
    events = [e for _ in range(30) for e in rig.step_block().events]
    capture = rig.captures[-1]
    assert capture.trigger == record["sample"]
    assert capture.trigger - capture.start == round(rig.config.capture_pre * rig.rate)
    assert any(e["type"] == "capture" and e["id"] == capture.id for e in events)
    assert capture.metrics["overshoot_percent"] is not None


def test_setpoint_outside_travel_is_refused() -> None:
    with pytest.raises(CommandError) as err:
        _rig("solenoid-x").set_setpoint(2e-3, "test")
    assert err.value.field == "position"


def test_bad_config_names_the_key() -> None:
    good = (
        '[[rigs]]\nid = "a"\nsample_rate = 1000.0\ntravel = [-1e-3, 1e-3]\nsafe_outputs = [0.0]\n'
        'plant = { model = "friction_oscillator" }\ncontroller = { name = "mrc" }\n'
    )
    assert parse_rigs(good)[0].id == "a"
    cases = {
        good.replace("1000.0", '"fast"'): "rigs[a].sample_rate",
        good.replace('"mrc"', '"nope"'): "rigs[a].controller.name",
        good.replace("[0.0]", "[0.0, 0.0]"): "rigs[a].safe_outputs",
        good.replace(
            'model = "friction_oscillator"', 'model = "friction_oscillator", params = { zeta = 2 }'
        ): "rigs[a].plant.params.zeta",
        good + good: "rigs[a].id",
    }
    for text, key in cases.items():
        with pytest.raises(ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
            parse_rigs(text)


def test_status_warns_of_a_design_unstable_at_the_rig_rate() -> None:
    rig = _rig("piezo-x")
    assert rig.status()["stability"]["sampled_stable"] is True
    # the identified damping (0.50 %) instead of the rig's 5 %: stable in continuous time, not at 10 kHz
    rig.set_disturbance({"zeta_2": 103.11 / (2 * 1.06e8**0.5)}, "test")
    check = rig.status()["stability"]
    assert check["continuous_stable"] is True and check["sampled_stable"] is False
    assert check["max_pole_magnitude"] > 1.0
    rig.set_controller("pi", {"ki": 1000.0}, "test")  # unstable on the model even in continuous time
    assert rig.status()["stability"]["continuous_stable"] is False
    rig.set_controller("p", {}, "test")
    assert rig.status()["stability"]["sampled_stable"] is False


def test_loop_stats_reset_starts_the_counts_afresh_and_is_audited() -> None:
    rig = _rig("piezo-x")
    rig.stats.account(deadline=0.0, start=0.004, done=0.025, period=0.01)  # 4 ms late, an overrun
    assert rig.stats.as_dict()["overruns"] == 1 and rig.stats.as_dict()["lateness_max"] == pytest.approx(
        0.004
    )
    record = rig.reset_stats("test")
    assert record["command"] == "reset_stats" and record["old"]["overruns"] == 1
    assert rig.stats.as_dict() | {"cpu_share": 0.0} == {
        "blocks": 0,
        "overruns": 0,
        "lateness_p99": 0.0,
        "lateness_max": 0.0,
        "compute_p99": 0.0,
        "cpu_share": 0.0,
    }
    assert [e["command"] for e in rig.step_block().events if e["type"] == "command"] == ["reset_stats"]
