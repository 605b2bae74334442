"""The two-axis hybrid positioner of Figure 6.1: two dual solenoids carrying the cruciform piezo.

The x dual solenoid (cores on the base) moves a stage that carries the y dual solenoid's cores; the y
plunger carries the piezo's frame (Section 6.1). Each solenoid is (4.13)-(4.24) with its own stick-slip
friction (static friction and the Stribeck curve included, as in ``dual_solenoid``), each piezo axis
the open-loop actuator of (5.3)/(5.4) (see ``piezo_cruciform``), its drive mixed with the other
axis's by the cruciform's cross-axis coupling ``kappa``: ``d_x = sat(u_x) + kappa sat(u_y)``,
``d_y = sat(u_y) + kappa sat(u_x)``, ``sat`` the amplifier's rails. The piezo's modal displacements
are relative to its frame, which accelerates with its coarse stage: ``dv_i/dt = (5.3 open loop) -
Gamma_i a_c`` for mode ``i`` and coarse acceleration ``a_c`` (after friction, and as a velocity jump
``-Gamma_i dv_c`` when the plunger hits an end stop). The fine stage does not act back on the coarse
(its moving mass is the target's, a small part of the plunger's).

State (26): ``[x, v_x, i1_x, i2_x, y, v_y, i1_y, i2_y]`` (m, m/s, A, A), then the piezo's 9 states of
x and of y (``piezo_cruciform``). Inputs ``[u1_x, u2_x, u1_y, u2_y, u_x, u_y]``: coil voltages (V) and
input-referred piezo drives (m). The target's position per axis is coarse + fine.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import model_validator

from simulation.instruments import (
    CapacitanceCalibration,
    CapacitanceParams,
    CapacitanceSensor,
    Converter,
    ConverterParams,
    FotonicCalibration,
    FotonicParams,
    FotonicSensor,
    SensorChain,
)
from simulation.jit import no_refcount
from simulation.params import Params, quantity
from simulation.plants import dual_solenoid as ds
from simulation.plants import piezo_cruciform as pz
from simulation.plants.base import FloatArray, PlantModel

KIND = 3
N_DS, N_PZ = ds.STRIBECK + 1, pz.TAU3 + 1  # parameter slots of one dual solenoid and of one piezo axis
PX, PY, QX, QY = 0, N_DS, 2 * N_DS, 2 * N_DS + N_PZ  # their first slots in p
CROSS, GAMMA1, GAMMA2, DRIVE_LIMIT = range(2 * N_DS + 2 * N_PZ, 2 * N_DS + 2 * N_PZ + 4)
CX, CY, FX, FY = 0, 4, 8, 8 + pz.N_STATES  # first states of each part
N_STATES = FY + pz.N_STATES
FRICTION = tuple((c, c + 1, q + ds.COULOMB, q + ds.STATIC, q + ds.STRIBECK) for c, q in ((CX, PX), (CY, PY)))
"""The two coarse stages' stick-slip degrees of freedom (see ``simulation.kernel.Friction``)."""
OUTPUTS = ("position_x", "position_y", "coarse_x", "coarse_y", "fine_x", "fine_y")
ADE_FULL_SCALE = 10.0  # V: the ADE 3800's output span, read by the DSP's +-10 V converter


class HybridXYParams(Params):
    """Parameters of the hybrid stage; the thesis identified one solenoid and one piezo axis, and the
    defaults give every axis those values (docs/models.md, "Hybrid XY stage")."""

    coarse_x: ds.DualSolenoidParams = quantity(
        ds.DualSolenoidParams(), "", "x dual solenoid, (4.24); its mass is the whole moving mass on x"
    )
    coarse_y: ds.DualSolenoidParams = quantity(
        ds.DualSolenoidParams(), "", "y dual solenoid on the x stage, (4.24); carries the piezo's frame"
    )
    fine_x: pz.PiezoCruciformParams = quantity(pz.PiezoCruciformParams(), "", "Piezo x axis, (5.4)")
    fine_y: pz.PiezoCruciformParams = quantity(pz.PiezoCruciformParams(), "", "Piezo y axis, (5.4)")
    cross_coupling: float = quantity(
        0.01,
        "1",
        "Cruciform cross-axis coupling kappa: share of one axis's drive felt by the other",
        gt=-1.0,
        lt=1.0,
    )
    participation_1: float = quantity(
        4.0 / math.pi, "1", "Frame acceleration's participation Gamma_1 in the first mode (4/pi)"
    )
    participation_2: float = quantity(
        -4.0 / (3.0 * math.pi),
        "1",
        "Frame acceleration's participation Gamma_2 in the third mode (-4/(3 pi))",
    )
    drive_limit: float = quantity(
        12.5e-6, "m", "Largest input-referred piezo drive: Table 6.1's +-500 V at 100 V/V, 2.5 um/V", gt=0.0
    )
    coarse_sensor: FotonicParams = quantity(
        FotonicParams(calibration="exact"), "", "Fotonic sensor of each coarse axis, (6.1) inverted exactly"
    )
    fine_sensor: CapacitanceParams = quantity(
        CapacitanceParams(), "", "ADE 3800 of each fine axis, on the piezo's frame (6.3.2)"
    )

    @model_validator(mode="after")
    def _consistent(self) -> HybridXYParams:
        for axis in ("coarse_x", "coarse_y"):
            stage: ds.DualSolenoidParams = getattr(self, axis)
            if stage.x_max >= stage.d:
                raise ValueError(f"{axis}.x_max: must be smaller than {axis}.d (d = x_max + d_0)")
            if stage.static is not None and stage.static < stage.coulomb:
                raise ValueError(f"{axis}.static: must be >= {axis}.coulomb")
            if stage.x_max > self.coarse_sensor.half_travel:
                raise ValueError(
                    f"{axis}.x_max: beyond the Fotonic's calibrated span coarse_sensor.half_travel"
                )
        return self


@no_refcount
def _drives(p: FloatArray, u: FloatArray) -> tuple[float, float]:
    """The piezo drives of x and y (m): each channel at the amplifier's rails, then mixed by kappa."""
    lim = p[DRIVE_LIMIT]
    ux = min(max(u[4], -lim), lim)
    uy = min(max(u[5], -lim), lim)
    return ux + p[CROSS] * uy, uy + p[CROSS] * ux


@no_refcount
def derivatives(p: FloatArray, w: FloatArray, s: int, u: FloatArray, d: int) -> None:
    """Derivative of the state in row ``s`` of ``w`` into row ``d``, without the coarse stages' Coulomb
    friction (the kernel adds it) and without the frame's acceleration (``couple`` adds it), SI units."""
    ds.axis_derivatives(p, PX, w, s, d, CX, u[0], u[1])
    ds.axis_derivatives(p, PY, w, s, d, CY, u[2], u[3])
    dx, dy = _drives(p, u)
    pz.axis_derivatives(p, QX, w, s, d, FX, dx)
    pz.axis_derivatives(p, QY, w, s, d, FY, dy)


@no_refcount
def couple(p: FloatArray, w: FloatArray, k: int) -> None:
    """Add the frame's acceleration (the coarse stages' accelerations in row ``k``, friction included)
    to the piezo's modal accelerations in row ``k``."""
    ax, ay = w[k, CX + 1], w[k, CY + 1]
    w[k, FX + 2] -= p[GAMMA1] * ax
    w[k, FX + 3] -= p[GAMMA2] * ax
    w[k, FY + 2] -= p[GAMMA1] * ay
    w[k, FY + 3] -= p[GAMMA2] * ay


@no_refcount
def free_derivatives(p: FloatArray, w: FloatArray, s: int, u: FloatArray, d: int) -> None:
    """The friction-free right-hand side, the frame's acceleration included (for linearization)."""
    derivatives(p, w, s, u, d)
    couple(p, w, d)


@no_refcount
def constrain(p: FloatArray, w: FloatArray, s: int) -> None:
    """End stops and non-negative currents of both solenoids on row ``s``; a plunger stopped at its stop
    jolts the piezo's frame, whose modes take the velocity jump."""
    vx, vy = w[s, CX + 1], w[s, CY + 1]
    ds.axis_constrain(p, PX, w, s, CX)
    ds.axis_constrain(p, PY, w, s, CY)
    jx, jy = w[s, CX + 1] - vx, w[s, CY + 1] - vy
    w[s, FX + 2] -= p[GAMMA1] * jx
    w[s, FX + 3] -= p[GAMMA2] * jx
    w[s, FY + 2] -= p[GAMMA1] * jy
    w[s, FY + 3] -= p[GAMMA2] * jy


@no_refcount
def update_input(p: FloatArray, x: FloatArray, u: FloatArray) -> None:
    """Advance each piezo axis's Bouc-Wen state over its drive's jump."""
    dx, dy = _drives(p, u)
    pz.axis_update_input(p, QX, x, FX, dx)
    pz.axis_update_input(p, QY, x, FY, dy)


def vector(params: HybridXYParams) -> FloatArray:
    """The kernel's parameter vector (slots ``PX`` ... ``DRIVE_LIMIT``)."""
    extra = [params.cross_coupling, params.participation_1, params.participation_2, params.drive_limit]
    return np.concatenate(
        [
            ds.vector(params.coarse_x),
            ds.vector(params.coarse_y),
            pz.vector(params.fine_x),
            pz.vector(params.fine_y),
            np.array(extra),
        ]
    )


def output_rows(params: HybridXYParams) -> tuple[tuple[str, FloatArray], ...]:
    """The rows of ``OUTPUTS`` (m): target = coarse + fine per axis; fine is the modal sum (5.5)."""
    rows = {name: np.zeros(N_STATES) for name in OUTPUTS}
    rows["coarse_x"][CX] = rows["coarse_y"][CY] = 1.0
    rows["fine_x"][FX : FX + 2] = rows["fine_y"][FY : FY + 2] = 1.0
    rows["position_x"] = rows["coarse_x"] + rows["fine_x"]
    rows["position_y"] = rows["coarse_y"] + rows["fine_y"]
    return tuple((name, rows[name]) for name in OUTPUTS)


def fine_range(params: HybridXYParams) -> tuple[float, float]:
    """Static stroke (m) of the fine stage in x and y at the drive limit, the other axis undriven."""
    return (pz.dc_gain(params.fine_x) * params.drive_limit, pz.dc_gain(params.fine_y) * params.drive_limit)


def rest_xy(params: HybridXYParams, coarse: tuple[float, float], u: FloatArray) -> FloatArray:
    """The state at rest with the coarse stages at ``coarse`` (m, clipped to the travel) and the inputs
    ``u`` held: coil currents ``u / R``, each piezo axis where its mixed drive holds it."""
    u = np.asarray(u, dtype=float)
    lim = params.drive_limit
    ux, uy = np.clip(u[4], -lim, lim), np.clip(u[5], -lim, lim)
    k = params.cross_coupling
    x = np.zeros(N_STATES)
    x[CX : CX + 4] = ds.rest_state(params.coarse_x, coarse[0], u[0:2])
    x[CY : CY + 4] = ds.rest_state(params.coarse_y, coarse[1], u[2:4])
    for start, fine, drive in ((FX, params.fine_x, ux + k * uy), (FY, params.fine_y, uy + k * ux)):
        x[start : start + pz.N_STATES] = pz.rest_state(fine, pz.dc_gain(fine) * drive)
    return x


def sensors(params: HybridXYParams, sample_rate: float) -> dict[str, SensorChain]:
    """Each axis's sensors, position (m) to reading (m): ``coarse_x``/``coarse_y`` the Fotonic (6.1),
    the DAQ's 12-bit +-10 V converter and the calibration back; ``fine_x``/``fine_y`` the ADE 3800
    (1 kHz, 1 nm, 2.5 um/V) read by a 16-bit +-10 V converter, so it saturates at +-25 um."""

    def coarse() -> SensorChain:
        return SensorChain(
            [FotonicSensor(params.coarse_sensor), Converter(), FotonicCalibration(params.coarse_sensor)]
        )

    def fine() -> SensorChain:
        adc = Converter(ConverterParams(bits=16, full_scale=ADE_FULL_SCALE))
        sensor = CapacitanceSensor(params.fine_sensor, sample_rate=sample_rate)
        return SensorChain([sensor, adc, CapacitanceCalibration(params.fine_sensor)])

    return {"coarse_x": coarse(), "coarse_y": coarse(), "fine_x": fine(), "fine_y": fine()}


def build(params: HybridXYParams) -> PlantModel:
    """The kernel-ready model of the hybrid stage; ``c`` is the target's x position."""
    rows = output_rows(params)
    lim = params.drive_limit

    def rest(position: float, u: FloatArray) -> FloatArray:
        # the fine stage where the held drive puts it, the coarse x stage the rest of the way
        fine_x = pz.dc_gain(params.fine_x) * (
            np.clip(u[4], -lim, lim) + params.cross_coupling * np.clip(u[5], -lim, lim)
        )
        return rest_xy(params, (position - fine_x, 0.0), u)

    def linear(fine: pz.PiezoCruciformParams, start: int) -> tuple[int, ...]:
        return tuple(start + i for i in ((0, 1, 2, 3, 6, 7, 8) if fine.creep else (0, 1, 2, 3)))

    supply_x, supply_y = params.coarse_x.supply, params.coarse_y.supply
    return PlantModel(
        name="hybrid_xy",
        kind=KIND,
        params=params,
        p=vector(params),
        n_states=N_STATES,
        inputs=("u1_x", "u2_x", "u1_y", "u2_y", "u_x", "u_y"),
        input_units=("V", "V", "V", "V", "m", "m"),
        input_low=np.array([0.0, 0.0, 0.0, 0.0, -lim, -lim]),
        input_high=np.array([supply_x, supply_x, supply_y, supply_y, lim, lim]),
        max_step=2.5e-5,
        default_sample_rate=10_000.0,
        c=rows[0][1],
        linear_states=(*range(CX, CY + 4), *linear(params.fine_x, FX), *linear(params.fine_y, FY)),
        derivatives=free_derivatives,
        rest_state=rest,
        output_rows=rows,
    )
