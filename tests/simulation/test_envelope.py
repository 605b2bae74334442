"""simulation.envelope: Theorem 3.3's bound where it applies, the sampled linear prediction elsewhere."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from simulation.analytic import error_bound, kmp_for_n
from simulation.catalog import ControllerChoice, PlantSpec, resolve
from simulation.controllers.base import ControllerDesign
from simulation.envelope import (
    NOISE_SIGMAS,
    TOLERANCE,
    check_envelope,
    error_envelope,
    linear_error,
    measurement_noise,
    theorem_bound,
    unit_envelope,
)
from simulation.loop import Loop
from simulation.plants.base import PlantModel

PIEZO_RIG = {"zeta_2": 0.05, "gain_1": 0.7692, "gain_2": 0.2309}  # the built-in piezo-x rig's plant
K_N2 = kmp_for_n(2, 0.03)  # (3.63), n = 2


def loop_of(
    plant: str, controller: str, plant_params: Any = None, **params: Any
) -> tuple[PlantModel, ControllerDesign]:
    return resolve(
        PlantSpec(model=plant, params=plant_params or {}), ControllerChoice(name=controller, params=params)
    )


def measured_error(
    plant: PlantModel, design: ControllerDesign, rate: float, step: float, n: int
) -> np.ndarray:
    """``y_m - y`` of the library's loop for ``n`` samples after a step from rest at 0."""
    loop = Loop(plant, design, rate, 0.0)
    block = loop.run(np.full(n, step))
    assert block.model_position is not None
    return np.asarray(block.model_position - block.measured)


def test_no_envelope_without_a_reference_model() -> None:
    t = np.arange(100) / 1e4
    assert error_envelope(*loop_of("piezo_cruciform", "p"), 1e4, 1e-6, t) is None
    assert error_envelope(*loop_of("friction_oscillator", "zv"), 1e6, 1e-3, t) is None


def mrc_bound(step: float = 1e-3, plant: Any = None, controller: str = "mrc", **params: Any) -> float | None:
    return theorem_bound(*loop_of("friction_oscillator", controller, plant, **params), step)


def test_theorem_3_3_applies_only_under_its_assumptions() -> None:
    assert mrc_bound(k_mp=K_N2) == error_bound(1.5, 100.0, 0.03, K_N2)
    assert mrc_bound(k_mp=round(K_N2, 3)) is not None  # a (3.63) gain as typed
    assert mrc_bound(k_mp=100.0) is None  # not a (3.63) gain
    assert mrc_bound(k_mp=-0.9995) is None
    assert mrc_bound(k_mp=K_N2, omega_m=120.0) is None  # the reference model is not the plant's linear part
    assert mrc_bound(plant={"viscous": 5.0}, k_mp=K_N2) is None
    assert mrc_bound(controller="mrzv", k_mp=K_N2) is None  # shaped: not (3.42)
    # (3.63)'s amplitude condition k_mp > (F_c^2 / (w^4 r^2) - 1)(1 - zeta^2): 1 um is too small a step
    assert mrc_bound(step=1e-6, k_mp=K_N2) is None


def test_mrc_with_friction_stays_inside_3_70() -> None:
    """On a (3.63) gain the simulated friction error is within the envelope (about 0.7 of (3.70))."""
    plant, design = loop_of("friction_oscillator", "mrc", k_mp=K_N2)
    rate, n = 1e6, 300_000
    t = np.arange(-10, n) / rate
    band = error_envelope(plant, design, rate, 1e-3, t)
    assert band is not None
    assert np.all(band[:10] == 0)
    assert band[10:] == pytest.approx(error_bound(1.5, 100.0, 0.03, K_N2), rel=1e-6)  # sampling adds ~0
    error = measured_error(plant, design, rate, 1e-3, n)
    assert 0.5 * band[-1] < np.abs(error).max() < band[-1]


@pytest.mark.parametrize("step", [1e-6, -2.5e-6])
def test_linear_envelope_holds_the_linear_loops_error(step: float) -> None:
    """The piezo MRZV loop at 10 kHz: the sampled prediction is the measured error (to the plant's RK4)."""
    plant, design = loop_of("piezo_cruciform", "mrzv", PIEZO_RIG)
    rate, n = 1e4, 300
    error = measured_error(plant, design, rate, step, n)
    predicted = linear_error(plant, design, rate, n)
    assert predicted is not None
    np.testing.assert_allclose(step * predicted, error, rtol=0, atol=1e-5 * abs(step))
    band = error_envelope(plant, design, rate, step, np.arange(n) / rate)
    assert band is not None
    assert np.all(np.abs(error) <= band + 1e-4 * abs(step))
    assert np.all(np.diff(band) <= 0)
    assert band[0] == pytest.approx(np.abs(error).max(), rel=1e-3)


def test_unstable_loop_and_bad_times() -> None:
    mrc = loop_of("friction_oscillator", "mrc", k_mp=100.0)
    assert error_envelope(*mrc, 1e4, 1e-3, np.arange(10) / 1e4) is None  # |z| = 1.0022 at 10 kHz
    with pytest.raises(ValueError, match="t must be"):
        error_envelope(*loop_of("piezo_cruciform", "mrzv"), 1e4, 1e-6, np.array([0.0, 0.0]))


def test_check_envelope_reports_whether_by_how_much_and_first_when() -> None:
    t = np.arange(-2, 6) * 1e-3
    bound = np.array([0, 0, 5, 4, 3, 2, 1, 0.5]) * 1e-6
    error = np.array([0, 0, -4, 3, 3.5, -2, 0.5, 0]) * 1e-6
    flag = check_envelope(t, error, bound, 1e-3)
    assert flag.exceeded and flag.first_exceeded == pytest.approx(2e-3)  # 3.5 um past 3 um
    assert flag.excess == pytest.approx(0.5e-6) and flag.tolerance == pytest.approx(TOLERANCE * 1e-3)
    assert (flag.bound_max, flag.error_max) == pytest.approx((5e-6, 4e-6))
    inside = check_envelope(t, np.minimum(np.abs(error), bound) + 0.9 * TOLERANCE * 1e-3, bound, 1e-3)
    assert not inside.exceeded and inside.first_exceeded is None
    assert inside.as_dict()["excess"] == pytest.approx(0.9 * TOLERANCE * 1e-3)


def test_measured_noise_widens_the_tolerance_and_ignores_a_drift() -> None:
    rng = np.random.default_rng(7)
    rest = 1e-3 + 20e-9 * rng.standard_normal(200) + np.linspace(0, 0.5e-6, 200)  # 20 nm rms, 0.5 um drift
    noise = measurement_noise(rest)
    assert noise == pytest.approx(20e-9, rel=0.15)
    assert measurement_noise(rest[:15]) == 0.0  # too few readings to tell
    assert measurement_noise(np.full(50, 1e-3)) == pytest.approx(0.0, abs=1e-18)
    t = np.arange(10_000) / 1e4
    bound = np.full(t.size, 18e-9)
    measured = bound * np.sign(rng.standard_normal(t.size)) + 20e-9 * rng.standard_normal(t.size)
    flag = check_envelope(t, measured, bound, 1e-6, noise)
    assert flag.noise == noise and flag.tolerance == pytest.approx(TOLERANCE * 1e-6 + NOISE_SIGMAS * noise)
    assert not flag.exceeded and check_envelope(t, measured, bound, 1e-6).exceeded  # noise alone: in
    model_error = measured + np.where(t > 0.5, 0.3e-6, 0.0)  # 0.3 um of model error: out, despite noise
    flag = check_envelope(t, model_error, bound, 1e-6, noise)
    assert flag.exceeded and flag.first_exceeded == pytest.approx(0.5001, abs=1e-9)


def test_error_envelope_reuses_a_unit_envelope() -> None:
    plant, design = loop_of("piezo_cruciform", "mrzv", PIEZO_RIG)
    t = np.arange(-20, 500) / 1e4
    unit = unit_envelope(plant, design, 1e4, 500)
    assert unit is not None
    fresh = error_envelope(plant, design, 1e4, -2e-6, t)
    assert fresh is not None
    assert np.array_equal(error_envelope(plant, design, 1e4, -2e-6, t, unit), fresh)
