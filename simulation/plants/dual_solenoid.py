"""Push-pull dual solenoid micro-positioner, (4.13)-(4.20) with the identified parameters (4.24).

State ``[x, v, i1, i2]`` (m, m/s, A, A), ``x = 0`` mid-travel, ``|x| <= x_max`` with inelastic end
stops; inputs ``[u1, u2]`` (V, unipolar: a solenoid only pulls, so currents never go negative).
Solenoid 2 pulls towards +x, solenoid 1 towards -x:
``dv/dt = beta0 i2^2 / (2 m (d - x)^2) - beta0 i1^2 / (2 m (d + x)^2) - F_v v - F_c sgn(v)``,
``di1/dt = (u1 - R i1)(d + x) / beta0 + i1 v / (d + x)``,
``di2/dt = (u2 - R i2)(d - x) / beta0 - i2 v / (d - x)``.
As in (4.19)/(4.20) and (4.39), ``F_v`` and ``F_c`` enter the acceleration directly (per unit mass).

Static friction (optional, off by default): at rest the plunger sticks while the friction-free
acceleration is within ``F_s >= F_c``; sliding, the friction falls from ``F_s`` to ``F_c`` with the
Stribeck curve ``F_c + (F_s - F_c) exp(-(v / v_s)^2)``. With ``F_s = F_c`` (the default) it is the
Coulomb friction above, unchanged.
"""

from __future__ import annotations

import numpy as np

from simulation.jit import no_refcount
from simulation.params import Params, quantity
from simulation.plants.base import FloatArray, PlantModel

KIND = 1
D, X_MAX, RESISTANCE, BETA0, MASS, VISCOUS, COULOMB, STATIC, STRIBECK = range(9)


class DualSolenoidParams(Params):
    """Parameters of the dual solenoid; defaults are (4.24) and the friction of Section 7.1.3."""

    d: float = quantity(3.85e-3, "m", "Gap constant d = x_max + d_0, (4.17)/(4.24)", gt=0.0)
    x_max: float = quantity(1.5e-3, "m", "Half travel: the end stops are at -x_max and +x_max", gt=0.0)
    resistance: float = quantity(100.0, "ohm", "Coil resistance R, (4.24)", gt=0.0)
    beta0: float = quantity(4.4e-4, "N m^2/A^2", "Magnetic constant beta_0, (4.24)", gt=0.0)
    mass: float = quantity(0.015, "kg", "Plunger mass m, (4.24)", gt=0.0)
    viscous: float = quantity(18.5, "1/s", "Viscous friction F_v (per unit mass), (4.24)", ge=0.0)
    coulomb: float = quantity(0.72, "m/s^2", "Coulomb friction F_c (per unit mass), Section 7.1.3", ge=0.0)
    static: float | None = quantity(
        None,
        "m/s^2",
        "Static friction F_s (per unit mass), >= F_c: the plunger at rest breaks away only above it "
        "(default: equal to F_c, plain Coulomb friction)",
        ge=0.0,
    )
    stribeck_velocity: float = quantity(
        1e-3, "m/s", "Stribeck velocity v_s: sliding friction F_c + (F_s - F_c) exp(-(v/v_s)^2)", gt=0.0
    )
    supply: float = quantity(10.0, "V", "Highest coil drive voltage (the DAQ's +10 V range)", gt=0.0)


@no_refcount
def axis_derivatives(
    p: FloatArray, pk: int, w: FloatArray, s: int, d: int, xk: int, u1: float, u2: float
) -> None:
    """Derivative (4.20) of the states ``xk ... xk + 3`` in row ``s`` of ``w`` into row ``d``, with the
    parameters from slot ``pk`` of ``p`` and coil voltages ``u1``, ``u2`` (V), without Coulomb friction
    (the kernel adds it), SI units."""
    beta, r = p[pk + BETA0], p[pk + RESISTANCE]
    x, v, i1, i2 = w[s, xk], w[s, xk + 1], w[s, xk + 2], w[s, xk + 3]
    g1 = p[pk + D] + x
    g2 = p[pk + D] - x
    w[d, xk] = v
    w[d, xk + 1] = (
        beta * (i2 * i2 / (g2 * g2) - i1 * i1 / (g1 * g1)) / (2.0 * p[pk + MASS]) - p[pk + VISCOUS] * v
    )
    w[d, xk + 2] = (u1 - r * i1) * g1 / beta + i1 * v / g1
    w[d, xk + 3] = (u2 - r * i2) * g2 / beta - i2 * v / g2


@no_refcount
def derivatives(p: FloatArray, w: FloatArray, s: int, u: FloatArray, d: int) -> None:
    """Derivative (4.20) of the state in row ``s`` of ``w`` into row ``d``, without Coulomb friction
    (the kernel adds it), SI units."""
    axis_derivatives(p, 0, w, s, d, 0, u[0], u[1])


@no_refcount
def axis_constrain(p: FloatArray, pk: int, w: FloatArray, s: int, xk: int) -> None:
    """End stops (inelastic: the plunger stops at the stop) and non-negative currents, on the states
    ``xk ... xk + 3`` of row ``s``, parameters from slot ``pk``."""
    if w[s, xk] > p[pk + X_MAX]:
        w[s, xk] = p[pk + X_MAX]
        w[s, xk + 1] = min(w[s, xk + 1], 0.0)
    elif w[s, xk] < -p[pk + X_MAX]:
        w[s, xk] = -p[pk + X_MAX]
        w[s, xk + 1] = max(w[s, xk + 1], 0.0)
    w[s, xk + 2] = max(w[s, xk + 2], 0.0)
    w[s, xk + 3] = max(w[s, xk + 3], 0.0)


@no_refcount
def constrain(p: FloatArray, w: FloatArray, s: int) -> None:
    """End stops (inelastic: the plunger stops at the stop) and non-negative currents, on row ``s``."""
    axis_constrain(p, 0, w, s, 0)


def vector(params: DualSolenoidParams) -> FloatArray:
    """The kernel's parameter vector of one dual solenoid (slots ``D`` ... ``STRIBECK``)."""
    static = params.coulomb if params.static is None else params.static
    p = np.array(
        [
            params.d,
            params.x_max,
            params.resistance,
            params.beta0,
            params.mass,
            params.viscous,
            params.coulomb,
            static,
            params.stribeck_velocity,
        ]
    )
    if params.x_max >= params.d:
        raise ValueError("x_max: must be smaller than d (the gap constant d = x_max + d_0)")
    if static < params.coulomb:
        raise ValueError(f"static: must be >= coulomb ({params.coulomb:g} m/s^2), got {static:g}")
    return p


def rest_state(params: DualSolenoidParams, position: float, u: FloatArray) -> FloatArray:
    """``[x, v, i1, i2]`` at rest at ``position`` (m, clipped to the travel) with coil voltages ``u`` (V)."""
    i = np.maximum(np.asarray(u, dtype=float), 0.0) / params.resistance
    return np.array([np.clip(position, -params.x_max, params.x_max), 0.0, i[0], i[1]])


def build(params: DualSolenoidParams) -> PlantModel:
    """The kernel-ready model of the dual solenoid."""
    p = vector(params)

    def rest(position: float, u: FloatArray) -> FloatArray:
        return rest_state(params, position, u)

    return PlantModel(
        name="dual_solenoid",
        kind=KIND,
        params=params,
        p=p,
        n_states=4,
        inputs=("u1", "u2"),
        input_units=("V", "V"),
        input_low=np.zeros(2),
        input_high=np.full(2, params.supply),
        max_step=5e-5,
        default_sample_rate=10_000.0,
        c=np.array([1.0, 0.0, 0.0, 0.0]),
        linear_states=(0, 1, 2, 3),
        derivatives=derivatives,
        rest_state=rest,
    )
