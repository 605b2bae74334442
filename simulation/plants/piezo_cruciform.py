"""Cruciform piezoelectric nano-positioner, one axis: the two-mode model (5.3)/(5.4).

(5.4) was identified with the identification loop ``u = r - k_id y`` closed (``k_id = 0.3``, see
(5.12)), so this plant is the open-loop actuator whose closed loop with that law is exactly (5.4):
``A_ol = A_cl + k_id B C``. State ``[x1, x2, v1, v2, h, u_prev, z1, z2, z3]``: modal displacements
and velocities (m, m/s), the Bouc-Wen hysteresis state ``h`` (m, input-referred), the last input
``u_prev`` (m) and three creep lags ``z`` (m). Input ``u`` (m, the input-referred drive).
Hysteresis and creep are off by default.
"""

from __future__ import annotations

import math

import numpy as np

from simulation.jit import no_refcount
from simulation.params import Params, quantity
from simulation.plants.base import FloatArray, PlantModel

KIND = 2
W1SQ, C1, B1, W2SQ, C2, B2, K_ID, HYST, BW_A, BW_B, BW_G, CREEP, CREEP_G, TAU1, TAU2, TAU3 = range(16)
N_STATES = 9
H, U_PREV, Z1 = 4, 5, 6


class PiezoCruciformParams(Params):
    """Parameters of one axis of the piezo; defaults are the identified matrix (5.4)."""

    omega_1: float = quantity(math.sqrt(1.18e7), "rad/s", "First-mode natural frequency, (5.4)", gt=0.0)
    zeta_1: float = quantity(549.9 / (2 * math.sqrt(1.18e7)), "1", "First-mode damping ratio, (5.4)", ge=0.0)
    gain_1: float = quantity(1.12e7 / 1.18e7, "1", "First-mode DC gain D_1 of the identified loop, (5.4)")
    omega_2: float = quantity(math.sqrt(1.06e8), "rad/s", "Third-mode natural frequency, (5.4)", gt=0.0)
    zeta_2: float = quantity(103.11 / (2 * math.sqrt(1.06e8)), "1", "Third-mode damping ratio, (5.4)", ge=0.0)
    gain_2: float = quantity(3.02e7 / 1.06e8, "1", "Third-mode DC gain D_2 of the identified loop, (5.4)")
    identification_gain: float = quantity(
        0.3, "1", "Gain k_id of the loop u = r - k_id y that (5.4) includes"
    )
    hysteresis: bool = quantity(False, "", "Bouc-Wen hysteresis on the drive (off by default)")
    bw_alpha: float = quantity(0.15, "1", "Bouc-Wen alpha: hysteresis share of the drive", ge=0.0, lt=1.0)
    bw_beta: float = quantity(7.5e5, "1/m", "Bouc-Wen beta", ge=0.0)
    bw_gamma: float = quantity(7.5e5, "1/m", "Bouc-Wen gamma", ge=0.0)
    creep: bool = quantity(
        False, "", "Logarithmic creep (1.3) as three first-order lags (1.4) (off by default)"
    )
    creep_gamma: float = quantity(0.02, "1", "Creep per decade of time, gamma of (1.3)", ge=0.0)
    creep_t0: float = quantity(
        0.01, "s", "Time constant of the first creep lag; the others are 10x and 100x", gt=0.0
    )


@no_refcount
def axis_derivatives(p: FloatArray, pk: int, w: FloatArray, s: int, d: int, xk: int, u: float) -> None:
    """Derivative of one axis's open-loop actuator states ``xk ... xk + 8`` in row ``s`` of ``w`` into row
    ``d``, parameters from slot ``pk`` of ``p``, drive ``u`` (m); hysteresis acts at input changes (see
    ``axis_update_input``)."""
    drive = u - w[s, xk + H]
    w[d, xk + H] = 0.0
    w[d, xk + U_PREV] = 0.0
    for k in range(3):
        w[d, xk + Z1 + k] = 0.0
    if p[pk + CREEP] > 0.0:
        for k in range(3):
            w[d, xk + Z1 + k] = (p[pk + CREEP_G] * drive - w[s, xk + Z1 + k]) / p[pk + TAU1 + k]
            drive += w[s, xk + Z1 + k]
    feedback = drive + p[pk + K_ID] * (w[s, xk] + w[s, xk + 1])
    w[d, xk] = w[s, xk + 2]
    w[d, xk + 1] = w[s, xk + 3]
    w[d, xk + 2] = -p[pk + W1SQ] * w[s, xk] - p[pk + C1] * w[s, xk + 2] + p[pk + B1] * feedback
    w[d, xk + 3] = -p[pk + W2SQ] * w[s, xk + 1] - p[pk + C2] * w[s, xk + 3] + p[pk + B2] * feedback


@no_refcount
def derivatives(p: FloatArray, w: FloatArray, s: int, u: FloatArray, d: int) -> None:
    """Derivative of the open-loop actuator's state in row ``s`` of ``w`` into row ``d``; hysteresis
    acts at input changes (see ``update_input``)."""
    axis_derivatives(p, 0, w, s, d, 0, u[0])


@no_refcount
def axis_update_input(p: FloatArray, pk: int, x: FloatArray, xk: int, u: float) -> None:
    """Advance one axis's rate-independent Bouc-Wen state (state ``xk + H``, parameters from slot ``pk``)
    over the input jump ``u_prev -> u`` (m, RK4 in u)."""
    if p[pk + HYST] > 0.0:
        du = (u - x[xk + U_PREV]) / 8.0
        s = 1.0 if du >= 0.0 else -1.0
        h = x[xk + H]
        a, b, g = p[pk + BW_A], p[pk + BW_B], p[pk + BW_G]
        for _ in range(8):
            k1 = a - b * s * h - g * abs(h)
            h2 = h + 0.5 * du * k1
            k2 = a - b * s * h2 - g * abs(h2)
            h3 = h + 0.5 * du * k2
            k3 = a - b * s * h3 - g * abs(h3)
            h4 = h + du * k3
            k4 = a - b * s * h4 - g * abs(h4)
            h += du * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0
        x[xk + H] = h
    x[xk + U_PREV] = u


@no_refcount
def update_input(p: FloatArray, x: FloatArray, u: FloatArray) -> None:
    """Advance the rate-independent Bouc-Wen state over the input jump ``u_prev -> u`` (RK4 in u)."""
    axis_update_input(p, 0, x, 0, u[0])


def closed_loop_matrices(params: PiezoCruciformParams) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(A, B, C)`` of the identified closed loop (5.4)/(5.5), SI units."""
    a = np.zeros((4, 4))
    a[0, 2] = a[1, 3] = 1.0
    a[2, 0], a[2, 2] = -(params.omega_1**2), -2 * params.zeta_1 * params.omega_1
    a[3, 1], a[3, 3] = -(params.omega_2**2), -2 * params.zeta_2 * params.omega_2
    b = np.array([[0.0], [0.0], [params.gain_1 * params.omega_1**2], [params.gain_2 * params.omega_2**2]])
    return a, b, np.array([[1.0, 1.0, 0.0, 0.0]])


def vector(params: PiezoCruciformParams) -> FloatArray:
    """The kernel's parameter vector of one axis (slots ``W1SQ`` ... ``TAU3``)."""
    a, b, _ = closed_loop_matrices(params)
    t0 = params.creep_t0
    return np.array(
        [
            params.omega_1**2,
            -a[2, 2],
            b[2, 0],
            params.omega_2**2,
            -a[3, 3],
            b[3, 0],
            params.identification_gain,
            float(params.hysteresis),
            params.bw_alpha,
            params.bw_beta,
            params.bw_gamma,
            float(params.creep),
            params.creep_gamma,
            t0,
            10 * t0,
            100 * t0,
        ]
    )


def open_loop_matrices(params: PiezoCruciformParams) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(A_ol, B, C)`` of the open-loop actuator, ``A_ol = A_cl + k_id B C``, SI units."""
    a, b, c = closed_loop_matrices(params)
    return a + params.identification_gain * b @ c, b, c


def dc_gain(params: PiezoCruciformParams) -> float:
    """Static displacement per unit drive of the open-loop actuator (m/m), creep included when on."""
    a_ol, b, c = open_loop_matrices(params)
    creep_gain = 1.0 + 3 * params.creep_gamma if params.creep else 1.0
    return float((-c @ np.linalg.solve(a_ol, b))[0, 0]) * creep_gain


def rest_state(params: PiezoCruciformParams, position: float) -> FloatArray:
    """The 9 states of one axis at rest at ``position`` (m) with the drive that holds it there."""
    a_ol, b, _ = open_loop_matrices(params)
    creep_gain = 1.0 + 3 * params.creep_gamma if params.creep else 1.0
    drive = position / dc_gain(params)
    x = np.zeros(N_STATES)
    x[:4] = -np.linalg.solve(a_ol, b[:, 0]) * drive * creep_gain
    x[U_PREV] = drive
    if params.creep:
        x[Z1 : Z1 + 3] = params.creep_gamma * drive
    return x


def build(params: PiezoCruciformParams) -> PlantModel:
    """The kernel-ready model of the piezo's open-loop actuator."""

    def rest(position: float, u: FloatArray) -> FloatArray:
        return rest_state(params, position)

    return PlantModel(
        name="piezo_cruciform",
        kind=KIND,
        params=params,
        p=vector(params),
        n_states=N_STATES,
        inputs=("u",),
        input_units=("m",),
        input_low=np.array([-np.inf]),
        input_high=np.array([np.inf]),
        max_step=2.5e-5,
        default_sample_rate=1_000_000.0,
        c=np.array([1.0, 1.0, 0, 0, 0, 0, 0, 0, 0]),
        linear_states=(0, 1, 2, 3, 6, 7, 8) if params.creep else (0, 1, 2, 3),
        derivatives=derivatives,
        rest_state=rest,
    )
