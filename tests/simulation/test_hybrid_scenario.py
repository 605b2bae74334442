"""The two-axis scenario contract of ``hybrid_xy`` (run_scenario): traces per axis, tracking metrics, field
errors; the single-axis contract is tests/simulation/test_scenario.py."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from simulation.catalog import ScenarioError
from simulation.controllers.dual_stage import BASE_RATE
from simulation.hybrid_scenario import HybridScenarioResult
from simulation.plants import hybrid_xy as hx
from simulation.plants import piezo_cruciform as pz
from simulation.scenario import run_scenario
from simulation.trajectories import RasterSpec, raster

BASE: dict[str, Any] = {
    "plant": {"model": "hybrid_xy", "params": {}},
    "controller": {"name": "mrzvb_pi", "params": {}},
}
RASTER = {"kind": "raster", "width": 20e-6, "height": 2e-6, "line_rate": 10.0, "lines": 3}


def test_a_step_in_xy_carries_each_axis_and_ends_on_the_set_point() -> None:
    out = run_scenario({**BASE, "setpoint": [1e-3, 0.5e-3], "duration": 0.1})
    r = HybridScenarioResult.model_validate(out)
    assert r.stable and r.reference == "step" and r.samples == 1000 and r.coarse_rate == 1000.0
    tr = r.traces
    assert tr.position_x is not None and tr.coarse_x is not None and tr.fine_x is not None
    assert tr.position_y is not None and tr.coarse_y is not None and tr.fine_y is not None
    assert np.allclose(np.add(tr.coarse_x, tr.fine_x), tr.position_x, rtol=0, atol=1e-15)
    assert np.allclose(np.add(tr.coarse_y, tr.fine_y), tr.position_y, rtol=0, atol=1e-15)
    assert tr.setpoint_x == [1e-3] * 1000 and tr.setpoint_y == [0.5e-3] * 1000
    assert tr.control is not None and len(tr.control[0]) == 6 and r.inputs[4:] == ["u_x", "u_y"]
    assert r.units["fine_x"] == "m" and r.units["control"] == ["V", "V", "V", "V", "m", "m"]
    m = r.metrics  # the claim of reproduce/hybrid.py: within 5 nm, settled into 10 nm, fine within 80 %
    assert abs(m.x.final_error) <= 5e-9 and abs(m.y.final_error) <= 5e-9
    assert m.x.settling_time is not None and m.y.settling_time is not None
    assert max(m.x.settling_time, m.y.settling_time) < 0.1
    assert all(abs(f) < 0.8 for f in m.fine_at_rest) and m.band == 10e-9
    assert abs(tr.position_x[-1] - 1e-3) <= 5e-9


def test_a_raster_is_tracked_over_its_lines_with_the_fine_loops_velocity_lag() -> None:
    # without retries the coarse stage sticks and the fine stage scans alone, lagging v / (K_i g)
    controller = {"name": "split", "params": {"retry_pulse": 0.0}}
    out = run_scenario({**BASE, "controller": controller, "trajectory": RASTER, "include_traces": False})
    r = HybridScenarioResult.model_validate(out)
    path = raster(RasterSpec(**{k: v for k, v in RASTER.items() if k != "kind"}), BASE_RATE)
    assert r.reference == "raster" and r.samples == len(path.setpoints) and r.stable
    assert r.metrics.active_samples == int(np.count_nonzero(path.active))
    assert r.traces.t is None and r.traces.position_x is None
    speed = float(np.max(np.abs(np.diff(path.setpoints[:, 0])))) * BASE_RATE
    lag = speed / (150.0 * pz.dc_gain(hx.HybridXYParams().fine_x))  # the fine PI's default K_i
    assert r.metrics.x.rms_error == pytest.approx(lag, rel=0.1)
    assert r.metrics.x.fine_share == pytest.approx(1.0, abs=0.01)


def test_a_trajectory_longer_than_its_path_holds_its_last_point() -> None:
    move = {"kind": "move", "end": [2e-6, 1e-6]}
    out = run_scenario({**BASE, "trajectory": move, "duration": 0.05, "max_trace_points": 100})
    assert out["samples"] == 500 and len(out["traces"]["t"]) == 100
    assert out["traces"]["setpoint_x"][-1] == 2e-6 and out["traces"]["setpoint_y"][-1] == 1e-6


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"setpoint": 1e-3, "duration": 0.1}, "setpoint"),
        ({"setpoint": [1e-3, 0.0]}, "duration"),
        ({"setpoint": [1e308, 0.0], "duration": 0.01}, "setpoint"),  # beyond the end stops: no overflow
        ({"setpoint": [0.0, 1e-3], "initial_position": [0.0, -2e-3], "duration": 0.01}, "initial_position"),
        ({"trajectory": {**RASTER, "kind": "zigzag"}}, "trajectory.kind"),
        ({"trajectory": {**RASTER, "line_rate": 1e4}}, "trajectory.line_rate"),
        ({"trajectory": {**RASTER, "lines": 1}}, "trajectory.lines"),
        ({"trajectory": {"kind": "move", "end": [0.0, 0.0]}}, "trajectory.end"),
        ({"trajectory": RASTER, "duration": 0.01}, "duration"),
        ({"trajectory": RASTER, "initial_position": [0.0, 0.0]}, "initial_position"),
        ({"setpoint": [0.0, 0.0], "duration": 0.1, "controller": {"name": "pi"}}, "controller.name"),
        (
            {
                "setpoint": [0.0, 0.0],
                "duration": 0.1,
                "controller": {"name": "split", "params": {"coarse_rate": 3e3}},
            },
            "controller.params.coarse_rate",
        ),
    ],
)
def test_bad_input_names_the_field(change: dict[str, Any], field: str) -> None:
    with pytest.raises(ScenarioError) as e:
        run_scenario({**BASE, **change})
    assert e.value.field == field


def test_a_single_axis_plant_refuses_a_2_vector_set_point() -> None:
    scenario = {
        "plant": {"model": "dual_solenoid"},
        "controller": {"name": "mrzvb"},
        "setpoint": [1e-3, 0.0],
        "duration": 0.1,
    }
    with pytest.raises(ScenarioError, match=r"setpoint: a number .* hybrid_xy") as e:
        run_scenario(scenario)
    assert e.value.field == "setpoint"
