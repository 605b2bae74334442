"""The hybrid XY stage (Figure 6.1) as the compiled kernel integrates it."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from simulation import kernel
from simulation.analysis import plant_jacobian
from simulation.controllers.base import ControllerDesign
from simulation.instruments import FotonicCalibration, FotonicParams
from simulation.loop import HOLD_PARAMS, Loop
from simulation.plants import build_plant
from simulation.plants import hybrid_xy as hx
from simulation.plants import piezo_cruciform as pz
from simulation.plants.base import FloatArray, PlantModel
from simulation.plants.dual_solenoid import DualSolenoidParams
from simulation.plants.piezo_cruciform import PiezoCruciformParams

DT = 1e-4  # s: the DSP's 10 kHz
NSUB = 4  # 25 us sub-steps, the piezo's max_step


def hybrid(**params: Any) -> PlantModel:
    return build_plant("hybrid_xy", hx.HybridXYParams(**params))


def simulate(
    plant: PlantModel, u: FloatArray, x0: FloatArray | None = None, dt: float = DT, nsub: int = NSUB
) -> FloatArray:
    """States after each sample (samples x states) with ``u[n]`` held over sample ``n``."""
    x = plant.rest_state(0.0, np.zeros(plant.n_inputs)) if x0 is None else x0.copy()
    aux = kernel.friction_state(plant.kind)
    states = np.empty((u.shape[0], plant.n_states))
    for n in range(u.shape[0]):
        kernel.advance(plant.kind, plant.p, x, np.ascontiguousarray(u[n]), aux, dt, nsub)
        states[n] = x
    return states


def coil_voltages(n: int, seed: int) -> FloatArray:
    """Push-pull voltages (V) that move a solenoid back and forth, stick it and run it into a stop."""
    t = np.arange(n) * DT
    swing = 3.0 * np.sin(2 * np.pi * 4.0 * t) + np.random.default_rng(seed).normal(0.0, 0.5, n)
    return np.clip(np.stack([4.0 - swing, 4.0 + swing], axis=1), 0.0, 10.0)


def test_at_rest_it_stays_at_rest() -> None:
    plant = hybrid()
    assert np.all(simulate(plant, np.zeros((2000, 6))) == 0.0)
    # balanced coils, both piezo axes driven: the rest state with those inputs held does not move
    u = np.array([4.0, 4.0, 3.0, 3.0, 3e-6, -2e-6])
    x0 = hx.rest_xy(plant.params, (0.4e-3, -0.2e-3), u)  # type: ignore[arg-type]
    states = simulate(plant, np.tile(u, (2000, 1)), x0)
    assert np.all(states[:, : hx.FX] == x0[: hx.FX])  # the coarse stages are stuck exactly
    assert np.max(np.abs(states - x0)) < 1e-15


@pytest.mark.parametrize("friction", [{}, {"coulomb": 0.5, "static": 1.2, "stribeck_velocity": 2e-3}])
def test_each_solenoid_reproduces_the_dual_solenoid_bit_for_bit(friction: dict[str, float]) -> None:
    solenoid = DualSolenoidParams(**friction)
    plant, single = hybrid(coarse_x=solenoid, coarse_y=solenoid), build_plant("dual_solenoid", solenoid)
    for axis, cols, start in (("x", slice(0, 2), hx.CX), ("y", slice(2, 4), hx.CY)):
        v = coil_voltages(4000, seed=1 if axis == "x" else 2)
        u = np.zeros((v.shape[0], 6))
        u[:, cols] = v
        both = simulate(plant, u)
        alone = simulate(single, v)
        assert np.array_equal(both[:, start : start + 4], alone), axis
        assert np.ptp(alone[:, 0]) > 1e-3 and np.any(np.abs(alone[:, 0]) == 1.5e-3)  # travel and a stop
        assert np.count_nonzero(np.diff(alone[:, 0]) == 0.0) > 10  # it sticks at times


@pytest.mark.parametrize("nonlinear", [False, True])
def test_each_piezo_axis_reproduces_the_piezo_cruciform_bit_for_bit(nonlinear: bool) -> None:
    fine = PiezoCruciformParams(hysteresis=nonlinear, creep=nonlinear)
    plant, single = hybrid(fine_x=fine, fine_y=fine), build_plant("piezo_cruciform", fine)
    rng = np.random.default_rng(3)
    drive = np.repeat(rng.uniform(-5e-6, 5e-6, 40), 50)[:, None]  # held steps of the drive, m
    alone = simulate(single, drive)
    for column, start in ((4, hx.FX), (5, hx.FY)):
        u = np.zeros((drive.shape[0], 6))
        u[:, column] = drive[:, 0]
        both = simulate(plant, u)
        assert np.array_equal(both[:, start : start + pz.N_STATES], alone)
        assert np.all(both[:, : hx.FX] == 0.0)  # the coarse stages, undriven, never move


def test_a_coarse_move_rings_the_fine_stage_at_its_third_mode() -> None:
    plant = hybrid()
    dt = 1e-5
    u = np.zeros((10_000, 6))
    u[:300, 1] = 10.0  # a 3 ms push on x: the plunger slides about 0.17 mm, then friction stops it
    states = simulate(plant, u, dt=dt, nsub=1)
    coarse_v, fine = states[:, hx.CX + 1], states[:, hx.FX] + states[:, hx.FX + 1]
    stopped = int(np.flatnonzero(coarse_v != 0.0)[-1]) + 1
    assert np.all(coarse_v[stopped:] == 0.0) and 0.1e-3 < states[-1, hx.CX] < 0.5e-3  # stuck, not at a stop
    # while it accelerates the frame drags the fine stage (165 nm per m/s^2); the step of the frame's
    # acceleration when friction sticks it leaves the fine stage ringing
    assert np.max(np.abs(fine[:stopped])) > 1e-6 and np.max(np.abs(fine[stopped:])) > 50e-9
    ring = fine[stopped + 2000 :]  # 20 ms on: the 10 %-damped first mode has died, the third rings
    assert 1e-10 < np.max(np.abs(ring)) < 1e-8
    crossings = np.flatnonzero(np.diff(np.sign(ring)) != 0)
    frequency = (len(crossings) - 1) / (2 * (crossings[-1] - crossings[0]) * dt)
    a_ol, _, _ = pz.open_loop_matrices(PiezoCruciformParams())
    third = max(abs(np.linalg.eigvals(a_ol).imag)) / (2 * np.pi)  # 1570 Hz, damping 0.53 %
    assert frequency == pytest.approx(third, rel=0.005)
    # without the frame's participation the same move leaves the fine stage exactly still
    still = simulate(hybrid(participation_1=0.0, participation_2=0.0), u, dt=dt, nsub=1)
    assert np.all(still[:, hx.FX : hx.FY + pz.N_STATES] == 0.0)
    assert np.array_equal(still[:, : hx.FX], states[:, : hx.FX])


@pytest.mark.parametrize("kappa", [0.01, 0.05, -0.02])
def test_the_cross_axis_coupling_moves_y_in_proportion(kappa: float) -> None:
    plant = hybrid(cross_coupling=kappa)
    u = np.zeros((3000, 6))
    u[:, 4] = 5e-6
    states = simulate(plant, u)
    out = plant.outputs(states[-1])
    assert out["fine_x"] == pytest.approx(pz.dc_gain(PiezoCruciformParams()) * 5e-6, rel=1e-6)
    assert out["fine_y"] / out["fine_x"] == pytest.approx(kappa, rel=1e-6)
    assert out["coarse_y"] == 0.0 and out["position_y"] == out["fine_y"]


def test_the_fine_stage_stops_at_its_travel_limits() -> None:
    params = hx.HybridXYParams()
    plant = build_plant("hybrid_xy", params)
    stroke = hx.fine_range(params)[0]
    assert stroke == pytest.approx(1.959 * 12.5e-6, rel=1e-3)  # (5.4)'s open-loop gain at +-500 V
    for drive in (1.0, 2.0, 100.0):  # at, twice and far beyond the amplifier's rails
        for sign in (1.0, -1.0):
            u = np.zeros((3000, 6))
            u[:, 4] = sign * drive * params.drive_limit
            fine_x = plant.outputs(simulate(plant, u)[-1])["fine_x"]
            assert fine_x == pytest.approx(sign * stroke, rel=1e-6)
    assert np.array_equal(plant.input_high[4:], [params.drive_limit] * 2)


def test_the_single_output_loop_closes_on_the_target_x() -> None:
    plant = hybrid()
    outputs = np.array([0.0, 6.0, 0.0, 0.0, 4e-6, 0.0])
    loop = Loop(plant, ControllerDesign("hold", kernel.CTRL_HOLD, outputs, HOLD_PARAMS), 10_000)
    block = loop.run(np.zeros(500))
    out = plant.outputs(loop.x)
    assert block.position[-1] != 0.0
    assert out["position_x"] == pytest.approx(out["coarse_x"] + out["fine_x"], abs=1e-18)
    assert loop.position == out["position_x"] and out["coarse_x"] > 1e-5 and out["fine_x"] > 1e-6


def test_the_sensors_read_each_axis_within_its_range() -> None:
    params = hx.HybridXYParams()
    chains = hx.sensors(params, 10_000.0)
    x = np.linspace(-1.5e-3, 1.5e-3, 3001)
    # the 12-bit converter's 4.9 mV on (6.1)'s 0.53-1.74 V/mm: steps of 2.8-9.3 um, the "6 um resolution"
    assert np.max(np.abs(chains["coarse_x"].process(x) - x)) == pytest.approx(4.6e-6, abs=0.1e-6)
    # the printed inverse (6.2) misses (6.1) by up to 61 um: more than the fine stage's whole stroke
    printed = FotonicCalibration(FotonicParams()).round_trip_error()
    assert printed > 2 * hx.fine_range(params)[0]
    fine = chains["fine_x"].process(np.full(20_000, 3.0e-5))  # past the ADE's +-25 um, held 2 s
    assert fine[-1] == pytest.approx(25e-6, rel=1e-3)
    small = hx.sensors(params, 10_000.0)["fine_y"].process(np.full(20_000, 12.3456e-9))
    assert small[-1] == pytest.approx(12e-9, abs=4e-10)  # 1 nm steps


@pytest.mark.parametrize(
    ("values", "where"),
    [
        ({"cross_coupling": 1.5}, "cross_coupling"),
        ({"drive_limit": 0.0}, "drive_limit"),
        ({"participation_1": float("nan")}, "participation_1"),
        ({"coarse_y": {"mass": -1.0}}, "coarse_y.mass"),
        ({"fine_x": {"zeta_2": -0.1}}, "fine_x.zeta_2"),
        ({"coarse_x": {"x_max": 4e-3}}, "coarse_x.x_max"),
        ({"coarse_y": {"x_max": 2e-3, "d": 5e-3}}, "coarse_y.x_max"),
        ({"coarse_x": {"coulomb": 1.3, "static": 0.72}}, "coarse_x.static"),
        ({"mass": 0.1}, "mass"),
    ],
)
def test_parameter_errors_name_the_field(values: dict[str, Any], where: str) -> None:
    with pytest.raises(ValidationError) as info:
        hx.HybridXYParams(**values)
    named = {".".join(str(part) for part in e["loc"]) for e in info.value.errors()}
    assert where in named or any(where in e["msg"] for e in info.value.errors())


def test_the_linearization_carries_the_frame_coupling_and_each_axis() -> None:
    params = hx.HybridXYParams()
    plant = build_plant("hybrid_xy", params)
    u = np.array([4.0, 4.0, 4.0, 4.0, 0.0, 0.0])
    a, b = plant_jacobian(plant, hx.rest_xy(params, (0.0, 0.0), u), u)
    single = build_plant("dual_solenoid", params.coarse_x)
    a_s, _ = plant_jacobian(single, single.rest_state(0.0, u[:2]), u[:2])
    idx = list(plant.linear_states)
    cx, cy = [idx.index(hx.CX + i) for i in range(4)], [idx.index(hx.CY + i) for i in range(4)]
    fx, fy = [idx.index(hx.FX + i) for i in range(4)], [idx.index(hx.FY + i) for i in range(4)]
    for c in (cx, cy):
        assert np.allclose(a[np.ix_(c, c)], a_s, rtol=1e-6)
    a_ol, b_ol, _ = pz.open_loop_matrices(PiezoCruciformParams())
    gamma = np.array([0.0, 0.0, params.participation_1, params.participation_2])
    for c, f, col in ((cx, fx, 4), (cy, fy, 5)):
        assert np.allclose(a[np.ix_(f, f)], a_ol, rtol=1e-6)
        # the fine modes feel minus Gamma times the coarse stage's acceleration row, and nothing else
        assert np.allclose(a[np.ix_(f, c)], -np.outer(gamma, a[c[1], c]), rtol=1e-6, atol=1e-6)
        assert np.allclose(b[f, col], b_ol[:, 0], rtol=1e-6)
        assert np.allclose(b[f, 9 - col], params.cross_coupling * b_ol[:, 0], rtol=1e-6)
    assert np.all(a[np.ix_(cx, cy + fx + fy)] == 0.0) and np.all(a[np.ix_(cy, cx + fx + fy)] == 0.0)


def test_an_end_stop_jolts_the_fine_stage() -> None:
    params = hx.HybridXYParams(coarse_x={"coulomb": 0.0})
    plant = build_plant("hybrid_xy", params)
    u = np.zeros((3000, 6))
    u[:, 1] = 10.0  # full push on x into the +1.5 mm stop
    states = simulate(plant, u, dt=1e-5, nsub=1)
    hit = int(np.flatnonzero(states[:, hx.CX] == params.coarse_x.x_max)[0])
    before, after = states[hit - 1], states[hit]
    # the plunger stops dead; the modes keep (almost) the frame's lost velocity, Gamma_i times it
    jolt = after[hx.FX + 2 : hx.FX + 4] - before[hx.FX + 2 : hx.FX + 4]
    expected = np.array([params.participation_1, params.participation_2]) * before[hx.CX + 1]
    assert after[hx.CX + 1] == 0.0 and before[hx.CX + 1] > 0.05
    assert np.allclose(jolt, expected, rtol=0.05)
    assert (
        np.max(np.abs(states[hit:, hx.FX] + states[hit:, hx.FX + 1])) > 10e-6
    )  # more than 40 % of the stroke
