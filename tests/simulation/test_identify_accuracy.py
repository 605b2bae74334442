"""Accuracy of the identification against the exact responses of the sampled loop (issue 12).

Plants deliberately away from their nominal parameters, sensor noise on. The truths: the modes of
the continuous plant (sampling maps each plant pole p to exp(p T) exactly) or the continuous
equivalents ln(z)/T of the sampled closed loop's poles; the exact sampled frequency responses from
``simulation.analysis``'s zero-order-hold discretization.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from simulation.analysis import closed_loop
from simulation.identify.estimate import Estimate, FrequencyResponse, estimate
from simulation.identify.excitation import ExcitationParams, generate
from simulation.identify.experiment import Recording, input_direction, run_excitation
from simulation.identify.modal_fit import ModalModel, fit_modes
from simulation.identify.parameter_fit import fit_parameters
from simulation.identify.sampled import (
    closed_loop_response,
    controller_response,
    plant_linear_model,
    plant_response,
    sampled_poles,
)
from simulation.loop import Loop, Measurement
from simulation.plants.friction_oscillator import FrictionOscillatorParams
from tests.simulation.helpers import make

FO = {"omega_n": 130.0, "zeta": 0.05, "coulomb": 0.0}  # nominal: 100 rad/s, 0.03, 1.5 m/s^2
SOLENOID = {"coulomb": 0.0, "mass": 0.018, "resistance": 110.0}  # nominal: 0.015 kg, 100 ohm
PIEZO = {"omega_1": 3600.0, "zeta_1": 0.07, "omega_2": 9800.0, "zeta_2": 0.02, "gain_1": 0.8, "gain_2": 0.25}
PIEZO_PI = {"kp": 0.01, "ki": 150.0}  # stable at the rig's 10 kHz (the thesis's gains are not)


def identify(
    plant_name: str,
    controller: str,
    plant_params: dict[str, Any],
    controller_params: dict[str, Any],
    rate: float,
    noise: float,
    **excitation: Any,
) -> tuple[Any, Any, Recording, Estimate]:
    plant, design = make(plant_name, controller, plant_params, controller_params)
    loop = Loop(plant, design, rate, 0.0, Measurement(noise_std=noise, seed=7))
    signal = generate(ExcitationParams(**excitation), rate)
    recording = run_excitation(loop, signal)
    assert not recording.tripped
    grid = np.geomspace(excitation["f_min"], excitation["f_max"], 200)
    ctrl = controller_response(
        plant,
        design,
        rate,
        input_direction(plant),
        grid if signal.lines is None else np.union1d(grid, signal.lines),
    )
    return plant, design, recording, estimate(recording, signal, ctrl, grid)


def assert_matches(measured: FrequencyResponse, exact: np.ndarray) -> None:
    """Within 0.5 dB and 3 degrees of ``exact`` wherever the coherence exceeds 0.9 (and that is
    most of the band, so the check cannot pass empty)."""
    good = measured.coherence > 0.9
    assert good.mean() > 0.6, f"coherence > 0.9 at only {good.mean():.0%} of the frequencies"
    ratio = measured.response[good] / exact[good]
    db = np.abs(20 * np.log10(np.abs(ratio)))
    deg = np.abs(np.degrees(np.angle(ratio)))
    worst = int(np.argmax(db))
    assert db.max() < 0.5, f"{db.max():.3f} dB at {measured.frequencies[good][worst]:.4g} Hz"
    assert deg.max() < 3.0, f"{deg.max():.3f} deg at {measured.frequencies[good][int(np.argmax(deg))]:.4g} Hz"


def modes_of(poles: np.ndarray) -> list[tuple[float, float]]:
    """``(omega_n, zeta)`` of the oscillatory poles, slowest first."""
    return sorted((abs(p), -p.real / abs(p)) for p in poles if p.imag > 1e-6 * abs(p))


def assert_mode(model: ModalModel, omega: float, zeta: float) -> None:
    """``model`` holds a mode within 0.5 % of ``omega`` (rad/s) with damping within 10 % of ``zeta``."""
    nearest = min(model.modes, key=lambda m: abs(m.omega_n - omega))
    assert nearest.omega_n == pytest.approx(omega, rel=0.005)
    assert nearest.zeta == pytest.approx(zeta, rel=0.10)


def test_friction_oscillator_plant_from_plant_input_prbs() -> None:
    plant, design, _rec, est = identify(
        "friction_oscillator", "mrc", FO, {"k_mp": 1.0}, 1000.0, 1e-6,
        kind="prbs", injection="plant_input", amplitude=1e-3, f_min=1.0, f_max=200.0, duration=40.0,
    )  # fmt: skip
    v = input_direction(plant)
    f = est.plant.frequencies
    assert_matches(est.plant, plant_response(plant, design, 1000.0, v, f))
    assert_matches(est.closed_loop, closed_loop_response(plant, design, 1000.0, f))
    model = fit_modes(est.fine_plant, "auto", 1000.0)
    assert_mode(model, 130.0, 0.05)
    assert model.dc_gain == pytest.approx(1.0, rel=0.01)


def test_balance_controlled_solenoid_closed_loop_from_setpoint_multisine() -> None:
    rate = 10_000.0
    plant, design, _rec, est = identify(
        "dual_solenoid", "balance", SOLENOID, {}, rate, 0.2e-6,
        kind="multisine", injection="setpoint", amplitude=3e-5, f_min=1.0, f_max=100.0, duration=16.0,
        periods=16,
    )  # fmt: skip
    f = est.closed_loop.frequencies
    assert est.closed_loop.noise is not None
    assert_matches(est.closed_loop, closed_loop_response(plant, design, rate, f))
    loop = closed_loop(plant, design, rate)
    ((omega, zeta),) = modes_of(sampled_poles(loop.a_d, rate))
    model = fit_modes(est.fine_closed_loop, "auto", rate)
    assert_mode(model, omega, zeta)
    dc = float(loop.c_d @ np.linalg.solve(np.eye(loop.a_d.shape[0]) - loop.a_d, loop.b_d))
    assert model.dc_gain == pytest.approx(dc, rel=0.01)


def test_piezo_first_two_modes_in_ten_seconds_of_stage_time() -> None:
    rate = 10_000.0
    plant, design, rec, est = identify(
        "piezo_cruciform", "pi", PIEZO, PIEZO_PI, rate, 0.5e-9,
        kind="prbs", injection="plant_input", amplitude=1e-7, f_min=20.0, f_max=4000.0, duration=10.0,
    )  # fmt: skip
    assert rec.measured.size / rate <= 10.0
    f = est.plant.frequencies
    assert_matches(est.plant, plant_response(plant, design, rate, input_direction(plant), f))
    truth = plant_linear_model(plant, design, input_direction(plant))
    model = fit_modes(est.fine_plant, "auto", rate)
    for omega, zeta in modes_of(np.linalg.eigvals(truth.a)):
        assert_mode(model, omega, zeta)
    assert model.dc_gain == pytest.approx(truth.dc_gain, rel=0.01)


@pytest.mark.parametrize("kind", ["chirp", "multisine", "prbs", "stepped_sine"])
def test_every_excitation_kind_measures_the_closed_loop(kind: str) -> None:
    rate = 1000.0
    extra = {"points": 20} if kind == "stepped_sine" else {"periods": 6} if kind == "multisine" else {}
    plant, design, _rec, est = identify(
        "friction_oscillator", "mrc", FO, {"k_mp": 1.0}, rate, 1e-6,
        kind=kind, injection="setpoint", amplitude=1e-3, f_min=2.0, f_max=100.0, duration=60.0, **extra,
    )  # fmt: skip
    f = est.closed_loop.frequencies
    assert_matches(est.closed_loop, closed_loop_response(plant, design, rate, f))
    assert_matches(est.plant, plant_response(plant, design, rate, input_direction(plant), f))


def test_model_objects_agree_with_the_fitted_response() -> None:
    _plant, _design, _rec, est = identify(
        "friction_oscillator", "mrc", FO, {"k_mp": 1.0}, 1000.0, 1e-6,
        kind="chirp", injection="plant_input", amplitude=1e-3, f_min=2.0, f_max=100.0, duration=30.0,
    )  # fmt: skip
    import control

    model = fit_modes(est.fine_plant, 1, 1000.0)
    f = np.geomspace(1.0, 100.0, 50)
    without_delay = model.response(f) * np.exp(2j * np.pi * f * model.delay)
    tf = model.transfer_function()
    ss = model.state_space()
    w = 2 * np.pi * f
    np.testing.assert_allclose(control.frequency_response(tf, w).complex, without_delay, rtol=1e-9)
    np.testing.assert_allclose(control.frequency_response(ss, w).complex, without_delay, rtol=1e-9)
    with_pade = control.frequency_response(model.transfer_function(pade_order=4), w).complex
    np.testing.assert_allclose(with_pade, model.response(f), rtol=1e-4)


def test_coulomb_friction_what_the_frequency_response_tells_and_the_time_fit_recovers() -> None:
    """With Coulomb friction the loop is not linear: the measured plant depends on the amplitude
    (friction acts as extra damping that grows as the motion shrinks), so a frequency response
    cannot give F_c. The time-domain fit of the plant's own equations recovers it."""
    rate = 2000.0
    true = {"omega_n": 120.0, "zeta": 0.04, "coulomb": 2.0}
    zetas = []
    for amplitude in (2e-3, 2e-2):
        _plant, _design, _rec, est = identify(
            "friction_oscillator", "mrc", true, {"k_mp": 1.0}, rate, 2e-6,
            kind="multisine", injection="plant_input", amplitude=amplitude, f_min=2.0, f_max=100.0,
            duration=16.0, periods=8,
        )  # fmt: skip
        zetas.append(fit_modes(est.fine_plant, 1, rate).modes[0].zeta)
    assert zetas[0] > 1.2 * zetas[1] > 1.2 * 0.04  # the small excitation sees far more damping

    _plant, _design, rec, est = identify(
        "friction_oscillator", "mrc", true, {"k_mp": 1.0}, rate, 2e-6,
        kind="chirp", injection="setpoint", amplitude=1e-3, f_min=2.0, f_max=100.0, duration=4.0, periods=1,
    )  # fmt: skip
    start = FrictionOscillatorParams()  # the nominal plant: 100 rad/s, 0.03, F_c 1.5 m/s^2
    fit = fit_parameters(
        "friction_oscillator", start, ["omega_n", "zeta", "coulomb"], rec.control, rec.measured, rate
    )
    assert fit.params.coulomb == pytest.approx(2.0, rel=0.10)  # type: ignore[attr-defined]
    assert fit.params.omega_n == pytest.approx(120.0, rel=0.005)  # type: ignore[attr-defined]
    assert fit.params.zeta == pytest.approx(0.04, rel=0.10)  # type: ignore[attr-defined]
    assert 0 < fit.uncertainty["coulomb"] < 0.05
    assert fit.residual_rms < 2 * 2e-6  # down to the sensor noise
