"""Linear analysis of plant + controller: continuous and sampled closed-loop poles, DC gain, the
dominant mode, the ZV shaper it calls for and the settling time of the shaped response.

The plant is linearized numerically about its operating point (Coulomb friction ignored, (4.22));
the controller's linear form is read off the kernel's own control law, so the analysis always
describes the code that runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from simulation import filters, kernel
from simulation.catalog import (
    ControllerChoice,
    PlantSpec,
    ScenarioError,
    check_rate,
    resolve,
    validate_request,
)
from simulation.compiled import discretize, kernel_vector, zoh
from simulation.controllers.base import ControllerDesign, LinearModel
from simulation.metrics import step_metrics
from simulation.params import Params, quantity
from simulation.plants.base import FloatArray, PlantModel
from simulation.scenario import ShaperImpulses
from simulation.shapers import Impulses, design


class LinearizeRequest(Params):
    """What ``stagelab linearize`` reads."""

    plant: PlantSpec
    controller: ControllerChoice
    sample_rate: float | None = quantity(None, "Hz", "Controller sample rate (default per plant)", gt=0.0)
    settling_band: float = quantity(0.02, "1", "Band for the shaped settling time", gt=0.0, lt=1.0)


def plant_jacobian(plant: PlantModel, x: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(A, B)``: central-difference Jacobians of the friction-free plant at ``(x, u)`` over its
    linear states (states x states, states x inputs), SI units."""
    idx = list(plant.linear_states)

    def rhs(xx: FloatArray, uu: FloatArray) -> FloatArray:
        w = np.zeros((2, xx.size))
        w[0] = xx
        plant.derivatives(plant.p, w, 0, np.ascontiguousarray(uu, dtype=float), 1)
        row: FloatArray = w[1]
        return row

    a = np.zeros((len(idx), len(idx)))
    for j, k in enumerate(idx):
        h = 1e-7 * max(abs(x[k]), 1e-3)
        xp, xm = x.copy(), x.copy()
        xp[k] += h
        xm[k] -= h
        a[:, j] = (rhs(xp, u) - rhs(xm, u))[idx] / (2 * h)
    b = np.zeros((len(idx), u.size))
    for j in range(u.size):
        h = 1e-7 * max(abs(u[j]), 1e-3)
        up, um = u.copy(), u.copy()
        up[j] += h
        um[j] -= h
        b[:, j] = (rhs(x, up) - rhs(x, um))[idx] / (2 * h)
    return a, b


@dataclass(frozen=True)
class ControllerForm:
    """The affine form of one controller sample: ``u = u0 + D [r, y, ym] + E cs`` and
    ``cs+ = F cs + G [r, y, ym]`` (``cs`` the kernel's state: integrators, the outputs before and after
    the filter stages, the filter states)."""

    u0: FloatArray
    d: FloatArray
    e: FloatArray
    f: FloatArray
    g: FloatArray


def controller_form(
    plant: PlantModel, design: ControllerDesign, dt: float, *, filtered: bool = True
) -> ControllerForm:
    """Probe the kernel's control law at sample period ``dt`` (s) about zero inputs (``filtered``:
    with the filter stages, else without them)."""
    if design.kind == kernel.CTRL_ONOFF:
        raise ScenarioError("controller.name", f"{design.name} is a relay (on-off): it has no linear model")
    cp = kernel_vector(design, dt)
    if not filtered:
        cp = cp[: kernel.FILTER_SLOTS.get(design.kind, cp.shape[0])]
    ns = kernel.state_size(design.kind, kernel.stages(design.kind, cp))
    lo, hi = np.full(plant.n_inputs, -np.inf), np.full(plant.n_inputs, np.inf)

    def law(v: FloatArray, cs: FloatArray) -> tuple[FloatArray, FloatArray]:
        u = np.zeros(plant.n_inputs)
        cs = cs.copy()
        kernel.controller_step(design.kind, cp, cs, v[0], v[1], v[2], lo, hi, u)
        return u, cs

    zero3, zeros = np.zeros(3), np.zeros(ns)
    u0, c0 = law(zero3, zeros)
    d, g = np.zeros((plant.n_inputs, 3)), np.zeros((ns, 3))
    for j in range(3):
        u, cs = law(np.eye(3)[j], zeros)
        d[:, j], g[:, j] = u - u0, cs - c0
    e, f = np.zeros((plant.n_inputs, ns)), np.zeros((ns, ns))
    for j in range(ns):
        u, cs = law(zero3, np.eye(ns)[j])
        e[:, j], f[:, j] = u - u0, cs - c0
    return ControllerForm(u0, d, e, f, g)


@dataclass(frozen=True)
class ControllerSystem:
    """A controller as a linear system from ``v = [r, y, ym]`` to ``u - u0``: ``x' = A x + B v`` (or
    ``x+``, sampled), ``u - u0 = C x + D v``."""

    a: FloatArray
    b: FloatArray
    c: FloatArray
    d: FloatArray


def sampled_controller(form: ControllerForm) -> ControllerSystem:
    """The sampled controller of ``form``, without the states that never reach the output or another
    state (an unused integrator, the recorded outputs) or that are always zero after a sample."""
    ns = form.f.shape[0]
    off = form.f - np.diag(np.diag(form.f))
    keep = [
        i
        for i in range(ns)
        if (np.any(form.e[:, i] != 0) or np.any(off[:, i] != 0))
        and (np.any(form.f[i] != 0) or np.any(form.g[i] != 0))
    ]
    return ControllerSystem(form.f[np.ix_(keep, keep)], form.g[keep], form.e[:, keep], form.d)


def continuous_controller(design: ControllerDesign, form: ControllerForm, rate: float) -> ControllerSystem:
    """The continuous controller: the integrators of ``form`` (probed without filters at a fast ``rate``,
    Hz) followed by the filter stages' analog prototypes (:func:`simulation.filters.analog_state_space`)."""
    used = [i for i in (kernel.CS_IE, kernel.CS_IM) if np.any(form.e[:, i] != 0)]
    a_i, b_i, e_i = np.zeros((len(used), len(used))), rate * form.g[used], form.e[:, used]
    if not design.filters:
        return ControllerSystem(a_i, b_i, e_i, form.d)
    af, bf, cf, df = filters.analog_state_space(design.filters)
    direction = np.asarray(kernel.FILTER_DIRECTION[design.kind], dtype=float)
    d_w, e_w = form.g[kernel.CS_RAW], form.f[kernel.CS_RAW, used]  # the output before the filters
    ni, nf = len(used), af.shape[0]
    a = np.zeros((ni + nf, ni + nf))
    a[ni:, :ni], a[ni:, ni:] = np.outer(bf, e_w), af
    b = np.vstack([b_i, np.outer(bf, d_w)])
    c = np.hstack([df * e_i, np.outer(direction, cf)])
    return ControllerSystem(a, b, c, df * form.d)


@dataclass(frozen=True)
class ClosedLoop:
    """Closed loop from the shaped set point to the position, continuous and sampled at ``dt``."""

    continuous: LinearModel
    a_d: FloatArray
    b_d: FloatArray
    c_d: FloatArray
    dt: float


def _interconnect(
    plant: tuple[FloatArray, FloatArray, FloatArray],
    reference: tuple[FloatArray, FloatArray, FloatArray],
    ctrl: ControllerSystem,
) -> LinearModel:
    """``[plant, reference model, controller]`` states closed by ``v = [r, C_p x_p, c_m x_m]``; the same
    rows for derivatives and for sampled updates."""
    (pa, pb, c_p), (a_m, b_m, c_m) = plant, reference
    n_p, n_m, n_c = pa.shape[0], a_m.shape[0], ctrl.a.shape[0]
    n = n_p + n_m + n_c
    sp, sm, sc = slice(0, n_p), slice(n_p, n_p + n_m), slice(n_p + n_m, n)
    a, b = np.zeros((n, n)), np.zeros(n)
    a[sp, sp] = pa + pb @ ctrl.d[:, 1:2] @ c_p[None, :]
    a[sp, sc] = pb @ ctrl.c
    b[sp] = pb @ ctrl.d[:, 0]
    a[sc, sp] = ctrl.b[:, 1:2] @ c_p[None, :]
    a[sc, sc] = ctrl.a
    b[sc] = ctrl.b[:, 0]
    if n_m:
        a[sp, sm] = pb @ ctrl.d[:, 2:3] @ c_m[None, :]
        a[sc, sm] = ctrl.b[:, 2:3] @ c_m[None, :]
        a[sm, sm], b[sm] = a_m, b_m
    c = np.zeros(n)
    c[sp] = c_p
    return LinearModel(a, b, c)


def closed_loop(plant: PlantModel, design: ControllerDesign, sample_rate: float) -> ClosedLoop:
    """Assemble ``[plant, reference model, controller states]`` in continuous and sampled time; the
    sampled loop runs the kernel's own law (filter stages as the biquads it runs), the continuous one
    the integrators and the filters' analog prototypes."""
    dt, fast = 1.0 / sample_rate, 1e9
    ref = design.reference
    form_c = controller_form(plant, design, 1 / fast, filtered=False)
    x_op = plant.rest_state(0.0, form_c.u0)
    a_p, b_p = plant_jacobian(plant, x_op, form_c.u0)
    c_p = plant.c[list(plant.linear_states)]
    empty = (np.zeros((0, 0)), np.zeros(0), np.zeros(0))
    model = empty if ref is None else (ref.a, ref.b, ref.c)
    continuous = _interconnect((a_p, b_p, c_p), model, continuous_controller(design, form_c, fast))
    phi, gamma = zoh(a_p, b_p, dt)
    model_d = empty if ref is None else (*discretize(ref, dt), ref.c)
    sampled = _interconnect(
        (phi, gamma, c_p), model_d, sampled_controller(controller_form(plant, design, dt))
    )
    return ClosedLoop(continuous, sampled.a, sampled.b, sampled.c, dt)


@dataclass(frozen=True)
class Mode:
    """An oscillatory pole pair: natural frequency (rad/s), damping ratio and its share of the step."""

    omega_n: float
    zeta: float
    amplitude: float


def modes(model: LinearModel) -> list[Mode]:
    """Oscillatory modes of ``model``, largest step-response amplitude first."""
    poles, v = np.linalg.eig(model.a)
    w = np.linalg.inv(v)
    out = []
    for k, p in enumerate(poles):
        if p.imag > 1e-9 * max(1.0, abs(p)):
            residue = (model.c @ v[:, k]) * (w[k] @ model.b)
            out.append(Mode(float(abs(p)), float(-p.real / abs(p)), float(abs(2 * residue / p))))
    return sorted(out, key=lambda m: -m.amplitude)


def step_response(model: LinearModel, t: FloatArray) -> FloatArray:
    """Exact unit-step response of a stable ``model`` at times ``t`` (s, >= 0), by its modes:
    ``y(t) = C V diag((exp(p t) - 1) / p) V^-1 B``."""
    poles, v = np.linalg.eig(model.a)
    left = model.c @ v
    right = np.linalg.solve(v, model.b)
    growth = (np.exp(np.outer(t, poles)) - 1.0) / poles
    return np.asarray((growth @ (left * right)).real, dtype=np.float64)


def shaped_settling_time(model: LinearModel, shaper: Impulses, band: float) -> float | None:
    """Settling time (s, relative to the final value) of ``model``'s unit step shaped by ``shaper``."""
    poles = np.linalg.eigvals(model.a)
    if np.any(poles.real >= 0):
        return None
    slowest = float(np.min(-poles.real))
    fastest = float(np.max(np.abs(poles)))
    t_end = shaper.duration + min(12.0 / slowest, 50.0)
    n = int(min(max(2000, np.ceil(t_end * 20 * fastest / np.pi)), 400_000))
    t = np.linspace(0.0, t_end, n)
    y = np.zeros(n)
    for ti, ai in zip(shaper.times, shaper.amplitudes, strict=True):
        after = t >= ti
        y[after] += ai * step_response(model, t[after] - ti)
    m = step_metrics(t, y, float(y[-1]), 0.0, band=band)
    return m.settling_time


def stability(loop: ClosedLoop) -> dict[str, Any]:
    """Stable in continuous time, stable when sampled, and the largest sampled pole's magnitude."""
    magnitude = float(np.max(np.abs(np.linalg.eigvals(loop.a_d))))
    return {
        "continuous_stable": bool(np.all(np.linalg.eigvals(loop.continuous.a).real < 0)),
        "sampled_stable": magnitude < 1.0,
        "max_pole_magnitude": magnitude,
    }


def shaped_modes(found: list[Mode]) -> list[Mode]:
    """The modes a shaper cancels, of ``modes()``'s list: 0 <= zeta < 0.5 and at least 5 % of the
    dominant (first) mode's share of the step, in the same order."""
    if not found:
        return []
    return [m for m in found if 0 <= m.zeta < 0.5 and m.amplitude >= 0.05 * found[0].amplitude]


def _given(req: LinearizeRequest) -> str:
    """The dotted field of the parameter the request sets (of its parameters, if it sets several)."""
    given = [f"controller.params.{k}" for k in req.controller.params]
    given += [f"plant.params.{k}" for k in req.plant.params]
    if len(given) == 1:
        return given[0]
    return "controller.params" if req.controller.params else "plant.params"


class Result(BaseModel):
    """A result of the analysis: no field beyond those named."""

    model_config = ConfigDict(extra="forbid")


class DominantMode(Result):
    """A dominant oscillatory pole pair."""

    omega_n: float = Field(description="rad/s")
    zeta: float


class ModeShare(DominantMode):
    """An oscillatory pole pair and its share of the step."""

    amplitude: float


class LinearizationUnits(Result):
    """Units of the linearization's fields."""

    poles: str
    discrete_poles: str
    omega_n: str
    times: str
    shaped_settling_time: str


class Linearization(Result):
    """The ``stagelab linearize`` contract's answer (:func:`linearize`)."""

    plant: str
    controller: str
    sample_rate: float = Field(description="Hz")
    poles: list[tuple[float, float]] = Field(description="Closed-loop poles (real, imaginary), rad/s")
    discrete_poles: list[tuple[float, float]] = Field(description="Sampled-loop poles (real, imaginary)")
    stable: bool
    discrete_stable: bool
    max_discrete_pole_magnitude: float
    dc_gain: float | None = Field(description="null: unstable")
    dominant_mode: DominantMode | None
    modes: list[ModeShare]
    zv_shaper: ShaperImpulses | None
    shaped_settling_time: float | None = Field(description="s")
    units: LinearizationUnits


def linearize(data: Any) -> dict[str, Any]:
    """The ``stagelab linearize`` contract: poles, sampled poles, DC gain, dominant mode, ZV shaper."""
    req = validate_request(LinearizeRequest, data, "request")
    try:
        return _linearize(req)
    except (np.linalg.LinAlgError, OverflowError):  # e.g. a gain of 1e308: the loop's matrices overflow
        raise ScenarioError(_given(req), "too large to linearize: the closed loop overflows") from None


def _linearize(req: LinearizeRequest) -> dict[str, Any]:
    plant, ctrl = resolve(req.plant, req.controller)
    return linearization(plant, ctrl, req.sample_rate or plant.default_sample_rate, req.settling_band)


def linearization(plant: PlantModel, ctrl: ControllerDesign, rate: float, band: float) -> dict[str, Any]:
    """The :class:`Linearization` of ``plant`` closed by ``ctrl`` at ``rate`` (Hz), the shaped settling
    time into ``band`` (fraction of the step); ScenarioError naming a filter stage the rate cannot run."""
    check_rate(ctrl, rate)
    loop = closed_loop(plant, ctrl, rate)
    poles = np.linalg.eigvals(loop.continuous.a)
    zpoles = np.linalg.eigvals(loop.a_d)
    check = stability(loop)
    stable = check["continuous_stable"]
    dc = loop.continuous.dc_gain if stable else None
    found = modes(loop.continuous)
    dominant = found[0] if found else None
    shaping = shaped_modes(found)
    shaper = design([(m.omega_n, m.zeta) for m in shaping]) if shaping else None
    settle = shaped_settling_time(loop.continuous, shaper, band) if shaper and stable else None
    return {
        "plant": plant.name,
        "controller": ctrl.name,
        "sample_rate": rate,
        "poles": [[float(p.real), float(p.imag)] for p in sorted(poles, key=lambda p: (p.real, p.imag))],
        "discrete_poles": [[float(p.real), float(p.imag)] for p in sorted(zpoles, key=lambda p: -abs(p))],
        "stable": stable,
        "discrete_stable": check["sampled_stable"],
        "max_discrete_pole_magnitude": check["max_pole_magnitude"],
        "dc_gain": dc,
        "dominant_mode": None if dominant is None else {"omega_n": dominant.omega_n, "zeta": dominant.zeta},
        "modes": [{"omega_n": m.omega_n, "zeta": m.zeta, "amplitude": m.amplitude} for m in found],
        "zv_shaper": None
        if shaper is None
        else {"times": shaper.times.tolist(), "amplitudes": shaper.amplitudes.tolist()},
        "shaped_settling_time": settle,
        "units": {
            "poles": "rad/s",
            "discrete_poles": "1",
            "omega_n": "rad/s",
            "times": "s",
            "shaped_settling_time": "s",
        },
    }
