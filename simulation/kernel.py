"""The compiled fixed-step loop: controller at a fixed sample rate with zero-order hold, the plant
integrated between samples with RK4 sub-steps and honest stick-slip (Karnopp) Coulomb friction.

Everything here is numba ``nogil`` code working on flat float64 vectors, so a live rig's loop
thread runs blocks of samples without holding the GIL. Plants and controllers are selected by
integer ``kind``; their parameter vectors are built by ``simulation.plants`` and
``simulation.controllers``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from simulation.jit import fresh, no_refcount
from simulation.plants import dual_solenoid as ds
from simulation.plants import friction_oscillator as fo
from simulation.plants import piezo_cruciform as pz
from simulation.plants.base import FloatArray

CTRL_LINEAR, CTRL_BALANCE, CTRL_ONOFF, CTRL_HOLD = 0, 1, 2, 3
# LINEAR: u = g_ff r - g_fb y + k_mp (y_m - y) + k_i I_e + k_mi I_m,
# with I_e = sum Ts (r - y) and I_m = sum Ts (y_m - y)
G_FF, G_FB, K_MP, K_I, K_MI, TS = range(6)
# BALANCE (4.50)-(4.53): e = k_mo (r - k_mp (y - y_m)) - y, u1 = bal - k e, u2 = bal + k e
BAL, K, K_MO, B_KMP = range(4)
# ON-OFF (4.25)/(4.26), dead band |k_e (r - y)| <= a: u2 = u0 above the band, u1 = u0 below
A, K_E, U0 = range(3)
# HOLD: u = cp (the safe outputs of a disarmed or tripped rig)


def linear_vector(
    g_ff: float, g_fb: float, k_mp: float = 0.0, k_i: float = 0.0, k_mi: float = 0.0
) -> FloatArray:
    """The LINEAR kernel vector; its sample period slot ``TS`` is filled when the design is compiled for
    a rate (:func:`simulation.compiled.kernel_vector`)."""
    cp = np.zeros(6)
    cp[G_FF], cp[G_FB], cp[K_MP], cp[K_I], cp[K_MI] = g_ff, g_fb, k_mp, k_i, k_mi
    return cp


def balance_vector(bal: float, k: float, k_mo: float, k_mp: float = 0.0) -> FloatArray:
    """The BALANCE kernel vector of (4.50)-(4.53) (k_mp = 0: the balance control (4.27)/(4.28))."""
    cp = np.zeros(4)
    cp[BAL], cp[K], cp[K_MO], cp[B_KMP] = bal, k, k_mo, k_mp
    return cp


def on_off_vector(a: float, k_e: float, u0: float) -> FloatArray:
    """The ON-OFF kernel vector of (4.25)/(4.26)."""
    cp = np.zeros(3)
    cp[A], cp[K_E], cp[U0] = a, k_e, u0
    return cp


# measurement vector: low-pass coefficient alpha (1 = none), quantisation step (0 = none), stuck flag
# (1: the sensor repeats its last reading, held in mstate[1])
M_ALPHA, M_QUANT, M_STUCK = range(3)


X, K1, K2, K3, K4, XT, X0 = range(7)  # rows of the integrator's work array


@no_refcount
def _friction(w: FloatArray, k: int, friction: float, stuck: bool) -> None:
    """Apply the frozen Coulomb term to the velocity derivative in row ``k``, or hold position and
    velocity when stuck."""
    if stuck:
        w[k, 0] = 0.0
        w[k, 1] = 0.0
    else:
        w[k, 1] -= friction


@no_refcount
def _no_constraint(p: FloatArray, w: FloatArray, s: int) -> None:
    """Plants without end stops."""


@no_refcount
def _no_input_update(p: FloatArray, x: FloatArray, u: FloatArray) -> None:
    """Plants without rate-independent input effects."""


def _specialize(
    name: str,
    derivatives: Any,
    constrain: Any,
    update_input: Any,
    coulomb_index: int,
    static_index: int = -1,
    stribeck_index: int = -1,
) -> tuple[Any, Any]:
    """Compile ``advance`` and ``run`` for plant ``name`` (its functions are compile-time constants,
    so numba inlines them); ``coulomb_index`` is the slot of F_c in ``p`` (-1: no friction),
    ``static_index`` and ``stribeck_index`` those of the static friction F_s >= F_c and the Stribeck
    velocity v_s (-1: F_s = F_c). At rest the plant sticks while |free acceleration| <= F_s; sliding,
    the friction ``F_c + (F_s - F_c) exp(-(v/v_s)^2)`` is frozen over each sub-step at its starting
    velocity, as the Coulomb term is (with F_s = F_c it is exactly F_c).

    The integrator works on one 2-D array (rows ``X`` ... ``X0``) so that its calls pass few arrays.
    numba's on-disk cache cannot key closures over functions, so these compile once per process
    (about 2 s per plant, on first use)."""

    def jit(f: Any, allocates: bool = False) -> Any:
        f.__qualname__ = f"{f.__name__}_{name}"
        return fresh(f, allocates=allocates)

    def rk4(p: FloatArray, w: FloatArray, u: FloatArray, friction: float, stuck: bool, h: float) -> None:
        n = w.shape[1]
        derivatives(p, w, X, u, K1)
        _friction(w, K1, friction, stuck)
        for i in range(n):
            w[XT, i] = w[X, i] + 0.5 * h * w[K1, i]
        derivatives(p, w, XT, u, K2)
        _friction(w, K2, friction, stuck)
        for i in range(n):
            w[XT, i] = w[X, i] + 0.5 * h * w[K2, i]
        derivatives(p, w, XT, u, K3)
        _friction(w, K3, friction, stuck)
        for i in range(n):
            w[XT, i] = w[X, i] + h * w[K3, i]
        derivatives(p, w, XT, u, K4)
        _friction(w, K4, friction, stuck)
        for i in range(n):
            w[X, i] += h * (w[K1, i] + 2.0 * w[K2, i] + 2.0 * w[K3, i] + w[K4, i]) / 6.0

    rk4 = jit(rk4)

    def free_acceleration(p: FloatArray, w: FloatArray, u: FloatArray) -> float:
        derivatives(p, w, X, u, K1)
        return float(w[K1, 1])

    free_acceleration = jit(free_acceleration)

    def sliding(p: FloatArray, fc: float, fs: float, v: float) -> float:
        """Friction magnitude while sliding at velocity ``v``: F_c, or the Stribeck curve if F_s > F_c."""
        if fs > fc:
            r = v / p[stribeck_index]
            return fc + (fs - fc) * math.exp(-r * r)
        return fc

    sliding = jit(sliding)

    def substep(p: FloatArray, w: FloatArray, u: FloatArray, aux: FloatArray, h: float) -> None:
        fc = p[coulomb_index] if coulomb_index >= 0 else 0.0
        fs = p[static_index] if static_index >= 0 else fc
        if fs <= 0.0:
            rk4(p, w, u, 0.0, False, h)
        else:
            if aux[0] > 0.0 or w[X, 1] == 0.0:
                a = free_acceleration(p, w, u)
                if abs(a) <= fs:
                    aux[0] = 1.0
                    w[X, 1] = 0.0
                    rk4(p, w, u, 0.0, True, h)
                    constrain(p, w, X)
                    return
                aux[0] = 0.0
                sign = 1.0 if a > 0.0 else -1.0
            else:
                sign = 1.0 if w[X, 1] > 0.0 else -1.0
            f = sliding(p, fc, fs, w[X, 1])
            n = w.shape[1]
            for i in range(n):
                w[X0, i] = w[X, i]
            rk4(p, w, u, f * sign, False, h)
            if w[X, 1] * sign < 0.0:
                theta = w[X0, 1] / (w[X0, 1] - w[X, 1])
                for i in range(n):
                    w[X, i] = w[X0, i]
                rk4(p, w, u, f * sign, False, theta * h)
                w[X, 1] = 0.0
                a = free_acceleration(p, w, u)
                if abs(a) <= fs:
                    aux[0] = 1.0
                    rk4(p, w, u, 0.0, True, (1.0 - theta) * h)
                else:
                    rk4(p, w, u, fs * (1.0 if a > 0.0 else -1.0), False, (1.0 - theta) * h)
        constrain(p, w, X)

    substep = jit(substep)

    def advance(
        p: FloatArray, x: FloatArray, u: FloatArray, aux: FloatArray, dt: float, nsub: int, w: FloatArray
    ) -> None:
        update_input(p, x, u)
        n = x.shape[0]
        for i in range(n):
            w[X, i] = x[i]
        h = dt / nsub
        for _ in range(nsub):
            substep(p, w, u, aux, h)
        for i in range(n):
            x[i] = w[X, i]

    advance = jit(advance)

    def run(
        p: FloatArray,
        x: FloatArray,
        aux: FloatArray,
        c: FloatArray,
        dt: float,
        nsub: int,
        ckind: int,
        cp: FloatArray,
        cs: FloatArray,
        lo: FloatArray,
        hi: FloatArray,
        am: FloatArray,
        bm: FloatArray,
        cm: FloatArray,
        xm: FloatArray,
        meas: FloatArray,
        mstate: FloatArray,
        noise: FloatArray,
        inject: FloatArray,
        limit: float,
        r: FloatArray,
        pos: FloatArray,
        ymeas: FloatArray,
        ym_out: FloatArray,
        u_out: FloatArray,
    ) -> int:
        """Run ``len(r)`` samples of the closed loop; returns how many completed before a trip.

        Per sample n: measure (low-pass, noise ``noise[n]`` if given, quantisation), reference model
        output, controller, ``inject[n]`` (samples x inputs, if given) added to its outputs and clamped
        again, zero-order hold over ``dt`` while the plant integrates, reference model update. A
        non-finite state or output, or ``|position| > limit``, trips the run at that sample.
        Outputs (samples, or samples x inputs for ``u_out``) are written in place.
        """
        n_in = u_out.shape[1]
        u = np.zeros(n_in)
        w = np.empty((7, x.shape[0]))
        nm = xm.shape[0]
        xm_next = np.empty(nm)
        for n in range(r.shape[0]):
            y_true = 0.0
            finite = True
            for i in range(x.shape[0]):
                y_true += c[i] * x[i]
                finite = finite and np.isfinite(x[i])
            if not finite or abs(y_true) > limit:
                return n
            mstate[0] += meas[M_ALPHA] * (y_true - mstate[0])
            y = mstate[0]
            if noise.shape[0] > 0:
                y += noise[n]
            if meas[M_QUANT] > 0.0:
                y = np.floor(y / meas[M_QUANT] + 0.5) * meas[M_QUANT]
            if meas[M_STUCK] > 0.0:
                y = mstate[1]
            mstate[1] = y
            ym = 0.0
            for i in range(xm.shape[0]):
                ym += cm[i] * xm[i]
            controller_step(ckind, cp, cs, r[n], y, ym, lo, hi, u)
            if inject.shape[0] > 0:
                for j in range(n_in):
                    u[j] = min(max(u[j] + inject[n, j], lo[j]), hi[j])
            for j in range(n_in):
                if not np.isfinite(u[j]):
                    return n
                u_out[n, j] = u[j]
            pos[n] = y_true
            ymeas[n] = y
            ym_out[n] = ym
            advance(p, x, u, aux, dt, nsub, w)
            for i in range(nm):
                acc = bm[i] * r[n]
                for j in range(nm):
                    acc += am[i, j] * xm[j]
                xm_next[i] = acc
            for i in range(nm):
                xm[i] = xm_next[i]
        return int(r.shape[0])

    run = jit(run, allocates=True)

    return advance, run


@no_refcount
def controller_step(
    ckind: int,
    cp: FloatArray,
    cs: FloatArray,
    r: float,
    y: float,
    ym: float,
    lo: FloatArray,
    hi: FloatArray,
    u: FloatArray,
) -> None:
    """One controller sample: writes the clamped outputs to ``u`` and updates the state ``cs``.

    Integrators stop integrating while their output is clamped (no wind-up)."""
    if ckind == CTRL_LINEAR:
        ie = cs[0] + cp[TS] * (r - y)
        im = cs[1] + cp[TS] * (ym - y)
        raw = cp[G_FF] * r - cp[G_FB] * y + cp[K_MP] * (ym - y) + cp[K_I] * ie + cp[K_MI] * im
        u[0] = min(max(raw, lo[0]), hi[0])
        if u[0] == raw:
            cs[0] = ie
            cs[1] = im
    elif ckind == CTRL_BALANCE:
        e = cp[K_MO] * (r - cp[B_KMP] * (y - ym)) - y
        u[0] = min(max(cp[BAL] - cp[K] * e, lo[0]), hi[0])
        u[1] = min(max(cp[BAL] + cp[K] * e, lo[1]), hi[1])
    elif ckind == CTRL_ONOFF:
        e = cp[K_E] * (r - y)
        u[0] = cp[U0] if e < -cp[A] else 0.0
        u[1] = cp[U0] if e > cp[A] else 0.0
        u[0] = min(max(u[0], lo[0]), hi[0])
        u[1] = min(max(u[1], lo[1]), hi[1])
    else:
        for k in range(u.shape[0]):
            u[k] = min(max(cp[k], lo[k]), hi[k])


_KERNELS = {
    fo.KIND: _specialize("friction_oscillator", fo.derivatives, _no_constraint, _no_input_update, fo.COULOMB),
    ds.KIND: _specialize(
        "dual_solenoid", ds.derivatives, ds.constrain, _no_input_update, ds.COULOMB, ds.STATIC, ds.STRIBECK
    ),
    pz.KIND: _specialize("piezo_cruciform", pz.derivatives, _no_constraint, pz.update_input, -1),
}


def advance(
    kind: int, p: FloatArray, x: FloatArray, u: FloatArray, aux: FloatArray, dt: float, nsub: int
) -> None:
    """Integrate plant ``kind`` over one sample period ``dt`` (s) with ``u`` held (zero-order hold)."""
    _KERNELS[kind][0](p, x, u, aux, dt, nsub, np.empty((7, x.shape[0])))


def run(kind: int, *args: Any) -> int:
    """Run the closed loop of plant ``kind``: see ``_specialize``'s ``run`` for the arguments."""
    return int(_KERNELS[kind][1](*args))
