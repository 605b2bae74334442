"""The plant parameters a measured model gives (simulation/identify/plant_model.py), from the exact
zero-order-hold sampled plant response of plants away from their nominal parameters: the modal fit's
start, refined against the sampled plant, recovers the truth; what it cannot give is refused."""

from __future__ import annotations

import numpy as np
import pytest

from simulation.catalog import ScenarioError
from simulation.identify.answer import Bode, IdentifyResult, Margins, Nominal, PlantParameters
from simulation.identify.estimate import FrequencyResponse
from simulation.identify.experiment import input_direction
from simulation.identify.modal_fit import fit_modes
from simulation.identify.plant_model import measured_params
from simulation.identify.request import _bode, _fit
from simulation.identify.sampled import plant_response
from tests.simulation.helpers import make

EMPTY = Bode(magnitude_db=[], phase_deg=[])


def answer(plant_name: str, truth: dict[str, float], controller: str, of: str = "plant") -> IdentifyResult:
    """An identification's answer whose measured plant is the exact sampled plant of ``truth``."""
    plant, design = make(plant_name, controller, truth, {})
    f = np.geomspace(5.0, 4000.0, 200)
    exact = plant_response(plant, design, 10_000.0, input_direction(plant), f)
    model = fit_modes(FrequencyResponse(f, exact, np.full(f.size, 0.999)), "auto", 10_000.0)
    margins = Margins(gain_margin_db=None, phase_margin_deg=None, crossover_hz=None, modulus_margin=None)
    return IdentifyResult(
        frequencies=f.tolist(),
        plant=_bode(exact),
        closed_loop=EMPTY,
        loop_gain=EMPTY,
        sensitivity=EMPTY,
        coherence=[0.999] * f.size,
        fit=_fit(model, of),
        fitted=EMPTY,
        parameters=None,
        nominal=Nominal(plant=EMPTY, closed_loop=EMPTY),
        margins=margins,
        tripped=False,
        units={},
    )


def test_the_piezos_5_4_parameters_from_its_measured_actuator() -> None:
    truth = {
        "omega_1": 3600.0,
        "zeta_1": 0.07,
        "omega_2": 9800.0,
        "zeta_2": 0.02,
        "gain_1": 0.8,
        "gain_2": 0.25,
    }
    nominal, design = make("piezo_cruciform", "p", {}, {})
    got = measured_params(answer("piezo_cruciform", truth, "p"), nominal, design, 10_000.0)
    assert got == pytest.approx(truth, rel=1e-4)


def test_the_oscillators_mode_and_the_refusals() -> None:
    truth = {"omega_n": 130.0, "zeta": 0.05, "coulomb": 0.0}
    nominal, design = make("friction_oscillator", "mrc", {}, {})
    got = measured_params(answer("friction_oscillator", truth, "mrc"), nominal, design, 10_000.0)
    assert got == pytest.approx({"omega_n": 130.0, "zeta": 0.05}, rel=1e-4)
    closed = answer("friction_oscillator", truth, "mrc", of="closed_loop")
    with pytest.raises(ScenarioError, match="identification: its fit is of the closed loop"):
        measured_params(closed, nominal, design, 10_000.0)
    solenoid, balance = make("dual_solenoid", "balance", {}, {})
    with pytest.raises(ScenarioError, match="fit them in the time domain"):
        measured_params(closed, solenoid, balance, 10_000.0)
    fitted = PlantParameters(
        values={"coulomb": 1.3}, uncertainty={}, params={}, residual_rms=None, signal_rms=None
    )
    assert measured_params(closed.model_copy(update={"parameters": fitted}), solenoid, balance, 1e4) == {
        "coulomb": 1.3
    }
