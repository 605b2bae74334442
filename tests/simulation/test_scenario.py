"""The public JSON contract: run_scenario and the stagelab CLI."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from typing import Any

import pytest

from simulation.catalog import ScenarioError
from simulation.scenario import prepare, run_scenario

SOLENOID = {
    "plant": {"model": "dual_solenoid", "params": {}},
    "controller": {"name": "mrzvb", "params": {}},
    "setpoint": 0.3e-3,
    "initial_position": -0.65e-3,
    "duration": 0.2,
}


def _finite(values: Any) -> bool:
    if isinstance(values, dict):
        return all(_finite(v) for v in values.values())
    if isinstance(values, list):
        return all(_finite(v) for v in values)
    return values is None or (isinstance(values, (int, float)) and math.isfinite(values))


def test_result_shape_and_units() -> None:
    out = run_scenario(SOLENOID)
    assert out["stable"] is True
    assert set(out["metrics"]) >= {
        "overshoot_percent",
        "settling_time",
        "steady_state_error",
        "rmse",
        "max_model_error",
    }
    traces = out["traces"]
    n = len(traces["t"])
    assert n == 2000  # 0.2 s at the solenoid's default 10 kHz
    assert all(len(traces[k]) == n for k in ("position", "command", "model_position", "control"))
    assert len(traces["control"][0]) == 2  # samples x inputs (u1, u2)
    assert out["units"]["control"] == ["V", "V"]
    assert _finite(traces) and _finite(list(out["metrics"].values()))
    json.dumps(out, allow_nan=False)


def test_step_from_away_from_zero_and_negative_step_are_measured_correctly() -> None:
    up = run_scenario({**SOLENOID, "controller": {"name": "zvb", "params": {}}})
    down = run_scenario(
        {
            **SOLENOID,
            "controller": {"name": "zvb", "params": {}},
            "setpoint": -0.65e-3,
            "initial_position": 0.3e-3,
        }
    )
    for out in (up, down):
        m = out["metrics"]
        assert 0 <= m["overshoot_percent"] < 20
        assert m["settling_time"] is not None and m["settling_time"] < 0.2
        assert abs(m["steady_state_error"]) < 0.1e-3
    assert up["traces"]["position"][-1] > 0.1e-3 > down["traces"]["position"][-1]


def test_no_reference_model_gives_null_model_error_and_trace() -> None:
    out = run_scenario({**SOLENOID, "controller": {"name": "balance", "params": {}}})
    assert out["metrics"]["max_model_error"] is None
    assert out["traces"]["model_position"] is None


def test_diverging_run_is_unstable_with_its_trace_up_to_the_trip() -> None:
    # the identification loop sampled at 10 kHz is unstable (|z| = 1.015)
    out = run_scenario(
        {
            "plant": {"model": "piezo_cruciform", "params": {}},
            "controller": {"name": "p"},
            "setpoint": 1e-6,
            "duration": 0.5,
            "sample_rate": 10_000,
        }
    )
    assert out["stable"] is False and out["tripped"] is True
    assert 0 < len(out["traces"]["t"]) < 5000
    assert _finite(out["traces"]) and _finite(list(out["metrics"].values()))


@pytest.mark.parametrize(
    ("patch", "field"),
    [
        ({"controller": {"name": "pi", "params": {"kp": "fast"}}}, "controller.params.kp"),
        ({"controller": {"name": "pi", "params": {"kq": 1.0}}}, "controller.params.kq"),
        ({"controller": {"name": "pi", "params": {"ki": float("nan")}}}, "controller.params.ki"),
        ({"controller": {"name": "balance"}}, "controller.name"),
        ({"plant": {"model": "no_such_plant"}}, "plant.model"),
        ({"plant": {"model": "piezo_cruciform", "params": {"zeta_1": -0.1}}}, "plant.params.zeta_1"),
        ({"duration": -1}, "duration"),
        ({"sample_rate": 0}, "sample_rate"),
        ({"setpoint": float("inf")}, "setpoint"),
        ({"duration": 1e4, "sample_rate": 1e7}, "duration"),
    ],
)
def test_bad_input_names_the_field(patch: dict[str, Any], field: str) -> None:
    scenario = {
        "plant": {"model": "piezo_cruciform", "params": {}},
        "controller": {"name": "pi", "params": {}},
        "setpoint": 1e-6,
        "duration": 0.01,
        **patch,
    }
    with pytest.raises(ScenarioError) as err:
        run_scenario(scenario)
    assert err.value.field == field
    assert str(err.value).startswith(field)


def _cli(verb: str, payload: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "backend.cli", verb, "-"],
        input=payload,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def test_cli_simulate_and_linearize_print_json() -> None:
    done = _cli("simulate", json.dumps({**SOLENOID, "duration": 0.05}))
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["stable"] is True
    done = _cli(
        "linearize", json.dumps({"plant": {"model": "dual_solenoid"}, "controller": {"name": "balance"}})
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["dominant_mode"]["zeta"] == pytest.approx(0.0342, abs=1e-4)


@pytest.mark.parametrize(
    ("payload", "field"),
    [
        (
            '{"plant": {"model": "piezo_cruciform"}, "controller": {"name": "pi", "params": {"kp": "fast"}}, '
            '"setpoint": 1e-6, "duration": 0.01}',
            "kp",
        ),
        ("{not json", "input"),
        ("[1, 2]", "scenario"),
    ],
)
def test_cli_bad_input_exits_2_naming_the_field_without_traceback(payload: str, field: str) -> None:
    done = _cli("simulate", payload)
    assert done.returncode == 2
    assert field in done.stderr and "Traceback" not in done.stderr + done.stdout


def test_a_plant_whose_parameters_overflow_its_matrices_names_its_parameters() -> None:
    scenario = {
        "plant": {"model": "piezo_cruciform", "params": {"omega_1": 1e300}},
        "controller": {"name": "pi", "params": {}},
        "setpoint": 1e-6,
        "duration": 0.01,
    }
    with pytest.raises(ScenarioError) as e:  # was an OverflowError (a 500 behind the design-model route)
        prepare(scenario)
    assert e.value.field == "plant.params"
