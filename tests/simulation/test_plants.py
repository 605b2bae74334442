"""The plant models against the thesis's own equations and numbers."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from simulation import kernel
from simulation.analysis import plant_jacobian
from simulation.controllers.solenoid import balance_model
from simulation.loop import Loop
from simulation.plants import PLANTS, build_plant
from simulation.plants import dual_solenoid as ds
from simulation.plants.dual_solenoid import DualSolenoidParams
from simulation.plants.piezo_cruciform import PiezoCruciformParams, closed_loop_matrices
from tests.simulation.helpers import make


def test_balance_model_4_39_eigenvalues_and_unit_dc_gain() -> None:
    # (4.39) with Bal = 4 V, K = 7500, K_MO = 0.8615 and (4.24): the thesis withholds the eigenvalues.
    model = balance_model(DualSolenoidParams(), 4.0, 7500.0, 0.8615)
    poles = sorted(np.linalg.eigvals(model.a), key=lambda p: p.imag)
    assert poles[1].real == pytest.approx(-886.63, abs=0.01)
    assert poles[2].real == pytest.approx(-3.4359, abs=1e-3)
    assert poles[2].imag == pytest.approx(100.414, abs=1e-2)
    omega = abs(poles[2])
    assert -poles[2].real / omega == pytest.approx(0.0342, abs=1e-4)  # "about 3 %"
    # K_MO = 0.8615 is exactly the modify gain that makes the loop's DC gain one.
    assert model.dc_gain == pytest.approx(1.0, abs=1e-4)


def test_numerical_linearization_of_4_20_agrees_with_4_39() -> None:
    plant = build_plant("dual_solenoid", DualSolenoidParams())
    bal, k, k_mo = 4.0, 7500.0, 0.8615
    x_op = plant.rest_state(0.0, np.array([bal, bal]))
    a, b = plant_jacobian(plant, x_op, np.array([bal, bal]))
    # close the balance law u1 = Bal - K (K_MO r - x), u2 = Bal + K (K_MO r - x) around x = 0
    a_cl = a + b @ np.array([[k, 0, 0, 0], [-k, 0, 0, 0]])
    expected = np.linalg.eigvals(balance_model(plant.params, bal, k, k_mo).a)  # type: ignore[arg-type]
    found = np.linalg.eigvals(a_cl)
    # the 4-state loop has (4.39)'s three poles plus the decoupled common-mode current pole -R d / beta0
    common = -100 * 3.85e-3 / 4.4e-4
    for p in [*expected, common]:
        assert np.min(np.abs(found - p)) < 1e-3 * abs(p)


def test_piezo_open_loop_closed_with_identification_gain_is_5_4() -> None:
    params = PiezoCruciformParams()
    a_cl, b_cl, c = closed_loop_matrices(params)
    assert a_cl[2, 0] == pytest.approx(-1.18e7) and a_cl[2, 2] == pytest.approx(-549.9)
    assert a_cl[3, 1] == pytest.approx(-1.06e8) and a_cl[3, 3] == pytest.approx(-103.11)
    assert b_cl[2, 0] == pytest.approx(1.12e7) and b_cl[3, 0] == pytest.approx(3.02e7)
    plant = build_plant("piezo_cruciform", params)
    a_ol, b_ol = plant_jacobian(plant, plant.rest_state(0.0, np.zeros(1)), np.zeros(1))
    closed = a_ol - 0.3 * b_ol @ c
    assert np.allclose(
        np.sort_complex(np.linalg.eigvals(closed)), np.sort_complex(np.linalg.eigvals(a_cl)), rtol=1e-6
    )


def test_c2d_of_5_4_reproduces_the_coefficients_of_5_12() -> None:
    a, b, c = closed_loop_matrices(PiezoCruciformParams())
    tf = ct.tf(ct.c2d(ct.ss(a, b, c, 0), 1e-4, "zoh"))
    num, den = tf.num[0][0], tf.den[0][0]
    # the printed coefficients are rounded: they agree to within 0.006 (3.8151 against 3.81)
    assert np.allclose(den, [1, -2.855, 3.81, -2.782, 0.9368], atol=6e-3)
    assert np.allclose(num[-4:], [0.1918, -0.1172, -0.1217, 0.1825], atol=4e-4)


def test_friction_oscillator_sticks_without_chattering() -> None:
    # a step too small to overcome Coulomb friction (|w^2 r| < F_c): the plant never moves
    plant, ctrl = make("friction_oscillator", "open_loop", {"coulomb": 1.5})
    block = Loop(plant, ctrl, 10_000).run(np.full(2000, 1e-4))
    assert np.all(block.position == 0.0)
    # a step that moves it: it stops at a stick-slip rest inside the friction band, and its velocity
    # changes sign only at the few genuine reversals (no chattering around v = 0)
    loop = Loop(plant, ctrl, 10_000)
    block = loop.run(np.full(20_000, 1e-3))
    v = np.diff(block.position)
    reversals = np.count_nonzero(np.diff(np.sign(v[np.abs(v) > 0])) != 0)
    assert reversals < 20
    assert abs(block.position[-1] - 1e-3) <= 1.5 / 100**2 + 1e-12
    assert np.all(block.position[-1000:] == block.position[-1])


def test_solenoid_end_stops_and_currents_never_negative() -> None:
    plant, ctrl = make("dual_solenoid", "on_off", controller_params={"u0": 10.0})
    block = Loop(plant, ctrl, 10_000, initial_position=0.0).run(np.full(5000, 5e-3))
    assert block.position.max() <= 1.5e-3 + 1e-15
    assert block.position[-1] == pytest.approx(1.5e-3)
    loop = Loop(plant, ctrl, 10_000, initial_position=0.0)
    loop.run(np.full(3000, -5e-3))
    assert loop.position == pytest.approx(-1.5e-3)
    assert loop.x[2] >= 0.0 and loop.x[3] >= 0.0


def test_piezo_hysteresis_off_by_default_and_opens_a_loop_when_on() -> None:
    def sweep(hysteresis: bool) -> tuple[np.ndarray, np.ndarray]:
        plant, ctrl = make("piezo_cruciform", "p", {"hysteresis": hysteresis})
        loop = Loop(plant, ctrl, 1e6)
        r = 1e-6 * np.concatenate([np.linspace(0, 1, 20_000), np.linspace(1, 0, 20_000)])
        return r, loop.run(r).position

    _, y_lin = sweep(False)
    _, y_hys = sweep(True)
    up = slice(5000, 15000)
    # linear model: rising and falling branches coincide (quasi-static sweep)
    assert np.max(np.abs(y_lin[up] - y_lin[::-1][up])) < 0.02e-6
    # Bouc-Wen: the falling branch lies above the rising one (a hysteresis loop)
    assert np.mean(y_hys[::-1][up] - y_hys[up]) > 0.02e-6


def test_piezo_creep_keeps_moving_after_the_step() -> None:
    plant, ctrl = make("piezo_cruciform", "p", {"creep": True})
    block = Loop(plant, ctrl, 1e5).run(np.full(100_000, 1e-6))
    early, late = block.position[2000], block.position[-1]
    assert late > early * 1.02


@pytest.mark.parametrize("name", list(PLANTS))
def test_unknown_plant_parameter_is_refused(name: str) -> None:
    with pytest.raises(ValueError, match="no_such"):
        PLANTS[name][0](no_such=1.0)


def _held(static: float | None, volts: float, coulomb: float = 0.5, seconds: float = 0.05) -> np.ndarray:
    """Positions (m) of the compiled dual solenoid at rest at x = 0 with solenoid 2 held at ``volts``
    (its current at u/R from the start), every 1 ms."""
    params = DualSolenoidParams(coulomb=coulomb, static=static)
    plant = build_plant("dual_solenoid", params)
    u = np.array([0.0, volts])
    x, aux = plant.rest_state(0.0, u), np.zeros(1)
    out = []
    for _ in range(round(seconds / 1e-3)):
        kernel.advance(ds.KIND, plant.p, x, u, aux, 1e-3, 20)
        out.append(x[0])
    return np.array(out)


def _pull(volts: float) -> float:
    """The magnetic acceleration (m/s^2) of solenoid 2 at u/R on the plunger at x = 0, (4.20)."""
    p = DualSolenoidParams()
    return p.beta0 * (volts / p.resistance) ** 2 / (2 * p.mass * p.d**2)


def test_solenoid_static_friction_holds_until_breakaway() -> None:
    # 3 V pulls 0.89 m/s^2, 4 V 1.58 m/s^2: between and above F_c = 0.5 and F_s = 1.2
    assert 0.5 < _pull(3.0) < 1.2 < _pull(4.0)
    assert np.all(_held(1.2, 3.0) == 0.0)  # |force| < static: stuck for good
    assert _held(None, 3.0)[-1] > 1e-4  # plain Coulomb friction (static = coulomb): it slides
    moved = _held(1.2, 4.0)
    assert moved[0] > 0.0 and np.all(np.diff(moved) > 0.0)  # above static: it breaks away
    # once sliding, the friction falls towards F_c: it moves faster than under F_c = F_s = 1.2
    assert moved[-1] > _held(1.2, 4.0, coulomb=1.2)[-1]


def test_solenoid_static_equal_to_coulomb_changes_nothing() -> None:
    spec_params = {"coulomb": 0.72}
    runs = []
    for extra in ({}, {"static": 0.72}, {"static": 0.72, "stribeck_velocity": 0.05}):
        plant, ctrl = make("dual_solenoid", "mrzvb", {**spec_params, **extra})
        runs.append(Loop(plant, ctrl, 500, initial_position=-0.65e-3).run(np.full(500, 0.3e-3)))
    for other in runs[1:]:
        assert np.array_equal(other.position, runs[0].position)  # bit-identical
    with pytest.raises(ValueError, match="static"):
        build_plant("dual_solenoid", DualSolenoidParams(coulomb=1.3, static=0.72))
