"""The compiled fixed-step loop: controller at a fixed sample rate with zero-order hold, the plant
integrated between samples with RK4 sub-steps and honest stick-slip (Karnopp) Coulomb friction.

Everything here is numba ``nogil`` code working on flat float64 vectors, so a live rig's loop
thread runs blocks of samples without holding the GIL. Plants and controllers are selected by
integer ``kind``; their parameter vectors are built by ``simulation.plants`` and
``simulation.controllers``. ``run`` is the single-rate loop closed on one output; ``run_channels`` is the
multi-rate loop (``simulation.multirate``): several controllers, each on its own output and at its own rate.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from simulation.jit import fresh, no_refcount
from simulation.plants import dual_solenoid as ds
from simulation.plants import friction_oscillator as fo
from simulation.plants import hybrid_xy as hx
from simulation.plants import piezo_cruciform as pz
from simulation.plants.base import FloatArray

IntArray = npt.NDArray[np.int64]

CTRL_LINEAR, CTRL_BALANCE, CTRL_ONOFF, CTRL_HOLD, CTRL_RETRY = 0, 1, 2, 3, 4
# LINEAR: u = g_ff r - g_fb y + k_mp (y_m - y) + k_i I_e + k_mi I_m,
# with I_e = sum Ts (r - y) and I_m = sum Ts (y_m - y)
G_FF, G_FB, K_MP, K_I, K_MI, TS = range(6)
# BALANCE (4.50)-(4.53): e = k_mo (r - k_mp (y - y_m)) - y, u1 = bal - k e, u2 = bal + k e
BAL, K, K_MO, B_KMP = range(4)
# ON-OFF (4.25)/(4.26), dead band |k_e (r - y)| <= a: u2 = u0 above the band, u1 = u0 below
A, K_E, U0 = range(3)
# HOLD: u = cp (the safe outputs of a disarmed or tripped rig)
# RETRY: BALANCE (its first four slots) plus retry pulses for a stage stuck outside a band: once the reading
# y has stayed within BAND / 2 of one value for WAIT samples while |r - y| > BAND (m), k e gets +-PULSE (V,
# towards r) for ON samples
R_BAND, R_PULSE, R_ON, R_WAIT = range(4, 8)
LINEAR_SIZE, BALANCE_SIZE, RETRY_SIZE = 6, 4, 8
# LINEAR and BALANCE vectors may carry filter stages after their slots (simulation.filters): the number
# of stages, then b0, b1, b2, a1, a2 of each biquad; they filter u (LINEAR) or k e (BALANCE) before
# the clamp. A vector of the kind's size carries none.
FILTER_SLOTS = {CTRL_LINEAR: LINEAR_SIZE, CTRL_BALANCE: BALANCE_SIZE}
FILTER_DIRECTION = {CTRL_LINEAR: (1.0,), CTRL_BALANCE: (-1.0, 1.0)}
"""How the filtered output moves each plant input: u = f (LINEAR), u = bal -+ f (BALANCE)."""
# controller state: the integrators I_e and I_m, the controller's output before the filters and after
# them (unclamped), then two direct-form-II-transposed states per filter stage
CS_IE, CS_IM, CS_RAW, CS_FILTERED, CS_FILTER = range(5)
INTERNALS = CS_FILTER
"""The state slots ``run`` records per sample (``internals``): I_e, I_m, output before and after filters."""
# RETRY's state after CS_FILTER (it has no filter stages): samples the reading has stayed within BAND / 2 of
# the reading it rests at (m), that reading, pulse samples left (signed: the pulse's direction) and the
# pulses fired so far
RS_QUIET, RS_LAST, RS_LEFT, RS_COUNT = range(CS_FILTER, CS_FILTER + 4)
RETRY_STATE = 4


def stages(kind: int, cp: FloatArray) -> int:
    """Number of filter stages the kernel vector ``cp`` of ``kind`` carries."""
    slot = FILTER_SLOTS.get(kind)
    return 0 if slot is None or cp.shape[0] <= slot else int(cp[slot])


def state_size(kind: int, stages: int) -> int:
    """Length of the state of a controller of ``kind`` with ``stages`` filter stages."""
    return CS_FILTER + 2 * stages + (RETRY_STATE if kind == CTRL_RETRY else 0)


def linear_vector(
    g_ff: float, g_fb: float, k_mp: float = 0.0, k_i: float = 0.0, k_mi: float = 0.0
) -> FloatArray:
    """The LINEAR kernel vector; its sample period slot ``TS`` is filled when the design is compiled for
    a rate (:func:`simulation.compiled.kernel_vector`)."""
    cp = np.zeros(LINEAR_SIZE)
    cp[G_FF], cp[G_FB], cp[K_MP], cp[K_I], cp[K_MI] = g_ff, g_fb, k_mp, k_i, k_mi
    return cp


def balance_vector(bal: float, k: float, k_mo: float, k_mp: float = 0.0) -> FloatArray:
    """The BALANCE kernel vector of (4.50)-(4.53) (k_mp = 0: the balance control (4.27)/(4.28))."""
    cp = np.zeros(BALANCE_SIZE)
    cp[BAL], cp[K], cp[K_MO], cp[B_KMP] = bal, k, k_mo, k_mp
    return cp


def retry_vector(
    bal: float, k: float, k_mo: float, k_mp: float, band: float, pulse: float, on: int, wait: int
) -> FloatArray:
    """The RETRY kernel vector: the BALANCE law (4.50)-(4.53) with retry pulses of ``pulse`` V for ``on``
    samples once the reading has rested ``wait`` samples more than ``band`` m from the set point."""
    cp = np.zeros(RETRY_SIZE)
    cp[:BALANCE_SIZE] = balance_vector(bal, k, k_mo, k_mp)
    cp[R_BAND], cp[R_PULSE], cp[R_ON], cp[R_WAIT] = band, pulse, on, wait
    return cp


def on_off_vector(a: float, k_e: float, u0: float) -> FloatArray:
    """The ON-OFF kernel vector of (4.25)/(4.26)."""
    cp = np.zeros(3)
    cp[A], cp[K_E], cp[U0] = a, k_e, u0
    return cp


# measurement vector: low-pass coefficient alpha (1 = none), quantisation step (0 = none), stuck flag
# (1: the sensor repeats its last reading, held in mstate[1])
M_ALPHA, M_QUANT, M_STUCK = range(3)


X, K1, K2, K3, K4, XT, X0, FR, ST, EV = range(10)  # rows of the integrator's work array
ROWS = 10
# FR, ST, EV hold one column per friction degree of freedom: its Coulomb term (m/s^2, signed), whether it
# is stuck, and whether its velocity already crossed zero in the current sub-step


@no_refcount
def _no_constraint(p: FloatArray, w: FloatArray, s: int) -> None:
    """Plants without end stops."""


@no_refcount
def _no_input_update(p: FloatArray, x: FloatArray, u: FloatArray) -> None:
    """Plants without rate-independent input effects."""


@no_refcount
def _no_coupling(p: FloatArray, w: FloatArray, k: int) -> None:
    """Plants without inertial coupling."""


Friction = tuple[tuple[int, int, int, int, int], ...]
"""A plant's friction degrees of freedom: (position state, velocity state, slots in ``p`` of F_c, of the
static friction F_s >= F_c and of the Stribeck velocity v_s; -1: F_s = F_c)."""


def _specialize(
    name: str, derivatives: Any, constrain: Any, update_input: Any, couple: Any, friction: Friction
) -> tuple[Any, Any, Any]:
    """Compile ``advance``, ``run`` and ``run_channels`` for plant ``name`` (its functions are compile-time
    constants, so numba inlines them).

    ``derivatives`` is the friction-free right-hand side; the kernel then applies each friction degree
    of freedom's friction (or holds it when stuck), then ``couple`` adds the terms driven by the
    resulting accelerations (a stage's acceleration exciting what it carries). Each degree of freedom
    sticks and slips on its own (Karnopp): at rest it sticks while |free acceleration| <= F_s; sliding,
    the friction ``F_c + (F_s - F_c) exp(-(v/v_s)^2)`` is frozen over each sub-step at its starting
    velocity (with F_s = F_c it is exactly F_c). A sub-step stops at the first velocity reversal, and
    each degree of freedom is stopped at most once per sub-step.

    The integrator works on one 2-D array (rows ``X`` ... ``EV``) so that its calls pass few arrays.
    numba's on-disk cache cannot key closures over functions, so these compile once per process
    (about 2 s per plant, on first use)."""
    nf = len(friction)
    # numba cannot index an empty tuple: a plant without friction carries one unused entry
    fpos = tuple(f[0] for f in friction) if nf else (0,)
    fvel = tuple(f[1] for f in friction) if nf else (1,)
    fslot = tuple(f[2] for f in friction) if nf else (0,)
    fstatic = tuple(f[3] for f in friction) if nf else (-1,)
    fstribeck = tuple(f[4] for f in friction) if nf else (-1,)

    def jit(f: Any, allocates: bool = False) -> Any:
        f.__qualname__ = f"{f.__name__}_{name}"
        return fresh(f, allocates=allocates)

    def rates(p: FloatArray, w: FloatArray, s: int, u: FloatArray, k: int) -> None:
        derivatives(p, w, s, u, k)
        for j in range(nf):
            if w[ST, j] > 0.0:
                w[k, fpos[j]] = 0.0
                w[k, fvel[j]] = 0.0
            else:
                w[k, fvel[j]] -= w[FR, j]
        couple(p, w, k)

    rates = jit(rates)

    def rk4(p: FloatArray, w: FloatArray, u: FloatArray, h: float) -> None:
        n = w.shape[1]
        rates(p, w, X, u, K1)
        for i in range(n):
            w[XT, i] = w[X, i] + 0.5 * h * w[K1, i]
        rates(p, w, XT, u, K2)
        for i in range(n):
            w[XT, i] = w[X, i] + 0.5 * h * w[K2, i]
        rates(p, w, XT, u, K3)
        for i in range(n):
            w[XT, i] = w[X, i] + h * w[K3, i]
        rates(p, w, XT, u, K4)
        for i in range(n):
            w[X, i] += h * (w[K1, i] + 2.0 * w[K2, i] + 2.0 * w[K3, i] + w[K4, i]) / 6.0

    rk4 = jit(rk4)

    def restart(p: FloatArray, w: FloatArray, aux: FloatArray, j: int, fs: float) -> float:
        """Degree of freedom ``j`` at zero velocity: stuck (returns 0) while its friction-free acceleration
        (row ``K1``) is within ``fs``, otherwise the direction it breaks away in (+-1)."""
        a = w[K1, fvel[j]]
        if abs(a) <= fs:
            aux[j] = 1.0
            w[X, fvel[j]] = 0.0
            w[ST, j] = 1.0
            return 0.0
        aux[j] = 0.0
        return 1.0 if a > 0.0 else -1.0

    restart = jit(restart)

    def sliding(p: FloatArray, j: int, fc: float, fs: float, v: float) -> float:
        """Friction magnitude of degree of freedom ``j`` sliding at ``v``: F_c, or the Stribeck curve."""
        if fs > fc:
            r = v / p[fstribeck[j]]
            return fc + (fs - fc) * math.exp(-r * r)
        return fc

    sliding = jit(sliding)

    def static(p: FloatArray, j: int) -> float:
        """F_s of degree of freedom ``j`` (F_c when it has none)."""
        return float(p[fstatic[j]]) if fstatic[j] >= 0 else float(p[fslot[j]])

    static = jit(static)

    def substep(p: FloatArray, w: FloatArray, u: FloatArray, aux: FloatArray, h: float) -> None:
        n = w.shape[1]
        for j in range(nf):
            fc, fs = p[fslot[j]], static(p, j)
            w[FR, j] = 0.0
            w[ST, j] = 0.0
            w[EV, j] = 0.0
            if fs > 0.0:
                if aux[j] > 0.0 or w[X, fvel[j]] == 0.0:
                    derivatives(p, w, X, u, K1)
                    sign = restart(p, w, aux, j, fs)
                else:
                    sign = 1.0 if w[X, fvel[j]] > 0.0 else -1.0
                if sign != 0.0:
                    w[FR, j] = sliding(p, j, fc, fs, w[X, fvel[j]]) * sign
        left = h
        for _ in range(nf + 1):
            for i in range(n):
                w[X0, i] = w[X, i]
            rk4(p, w, u, left)
            first, theta = -1, 1.0
            for j in range(nf):
                v1 = w[X, fvel[j]]
                reversed_ = v1 < 0.0 if w[FR, j] > 0.0 else (v1 > 0.0 if w[FR, j] < 0.0 else False)
                if w[ST, j] == 0.0 and w[EV, j] == 0.0 and reversed_:
                    v0 = w[X0, fvel[j]]
                    t = v0 / (v0 - v1)
                    if first < 0 or t < theta:
                        first, theta = j, t
            if first < 0:
                break
            for i in range(n):
                w[X, i] = w[X0, i]
            rk4(p, w, u, theta * left)
            w[X, fvel[first]] = 0.0
            w[EV, first] = 1.0
            derivatives(p, w, X, u, K1)
            fs = static(p, first)
            w[FR, first] = fs * restart(p, w, aux, first, fs)
            left = (1.0 - theta) * left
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
        internals: FloatArray,
    ) -> int:
        """Run ``len(r)`` samples of the closed loop; returns how many completed before a trip.

        Per sample n: measure (low-pass, noise ``noise[n]`` if given, quantisation), reference model
        output, controller, ``inject[n]`` (samples x inputs, if given) added to its outputs and clamped
        again, zero-order hold over ``dt`` while the plant integrates, reference model update. A
        non-finite state or output, or ``|position| > limit``, trips the run at that sample.
        Outputs (samples, or samples x inputs for ``u_out``, samples x ``INTERNALS`` for ``internals``:
        the controller state's first slots after the sample) are written in place.
        """
        n_in = u_out.shape[1]
        u = np.zeros(n_in)
        w = np.empty((ROWS, x.shape[0]))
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
            for j in range(INTERNALS):
                internals[n, j] = cs[j]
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

    def run_channels(
        p: FloatArray,
        x: FloatArray,
        aux: FloatArray,
        rows: FloatArray,
        dt: float,
        nsub: int,
        kinds: IntArray,
        cps: FloatArray,
        css: FloatArray,
        every: IntArray,
        n0: int,
        measure: IntArray,
        feed: FloatArray,
        quant: FloatArray,
        noise: FloatArray,
        first: IntArray,
        count: IntArray,
        lo: FloatArray,
        hi: FloatArray,
        orders: IntArray,
        ams: FloatArray,
        bms: FloatArray,
        cms: FloatArray,
        xms: FloatArray,
        u: FloatArray,
        r: FloatArray,
        out: FloatArray,
        ym_out: FloatArray,
        u_out: FloatArray,
    ) -> int:
        """Run ``r.shape[0]`` base samples of a multi-rate loop; returns how many completed before a
        non-finite state or output.

        Channel ``k`` (kernel ``kinds[k]``, vector ``cps[k]``, state ``css[k]``) samples output row
        ``measure[k]`` of ``rows`` every ``every[k]`` base samples (where ``(n0 + n) % every[k] == 0``, ``n0``
        the block's first sample since the start), minus ``feed[k] @ u`` (channels x inputs: the inputs in
        force, e.g. another channel's, fed into this one's reading), plus ``noise[n, k]`` if given
        (samples x channels), quantised to ``quant[k]`` (0: none), with
        set point ``r[n, k]`` and writes plant inputs ``first[k] ... first[k] + count[k] - 1``, held
        (zero-order) until its next sample. ``u`` holds the inputs in force and is updated in place.
        Channel ``k``'s reference model (order ``orders[k]``, 0: none) has state ``xms[k]`` and output
        ``cms[k] @ xms[k]``, stepped at the channel's samples after the plant, ``x <- ams[k] x + bms[k] r``
        (discretised at its rate). Every output row is recorded per sample (``out``, samples x rows),
        each channel's model output in ``ym_out`` (samples x channels) and the inputs in ``u_out``.
        """
        n_in = u.shape[0]
        uc = np.zeros(n_in)
        w = np.empty((ROWS, x.shape[0]))
        xm_next = np.empty(xms.shape[1])
        for n in range(r.shape[0]):
            finite = True
            for i in range(x.shape[0]):
                finite = finite and np.isfinite(x[i])
            if not finite:
                return n
            for k in range(rows.shape[0]):
                acc = 0.0
                for i in range(x.shape[0]):
                    acc += rows[k, i] * x[i]
                out[n, k] = acc
            for ch in range(kinds.shape[0]):
                ym = 0.0
                for i in range(orders[ch]):
                    ym += cms[ch, i] * xms[ch, i]
                ym_out[n, ch] = ym
                if (n0 + n) % every[ch] == 0:
                    y = out[n, measure[ch]]
                    for j in range(n_in):
                        if feed[ch, j] != 0.0:
                            y -= feed[ch, j] * u[j]
                    if noise.shape[0] > 0:
                        y += noise[n, ch]
                    if quant[ch] > 0.0:
                        y = np.floor(y / quant[ch] + 0.5) * quant[ch]
                    f, m = first[ch], count[ch]
                    lo_c, hi_c = lo[f : f + m], hi[f : f + m]
                    controller_step(kinds[ch], cps[ch], css[ch], r[n, ch], y, ym, lo_c, hi_c, uc[:m])
                    for j in range(m):
                        u[f + j] = uc[j]
            for j in range(n_in):
                if not np.isfinite(u[j]):
                    return n
                u_out[n, j] = u[j]
            advance(p, x, u, aux, dt, nsub, w)
            for ch in range(kinds.shape[0]):
                if (n0 + n) % every[ch] == 0:
                    nm = orders[ch]
                    for i in range(nm):
                        acc = bms[ch, i] * r[n, ch]
                        for j in range(nm):
                            acc += ams[ch, i, j] * xms[ch, j]
                        xm_next[i] = acc
                    for i in range(nm):
                        xms[ch, i] = xm_next[i]
        return int(r.shape[0])

    run_channels = jit(run_channels, allocates=True)

    return advance, run, run_channels


@no_refcount
def filtered(cp: FloatArray, slot: int, cs: FloatArray, x: float) -> float:
    """``x`` through the biquads in ``cp`` from ``slot`` (none if ``cp`` ends there), direct form II
    transposed, their states in ``cs`` from ``CS_FILTER`` (updated)."""
    if cp.shape[0] <= slot:
        return x
    stages = min(int(cp[slot]), (cs.shape[0] - CS_FILTER) // 2, (cp.shape[0] - slot - 1) // 5)
    for k in range(stages):
        c, s = slot + 1 + 5 * k, CS_FILTER + 2 * k
        y = cp[c] * x + cs[s]
        cs[s] = cp[c + 1] * x - cp[c + 3] * y + cs[s + 1]
        cs[s + 1] = cp[c + 2] * x - cp[c + 4] * y
        x = y
    return x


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
    """One controller sample: writes the clamped outputs to ``u`` and updates the state ``cs`` (of
    :func:`state_size`, at least ``CS_FILTER`` long).

    The filter stages act on the output before the clamp; an integrator stops while the output before
    or after the filters is beyond a clamp and its error pushes it further (no wind-up), and integrates
    again as soon as its error turns back."""
    if ckind == CTRL_LINEAR:
        ie = cs[CS_IE] + cp[TS] * (r - y)
        im = cs[CS_IM] + cp[TS] * (ym - y)
        raw = cp[G_FF] * r - cp[G_FB] * y + cp[K_MP] * (ym - y) + cp[K_I] * ie + cp[K_MI] * im
        v = filtered(cp, LINEAR_SIZE, cs, raw)
        cs[CS_RAW], cs[CS_FILTERED] = raw, v
        u[0] = min(max(v, lo[0]), hi[0])
        # an integrator pushing further into a clamp (of the output before or after the filters) holds
        up, down = max(v, raw) > hi[0], min(v, raw) < lo[0]
        push_e, push_m = cp[K_I] * (r - y), cp[K_MI] * (ym - y)
        if not ((up and push_e > 0.0) or (down and push_e < 0.0)):
            cs[CS_IE] = ie
        if not ((up and push_m > 0.0) or (down and push_m < 0.0)):
            cs[CS_IM] = im
    elif ckind == CTRL_BALANCE:
        e = cp[K_MO] * (r - cp[B_KMP] * (y - ym)) - y
        raw = cp[K] * e
        v = filtered(cp, BALANCE_SIZE, cs, raw)
        cs[CS_RAW], cs[CS_FILTERED] = raw, v
        u[0] = min(max(cp[BAL] - v, lo[0]), hi[0])
        u[1] = min(max(cp[BAL] + v, lo[1]), hi[1])
    elif ckind == CTRL_RETRY:
        e = cp[K_MO] * (r - cp[B_KMP] * (y - ym)) - y
        raw = cp[K] * e
        if cs[RS_LEFT] == 0.0:
            if abs(y - cs[RS_LAST]) <= 0.5 * cp[R_BAND]:
                cs[RS_QUIET] += 1.0
            else:
                cs[RS_QUIET], cs[RS_LAST] = 0.0, y
            if cs[RS_QUIET] >= cp[R_WAIT] and abs(r - y) > cp[R_BAND]:
                cs[RS_LEFT] = cp[R_ON] if r > y else -cp[R_ON]
                cs[RS_COUNT] += 1.0
                cs[RS_QUIET], cs[RS_LAST] = 0.0, y
        v = raw
        if cs[RS_LEFT] > 0.0:
            v += cp[R_PULSE]
            cs[RS_LEFT] -= 1.0
        elif cs[RS_LEFT] < 0.0:
            v -= cp[R_PULSE]
            cs[RS_LEFT] += 1.0
        cs[CS_RAW], cs[CS_FILTERED] = raw, v
        u[0] = min(max(cp[BAL] - v, lo[0]), hi[0])
        u[1] = min(max(cp[BAL] + v, lo[1]), hi[1])
    elif ckind == CTRL_ONOFF:
        e = cp[K_E] * (r - y)
        u[0] = cp[U0] if e < -cp[A] else 0.0
        u[1] = cp[U0] if e > cp[A] else 0.0
        u[0] = min(max(u[0], lo[0]), hi[0])
        u[1] = min(max(u[1], lo[1]), hi[1])
    else:
        for k in range(u.shape[0]):
            u[k] = min(max(cp[k], lo[k]), hi[k])


_FRICTION: dict[int, Friction] = {
    fo.KIND: ((0, 1, fo.COULOMB, -1, -1),),
    ds.KIND: ((0, 1, ds.COULOMB, ds.STATIC, ds.STRIBECK),),
    pz.KIND: (),
    hx.KIND: hx.FRICTION,
}
_KERNELS = {
    fo.KIND: _specialize(
        "friction_oscillator",
        fo.derivatives,
        _no_constraint,
        _no_input_update,
        _no_coupling,
        _FRICTION[fo.KIND],
    ),
    ds.KIND: _specialize(
        "dual_solenoid", ds.derivatives, ds.constrain, _no_input_update, _no_coupling, _FRICTION[ds.KIND]
    ),
    pz.KIND: _specialize(
        "piezo_cruciform", pz.derivatives, _no_constraint, pz.update_input, _no_coupling, _FRICTION[pz.KIND]
    ),
    hx.KIND: _specialize("hybrid_xy", hx.derivatives, hx.constrain, hx.update_input, hx.couple, hx.FRICTION),
}


def friction_state(kind: int) -> FloatArray:
    """The stick-slip flags of plant ``kind`` at rest before its first sample (one per friction degree of
    freedom, at least one): the ``aux`` vector of :func:`advance` and ``run``."""
    return np.zeros(max(1, len(_FRICTION[kind])))


def _check_aux(kind: int, aux: FloatArray) -> None:
    """The kernel does not bound-check: refuse an ``aux`` shorter than plant ``kind``'s friction table."""
    if aux.shape[0] < len(_FRICTION[kind]):
        raise ValueError(
            f"aux: needs a stick-slip flag per friction degree of freedom ({len(_FRICTION[kind])})"
        )


def advance(
    kind: int, p: FloatArray, x: FloatArray, u: FloatArray, aux: FloatArray, dt: float, nsub: int
) -> None:
    """Integrate plant ``kind`` over one sample period ``dt`` (s) with ``u`` held (zero-order hold)."""
    _check_aux(kind, aux)
    _KERNELS[kind][0](p, x, u, aux, dt, nsub, np.empty((ROWS, x.shape[0])))


def run(kind: int, *args: Any) -> int:
    """Run the closed loop of plant ``kind``: see ``_specialize``'s ``run`` for the arguments."""
    _check_aux(kind, args[2])
    return int(_KERNELS[kind][1](*args))


def run_channels(kind: int, *args: Any) -> int:
    """Run the multi-rate loop of plant ``kind``: see ``_specialize``'s ``run_channels`` for the arguments."""
    _check_aux(kind, args[2])
    return int(_KERNELS[kind][2](*args))
