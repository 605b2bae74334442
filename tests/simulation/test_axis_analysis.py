"""Per-axis linear analysis of the hybrid stage: each axis's loop is the single-axis plant's loop."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from simulation.analysis import linearize, plant_jacobian
from simulation.axis_analysis import AxesLinearization, axis_plant, linearize_request
from simulation.catalog import ScenarioError
from simulation.plants import build_plant
from simulation.plants import hybrid_xy as hx

RIG_PIEZO = {"zeta_2": 0.05, "gain_1": 0.7692, "gain_2": 0.2309}  # the piezo-x rig's (5.4)
HEAVY_Y = {"mass": 0.05}  # kg: a y plunger heavier than the default 0.015 kg
REQUEST: dict[str, Any] = {
    "plant": {
        "model": "hybrid_xy",
        "params": {"fine_x": RIG_PIEZO, "fine_y": RIG_PIEZO, "coarse_y": HEAVY_Y},
    },
    "coarse": {"name": "mrzvb", "params": {}},
    "fine": {"name": "pi", "params": {}},
    "coarse_rate": 5000.0,
}


def test_each_axis_is_the_single_axis_loop_of_its_own_parameters() -> None:
    out = AxesLinearization.model_validate(linearize_request(REQUEST))
    assert out.plant == "hybrid_xy" and list(out.axes) == ["coarse_x", "coarse_y", "fine_x", "fine_y"]
    singles = {
        "coarse_x": ({"model": "dual_solenoid", "params": {}}, REQUEST["coarse"], 5000.0),
        "coarse_y": ({"model": "dual_solenoid", "params": HEAVY_Y}, REQUEST["coarse"], 5000.0),
        "fine_x": ({"model": "piezo_cruciform", "params": RIG_PIEZO}, REQUEST["fine"], 10_000.0),
        "fine_y": ({"model": "piezo_cruciform", "params": RIG_PIEZO}, REQUEST["fine"], 10_000.0),
    }
    for axis, (plant, controller, rate) in singles.items():
        got, want = out.axes[axis], linearize({"plant": plant, "controller": controller, "sample_rate": rate})
        assert got.plant == plant["model"] and got.output == axis and got.sample_rate == rate
        assert np.allclose(got.poles, want["poles"], rtol=1e-6, atol=1e-6)
        assert np.allclose(got.discrete_poles, want["discrete_poles"], rtol=1e-9, atol=1e-12)
        assert got.stable == want["stable"] and got.discrete_stable == want["discrete_stable"]
    assert out.axes["coarse_x"].inputs == ["u1_x", "u2_x"] and out.axes["fine_y"].inputs == ["u_y"]
    # a heavier y plunger is a slower y loop
    assert out.axes["coarse_y"].dominant_mode and out.axes["coarse_x"].dominant_mode
    assert out.axes["coarse_y"].dominant_mode.omega_n < 0.6 * out.axes["coarse_x"].dominant_mode.omega_n


def test_an_axis_view_holds_the_hybrids_own_jacobian_block() -> None:
    params = hx.HybridXYParams.model_validate(REQUEST["plant"]["params"])
    hybrid = build_plant("hybrid_xy", params)
    for axis, single, u in (
        ("coarse_y", build_plant("dual_solenoid", params.coarse_y), np.array([3.0, 5.0])),
        ("fine_x", build_plant("piezo_cruciform", params.fine_x), np.array([1e-6])),
    ):
        view = axis_plant(hybrid, axis)
        a, b = plant_jacobian(view, view.rest_state(0.2e-6, u), u)
        a1, b1 = plant_jacobian(single, single.rest_state(0.2e-6, u), u)
        assert np.allclose(a, a1, rtol=1e-6, atol=1e-9) and np.allclose(b, b1, rtol=1e-6, atol=1e-12)
        assert np.array_equal(view.c[list(view.linear_states)], single.c[list(single.linear_states)])


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"coarse": {"name": "pi", "params": {}}}, "coarse.name"),
        ({"fine": {"name": "pi", "params": {"kp": "fast"}}}, "fine.params.kp"),
        (
            {"fine": {"name": "pi", "params": {"filters": [{"kind": "notch", "frequency": 6000.0}]}}},
            "fine.params.filters.0",
        ),
        ({"fine_rate": -1.0}, "fine_rate"),
        ({"plant": {"model": "hybrid_xy", "params": {"cross_coupling": 2.0}}}, "plant.params.cross_coupling"),
        ({"controller": {"name": "balance", "params": {}}}, "controller"),
    ],
)
def test_bad_input_names_the_field(change: dict[str, Any], field: str) -> None:
    with pytest.raises(ScenarioError) as e:
        linearize_request({**REQUEST, **change})
    assert e.value.field.startswith(field)
