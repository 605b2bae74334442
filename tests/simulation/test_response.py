"""``simulation.simulate``: a scenario in process as numpy arrays with units, the same run as the JSON
contract's ``run_scenario``."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from simulation import Response, run_scenario, simulate
from simulation.catalog import ScenarioError
from simulation.scenario import Scenario

MRZV = {
    "plant": {"model": "friction_oscillator", "params": {"coulomb": 1.5}},
    "controller": {"name": "mrzv", "params": {"k_mp": 1.0}},
    "setpoint": 1e-3,
    "duration": 0.2,
    "sample_rate": 10_000.0,
    "max_trace_points": 10_000,
}


def test_simulate_returns_the_contract_s_run_as_arrays_with_units() -> None:
    response = simulate(MRZV)
    contract = run_scenario(MRZV)
    assert isinstance(response, Response) and response.t.shape == (2000,)
    assert list(response.signals) == [
        "setpoint",
        "command",
        "position",
        "measured",
        "model_position",
        "control_u",
        "integrator_e",
        "integrator_m",
        "output_unfiltered",
        "output_filtered",
    ]
    assert response.units == {
        "t": "s",
        "setpoint": "m",
        "command": "m",
        "position": "m",
        "measured": "m",
        "model_position": "m",
        "control_u": "m",
        "integrator_e": "m s",
        "integrator_m": "m s",
        "output_unfiltered": "m",
        "output_filtered": "m",
    }
    for name in ("t", "position", "command", "model_position"):
        values = response.t if name == "t" else response[name]
        assert np.array_equal(values, contract["traces"][name]), name
    assert np.array_equal(response["control_u"], np.asarray(contract["traces"]["control"])[:, 0])
    assert response.metrics == contract["metrics"]
    assert (response.stable, response.tripped, response.sample_rate) == (True, False, 10_000.0)
    assert (response.plant, response.controller) == ("friction_oscillator", "mrzv")


def test_simulate_takes_a_scenario_model_and_names_a_bad_field() -> None:
    a = simulate(Scenario.model_validate(MRZV))
    assert np.array_equal(a["position"], simulate(MRZV)["position"])
    solenoid = simulate(
        {
            "plant": {"model": "dual_solenoid"},
            "controller": {"name": "balance"},
            "setpoint": 0.2e-3,
            "duration": 0.01,
        }
    )
    assert [solenoid.units[k] for k in ("control_u1", "control_u2")] == ["V", "V"]
    assert "model_position" not in solenoid.signals  # no reference model
    with pytest.raises(ScenarioError) as refused:
        simulate({**MRZV, "controller": {"name": "mrzv", "params": {"k_mp": "fast"}}})
    assert refused.value.field == "controller.params.k_mp"


def test_importing_one_module_does_not_import_the_whole_package() -> None:
    code = "import sys, simulation.params; print('simulation.scenario' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
