"""Linear analysis against the thesis's numbers and against independent computations."""

from __future__ import annotations

from typing import Any

import control as ct
import numpy as np
import pytest

from simulation.analysis import linearize
from simulation.catalog import ScenarioError
from simulation.controllers.solenoid import balance_model
from simulation.plants.dual_solenoid import DualSolenoidParams
from simulation.shapers import zv


def _lin(plant: str, controller: str, params: dict[str, Any] | None = None, **extra: Any) -> dict[str, Any]:
    return linearize(
        {
            "plant": {"model": plant, "params": {}},
            "controller": {"name": controller, "params": params or {}},
            **extra,
        }
    )


def test_balance_loop_poles_dc_gain_and_table_4_2_shaper() -> None:
    out = _lin("dual_solenoid", "balance")
    poles = np.array([complex(*p) for p in out["poles"]])
    for p in (-886.63, -875.0, -3.4359 + 100.414j):
        assert np.min(np.abs(poles - p)) < 0.01
    assert out["dc_gain"] == pytest.approx(1.0, abs=1e-4)
    assert out["dominant_mode"]["omega_n"] == pytest.approx(100.473, abs=1e-3)
    assert out["dominant_mode"]["zeta"] == pytest.approx(0.03420, abs=1e-5)
    # Table 4.2 (withheld): the ZV of (4.39)'s dominant mode, (3.17)-(3.20)
    shaper = out["zv_shaper"]
    assert shaper["amplitudes"] == pytest.approx([0.52685, 0.47315], abs=1e-5)
    assert shaper["times"] == pytest.approx([0.0, 0.031286], abs=1e-6)


def test_shaped_settling_time_agrees_with_python_control() -> None:
    out = _lin("dual_solenoid", "balance")
    model = balance_model(DualSolenoidParams(), 4.0, 7500.0, 0.8615)
    shaper = zv(out["dominant_mode"]["omega_n"], out["dominant_mode"]["zeta"])
    t = np.linspace(0, 1.0, 200_001)
    r = sum(a * (t >= ti) for ti, a in zip(shaper.times, shaper.amplitudes, strict=True))
    y = ct.forced_response(ct.ss(model.a, model.b[:, None], model.c[None, :], 0), t, r).outputs
    outside = np.nonzero(np.abs(y - y[-1]) > 0.02 * abs(y[-1]))[0]
    assert out["shaped_settling_time"] == pytest.approx(t[outside[-1] + 1], abs=2e-4)


def test_sampling_the_piezo_identification_loop_at_10_khz_destabilises_it() -> None:
    slow = _lin("piezo_cruciform", "p", sample_rate=10_000)
    assert slow["stable"] is True and slow["discrete_stable"] is False
    assert slow["max_discrete_pole_magnitude"] == pytest.approx(1.0153, abs=1e-4)
    fast = _lin("piezo_cruciform", "p", sample_rate=1e6)
    assert fast["discrete_stable"] is True
    # (5.4): two modes, DC gain D1 + D2 = 1.12e7/1.18e7 + 3.02e7/1.06e8
    assert fast["dc_gain"] == pytest.approx(1.12e7 / 1.18e7 + 3.02e7 / 1.06e8, rel=1e-6)
    assert [m["omega_n"] for m in fast["modes"]] == pytest.approx(
        [np.sqrt(1.18e7), np.sqrt(1.06e8)], rel=1e-6
    )
    assert len(fast["zv_shaper"]["times"]) == 4  # the two-mode shaper of (5.11)


def test_model_reference_gain_that_sampling_cannot_carry() -> None:
    # MRC on the friction oscillator: the closed loop rings at omega sqrt(1 + k_mp) with damping 2 zeta omega
    out = _lin("friction_oscillator", "mrc", {"k_mp": 100.0}, sample_rate=10_000)
    poles = np.array([complex(*p) for p in out["poles"]])
    assert np.min(np.abs(poles - complex(-3.0, np.sqrt(101 * 100**2 - 9)))) < 1e-6
    assert out["stable"] is True and out["discrete_stable"] is False
    assert _lin("friction_oscillator", "mrc", {"k_mp": 100.0}, sample_rate=1e6)["discrete_stable"] is True


def test_pi_gains_the_thesis_used_in_its_experiments_are_unstable_on_its_model() -> None:
    assert _lin("piezo_cruciform", "pi", {"kp": 0.3, "ki": 333.0})["stable"] is True
    unstable = _lin("piezo_cruciform", "pi", {"kp": 0.3, "ki": 1000.0})
    assert unstable["stable"] is False and unstable["dc_gain"] is None


def test_relay_controllers_have_no_linearization() -> None:
    with pytest.raises(ScenarioError) as err:
        _lin("dual_solenoid", "on_off")
    assert err.value.field == "controller.name"
