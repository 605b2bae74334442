"""Set-point trajectories of the two-axis stage: jerk-limited point-to-point moves (input-shaped or not),
raster scans and spiral scans, sampled at a given rate (docs/trajectories.md).

Each generator takes a pydantic spec (SI units: m, s, m/s, m/s^2, m/s^3, rad/s) and a sample rate (Hz)
and returns a :class:`Trajectory`: one (x, y) set point (m) per sample, the first at t = 0, the stage at
rest at the first and the last sample. Moves and rasters are built from segments of constant jerk and
evaluated in closed form, so their velocity, acceleration and jerk never exceed the limits; a spiral is
its exact Archimedean path, traversed on a jerk-limited time warp, its limits checked from its analytic
derivatives.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import model_validator

from simulation.params import Params, quantity
from simulation.plants.base import FloatArray
from simulation.shapers import design, digitize, shape

Segment = tuple[float, float]
"""A piece of a profile: its duration (s) and its constant jerk (unit/s^3)."""
MAX_SAMPLES = 10_000_000  # samples of one trajectory (1000 s at 10 kHz)
LIMIT_SLACK = 1e-9  # relative: a spiral's derivative may exceed its limit by this much (rounding)


class Limits(Params):
    """Each axis's kinematic limits (the same on x and y)."""

    v_max: float = quantity(10e-3, "m/s", "Largest speed of each axis", gt=0.0)
    a_max: float = quantity(1.0, "m/s^2", "Largest acceleration of each axis", gt=0.0)
    j_max: float = quantity(1000.0, "m/s^3", "Largest jerk of each axis", gt=0.0)


class Shaping(Params):
    """An input shaper convolved with a move's profile (``simulation.shapers``), designed for one mode."""

    kind: Literal["zv", "zvd", "ei"] = quantity("zv", "", "Shaper: zero vibration, ZV and derivative, EI")
    omega_n: float = quantity(..., "rad/s", "Natural frequency of the mode to cancel", gt=0.0)
    zeta: float = quantity(0.0, "1", "Damping ratio of that mode", ge=0.0, le=0.3)


class MoveSpec(Params):
    """A point-to-point XY move along the straight line, both axes arriving together."""

    start: tuple[float, float] = quantity((0.0, 0.0), "m", "Where the move starts, at rest (x, y)")
    end: tuple[float, float] = quantity(..., "m", "Where it ends, at rest (x, y)")
    limits: Limits = quantity(Limits(), "", "Kinematic limits of each axis")
    shaping: Shaping | None = quantity(None, "", "Input shaper convolved with the profile (None: unshaped)")


class RasterSpec(Params):
    """A bidirectional raster: lines along x at constant speed across the field, the next line's y step
    and the x reversal in the turnaround beyond the field's edge."""

    origin: tuple[float, float] = quantity((0.0, 0.0), "m", "The field's corner of least x and y")
    width: float = quantity(..., "m", "Field size along x (the line length)", gt=0.0)
    height: float = quantity(..., "m", "Field size along y (first to last line)", ge=0.0)
    line_rate: float = quantity(..., "1/s", "Lines per second (a line and its turnaround)", gt=0.0)
    lines: int = quantity(..., "1", "Number of lines", ge=2, le=100_000)
    limits: Limits = quantity(Limits(), "", "Kinematic limits of each axis")


class SpiralSpec(Params):
    """An Archimedean spiral ``r = pitch theta / (2 pi)`` from the centre out to ``radius``, at constant
    angular velocity (``cav``) or constant linear velocity (``clv``, with a constant-angular-velocity core
    where ``v^2 / r`` would exceed the limits)."""

    centre: tuple[float, float] = quantity((0.0, 0.0), "m", "Centre of the spiral (x, y)")
    radius: float = quantity(..., "m", "Outer radius", gt=0.0)
    pitch: float = quantity(..., "m", "Radial distance between turns", gt=0.0)
    mode: Literal["cav", "clv"] = quantity("cav", "", "Constant angular or constant linear velocity")
    angular_velocity: float | None = quantity(None, "rad/s", "Angular velocity (cav)", gt=0.0)
    linear_velocity: float | None = quantity(None, "m/s", "Speed along the path (clv)", gt=0.0)
    limits: Limits = quantity(Limits(), "", "Kinematic limits of each axis")

    @model_validator(mode="after")
    def _speed(self) -> SpiralSpec:
        if self.pitch > self.radius:
            raise ValueError("pitch: must not exceed radius")
        need = "angular_velocity" if self.mode == "cav" else "linear_velocity"
        if getattr(self, need) is None:
            raise ValueError(f"{need}: required for mode {self.mode!r}")
        return self


@dataclass(frozen=True)
class Trajectory:
    """Set points (samples x 2: x, y, m) at ``sample_rate`` (Hz) from t = 0; ``active`` marks the samples
    of the scan's active part (a move: every sample; a raster: the lines, not the turnarounds; a spiral:
    the constant-speed part, not the ramps)."""

    setpoints: FloatArray
    active: np.ndarray
    sample_rate: float

    @property
    def t(self) -> FloatArray:
        """Sample times (s)."""
        return np.arange(self.setpoints.shape[0]) / self.sample_rate


def _check_rate(sample_rate: float) -> None:
    if not (math.isfinite(sample_rate) and sample_rate > 0):
        raise ValueError("sample_rate: must be a positive number of Hz")


def _samples(duration: float, sample_rate: float, field: str) -> int:
    """Samples from t = 0 to the first at or after ``duration`` (s); ValueError naming ``field`` (what
    sets the duration) beyond :data:`MAX_SAMPLES`."""
    count = math.ceil(duration * sample_rate) + 1
    if count > MAX_SAMPLES:
        raise ValueError(f"{field}: {duration:.4g} s at {sample_rate:.4g} Hz exceeds {MAX_SAMPLES} samples")
    return count


def ramp(change: float, a_max: float, j_max: float) -> Segment:
    """``(t_j, t_a)`` (s) of the fastest jerk-limited change of velocity by ``change`` (> 0) from rest
    acceleration to rest acceleration: jerk ``j_max`` for ``t_j``, acceleration ``a_max`` for ``t_a``,
    jerk ``-j_max`` for ``t_j``; ``a_max`` is reached only if ``change >= a_max^2 / j_max``."""
    if change * j_max >= a_max * a_max:
        return a_max / j_max, change / a_max - a_max / j_max
    return math.sqrt(change / j_max), 0.0


def ramp_duration(change: float, a_max: float, j_max: float) -> float:
    """Duration (s) of :func:`ramp`: ``change / a_max + a_max / j_max``, or ``2 sqrt(change / j_max)``."""
    t_j, t_a = ramp(change, a_max, j_max)
    return 2.0 * t_j + t_a


def scurve(distance: float, limits: Limits) -> tuple[float, float, float]:
    """``(t_j, t_a, t_v)`` (s) of the fastest rest-to-rest third-order (S-curve) profile over ``distance``
    (m, > 0): the seven phases jerk ``+j``, ``0``, ``-j`` (``t_j``, ``t_a``, ``t_j``), cruise ``t_v``, and
    the mirror image; total ``4 t_j + 2 t_a + t_v``. The peak speed is ``v_max`` if the distance allows it,
    else the largest that does."""
    v, a, j = limits.v_max, limits.a_max, limits.j_max
    t_j, t_a = ramp(v, a, j)
    if distance >= v * (2.0 * t_j + t_a):
        return t_j, t_a, distance / v - (2.0 * t_j + t_a)
    if v * j >= a * a and distance >= 2.0 * a**3 / j**2:  # a_max reached, v_max not
        peak = 0.5 * a * (math.sqrt((a / j) ** 2 + 4.0 * distance / a) - a / j)
        return a / j, peak / a - a / j, 0.0
    peak = (distance * distance * j / 4.0) ** (1.0 / 3.0)  # neither reached
    return math.sqrt(peak / j), 0.0, 0.0


def scurve_segments(t_j: float, t_a: float, t_v: float, jerk: float) -> list[Segment]:
    """The seven constant-jerk segments of :func:`scurve`'s durations at peak jerk ``jerk``."""
    rise = [(t_j, jerk), (t_a, 0.0), (t_j, -jerk)]
    return [*rise, (t_v, 0.0), *((d, -j) for d, j in rise)]


def evaluate(
    segments: Sequence[Segment], t: FloatArray, start: float = 0.0, speed: float = 0.0
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Position, velocity, acceleration and jerk at times ``t`` (s) of the profile that starts at ``start``
    with velocity ``speed`` and zero acceleration and follows ``segments``, in closed form (each segment a
    cubic); after the last segment it goes on with the last velocity and acceleration, at zero jerk."""
    durations = np.array([d for d, _ in segments], dtype=float)
    jerks = np.array([j for _, j in segments], dtype=float)
    edges = np.concatenate(([0.0], np.cumsum(durations)))
    n = durations.size
    p, v, a = np.empty(n + 1), np.empty(n + 1), np.empty(n + 1)
    p[0], v[0], a[0] = start, speed, 0.0
    for k in range(n):
        d, j = durations[k], jerks[k]
        p[k + 1] = p[k] + v[k] * d + a[k] * d * d / 2.0 + j * d**3 / 6.0
        v[k + 1] = v[k] + a[k] * d + j * d * d / 2.0
        a[k + 1] = a[k] + j * d
    at = np.searchsorted(edges[1:], t, side="right")  # segment index; n: after the last one
    jerk = np.append(jerks, 0.0)[at]
    tau = t - edges[at]
    pos = p[at] + v[at] * tau + a[at] * tau**2 / 2.0 + jerk * tau**3 / 6.0
    return pos, v[at] + a[at] * tau + jerk * tau**2 / 2.0, a[at] + jerk * tau, jerk


def move(spec: MoveSpec, sample_rate: float) -> Trajectory:
    """The S-curve move of ``spec``: the axis with the larger share of the travel at its limits, the other
    scaled so both arrive together on the straight line, then (with ``spec.shaping``) convolved with the
    shaper, which delays the arrival by its duration; the last sample is ``spec.end`` exactly."""
    _check_rate(sample_rate)
    start, end = np.array(spec.start), np.array(spec.end)
    travel = end - start
    length = float(np.hypot(*travel))
    if length == 0.0:
        raise ValueError("end: must differ from start")
    share = float(np.max(np.abs(travel))) / length  # the leading axis's share of the path
    lim = spec.limits
    path = Limits(v_max=lim.v_max / share, a_max=lim.a_max / share, j_max=lim.j_max / share)
    t_j, t_a, t_v = scurve(length, path)
    duration = 4.0 * t_j + 2.0 * t_a + t_v
    delays = np.zeros(1, dtype=np.int64)
    amplitudes = np.ones(1)
    if spec.shaping is not None:
        shaper = design([(spec.shaping.omega_n, spec.shaping.zeta)], spec.shaping.kind)
        delays, amplitudes = digitize(shaper, sample_rate)
    arrived = _samples(duration, sample_rate, "limits") - 1 + int(delays[-1])  # every delayed copy is in
    t = np.arange(arrived + 1) / sample_rate
    s = evaluate(scurve_segments(t_j, t_a, t_v, path.j_max), t)[0]
    fraction = np.clip(s / length, 0.0, 1.0)
    fraction[t >= duration] = 1.0
    setpoints = np.empty((t.size, 2))
    for axis in range(2):
        raw = np.where(fraction == 1.0, end[axis], start[axis] + fraction * travel[axis])
        setpoints[:, axis] = shape(raw, delays, amplitudes, float(start[axis]))
    setpoints[arrived] = end
    return Trajectory(setpoints, np.ones(t.size, dtype=bool), sample_rate)


def line_speed(width: float, line_rate: float, limits: Limits, dwell: float = 0.0) -> float:
    """The line speed (m/s) of a raster whose line and turnaround last ``1 / line_rate`` s, the turnaround
    the longer of the reversal from ``+v`` to ``-v`` (:func:`ramp`) and ``dwell`` (s): the smallest root of
    ``width / v + max(ramp_duration(2 v), dwell) = 1 / line_rate``. Its left side falls, then rises, with
    ``v``: the least is found by golden section, the root below it by bisection."""
    a, j = limits.a_max, limits.j_max
    period = 1.0 / line_rate

    def needs(v: float) -> float:
        return width / v + max(ramp_duration(2.0 * v, a, j), dwell)

    low, high = width / period, limits.v_max  # needs(low) > period
    if low >= high:
        raise ValueError(f"line_rate: at most {limits.v_max / width:.4g} lines/s at limits.v_max")
    golden = (math.sqrt(5.0) - 1.0) / 2.0
    left, right = low, high
    for _ in range(200):
        m1, m2 = right - golden * (right - left), left + golden * (right - left)
        left, right = (left, m2) if needs(m1) <= needs(m2) else (m1, right)
    fastest = 0.5 * (left + right)
    if needs(fastest) > period:
        most = 1.0 / needs(fastest)
        raise ValueError(f"line_rate: at most {most:.4g} lines/s over this width within the limits")
    high = fastest
    for _ in range(200):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if needs(mid) > period else (low, mid)
    return high


def raster(spec: RasterSpec, sample_rate: float) -> Trajectory:
    """The raster of ``spec``: from rest at ``origin - (run-up, 0)``, ``lines`` lines at the constant
    :func:`line_speed`, alternately +x and -x, each turnaround a jerk-limited reversal beyond the field's
    edge during which y steps by ``height / (lines - 1)`` (an S-curve slowed to the turnaround's
    duration); it ends at rest past the last line's end."""
    _check_rate(sample_rate)
    lim = spec.limits
    pitch = spec.height / (spec.lines - 1)
    step = scurve(pitch, lim) if pitch > 0.0 else (0.0, 0.0, 0.0)
    stepping = 4.0 * step[0] + 2.0 * step[1] + step[2]
    v = line_speed(spec.width, spec.line_rate, lim, stepping)
    t_j, t_a = ramp(v, lim.a_max, lim.j_max)
    r_j, r_a = ramp(2.0 * v, lim.a_max, lim.j_max)
    turn = max(2.0 * r_j + r_a, stepping)
    # the reversal and the y step stretched to the turnaround by 1/c: a reversal's acceleration x c and
    # jerk x c^2 (its end speeds kept), a step's speed x c, acceleration x c^2 and jerk x c^3
    c = (2.0 * r_j + r_a) / turn
    run_up = v * (2.0 * t_j + t_a) / 2.0
    line = spec.width / v
    y_segments: list[Segment] = [(2.0 * t_j + t_a + line, 0.0)]
    if pitch > 0.0:
        slow = stepping / turn
        y_step = [(d / slow, j * slow**3) for d, j in scurve_segments(*step, lim.j_max)]
    else:
        y_step = [(turn, 0.0)]
    x_segments: list[Segment] = [(t_j, lim.j_max), (t_a, 0.0), (t_j, -lim.j_max)]
    active: list[int] = []
    for k in range(spec.lines):
        direction = 1.0 if k % 2 == 0 else -1.0
        active.append(len(x_segments))
        x_segments.append((line, 0.0))
        if k < spec.lines - 1:
            jerk = direction * lim.j_max * c * c
            x_segments += [(r_j / c, -jerk), (r_a / c, 0.0), (r_j / c, jerk)]
            y_segments += [*y_step, (line, 0.0)]
    final = -1.0 if spec.lines % 2 == 1 else 1.0  # the last line ran +x if there is an odd number
    x_segments += [(t_j, final * lim.j_max), (t_a, 0.0), (t_j, -final * lim.j_max)]
    duration = sum(d for d, _ in x_segments)
    t = np.arange(_samples(duration, sample_rate, "lines")) / sample_rate
    x0, y0 = spec.origin
    setpoints = np.column_stack([evaluate(x_segments, t, x0 - run_up)[0], evaluate(y_segments, t, y0)[0]])
    edges = np.concatenate(([0.0], np.cumsum([d for d, _ in x_segments])))
    segment = np.searchsorted(edges[1:], t, side="right")
    return Trajectory(setpoints, np.isin(segment, active), sample_rate)


def _spiral_law(spec: SpiralSpec) -> tuple[float, float, float]:
    """``(b, core, scale)`` of the spiral's nominal law ``dtheta/dtau = scale / sqrt(theta^2 + core^2)``
    (``b = pitch / (2 pi)`` m/rad; ``core = 0`` for cav, whose law is ``dtheta/dtau = scale``)."""
    b = spec.pitch / (2.0 * math.pi)
    if spec.mode == "cav":
        assert spec.angular_velocity is not None
        return b, 0.0, spec.angular_velocity
    assert spec.linear_velocity is not None
    v, lim = spec.linear_velocity, spec.limits
    # inside the core radius the speed falls below v and the angular velocity tends to v / core_radius:
    # v^2 / r at most half the acceleration limit and v^3 / r^2 at most half the jerk limit
    core_radius = max(2.0 * v * v / lim.a_max, math.sqrt(2.0 * v**3 / lim.j_max), b)
    return b, core_radius / b, v / b


def _nominal_time(theta: FloatArray, core: float, scale: float) -> FloatArray:
    """Nominal time (s) at which the law of :func:`_spiral_law` reaches ``theta`` (rad) from 0."""
    if core == 0.0:
        return theta / scale
    root = np.sqrt(theta * theta + core * core)
    return 0.5 * (theta * root + core * core * np.arcsinh(theta / core)) / scale


def spiral(spec: SpiralSpec, sample_rate: float) -> Trajectory:
    """The spiral of ``spec``: its nominal law (:func:`_spiral_law`) traversed on a time warp ``tau(t)``
    that is an S-curve from rest to rest with ``dtau/dt <= 1``, so the scan starts at the centre and ends at
    ``radius`` at rest; a field error names the speed if any axis's speed, acceleration or jerk (from the
    analytic derivatives) exceeds the limits."""
    _check_rate(sample_rate)
    lim = spec.limits
    b, core, scale = _spiral_law(spec)
    theta_end = spec.radius / b
    nominal = float(_nominal_time(np.array([theta_end]), core, scale)[0])
    speed = b * math.hypot(1.0, theta_end) * (scale if core == 0.0 else scale / math.hypot(theta_end, core))
    # the warp's own limits: its tangential acceleration and jerk at most half of each axis's limits
    warp = Limits(v_max=1.0, a_max=lim.a_max / (2.0 * speed), j_max=lim.j_max / (2.0 * speed))
    t_j, t_a, t_v = scurve(nominal, warp)
    field = "angular_velocity" if spec.mode == "cav" else "linear_velocity"
    if t_v <= 0.0:
        raise ValueError(f"{field}: not reached: the ramps to it and back take longer than the spiral")
    duration = 4.0 * t_j + 2.0 * t_a + t_v
    t = np.arange(_samples(duration, sample_rate, field)) / sample_rate
    tau, dtau, ddtau, dddtau = evaluate(scurve_segments(t_j, t_a, t_v, warp.j_max), t)
    tau = np.clip(tau, 0.0, nominal)
    tau[t >= duration] = nominal
    theta = _invert(tau, core, scale, theta_end)
    theta[t >= duration] = theta_end
    # dtheta/dtau = g(theta) and its derivatives along the path
    if core == 0.0:
        g, g1, g2 = np.full_like(theta, scale), np.zeros_like(theta), np.zeros_like(theta)
    else:
        q = theta * theta + core * core
        g = scale / np.sqrt(q)
        g1 = -scale * theta * q**-1.5
        g2 = -scale * (core * core - 2.0 * theta * theta) * q**-2.5
    w1 = g * dtau  # dtheta/dt and its time derivatives by the chain rule
    w2 = g * g1 * dtau**2 + g * ddtau
    w3 = g * (g1 * g1 + g * g2) * dtau**3 + 3.0 * g * g1 * dtau * ddtau + g * dddtau
    rot = np.exp(1j * theta)
    f = 1.0 + 1j * theta
    z = b * theta * rot
    dz = b * rot * w1 * f
    u = w2 * f + 1j * w1 * w1 * (f + 1.0)  # ddz = b rot u
    dddz = b * rot * (1j * w1 * u + w3 * f + 1j * w1 * w2 + 2j * w1 * w2 * (f + 1.0) - w1**3)
    for name, value, limit in (
        ("speed", dz, lim.v_max),
        ("acceleration", b * rot * u, lim.a_max),
        ("jerk", dddz, lim.j_max),
    ):
        peak = float(max(np.max(np.abs(value.real)), np.max(np.abs(value.imag))))
        if peak > limit * (1.0 + LIMIT_SLACK):
            raise ValueError(f"{field}: the spiral needs an axis {name} of {peak:.4g}, beyond {limit:.4g}")
    setpoints = np.column_stack([spec.centre[0] + z.real, spec.centre[1] + z.imag])
    cruise = (t >= 2.0 * t_j + t_a) & (t <= 2.0 * t_j + t_a + t_v)
    return Trajectory(setpoints, cruise, sample_rate)


def _invert(tau: FloatArray, core: float, scale: float, theta_end: float) -> FloatArray:
    """The angle (rad) the nominal law reaches at nominal time ``tau`` (s), by Newton's method from
    above (the nominal time is convex in theta, so the iterates fall monotonically onto the root)."""
    if core == 0.0:
        return np.minimum(tau * scale, theta_end)
    theta = np.full_like(tau, theta_end)
    for _ in range(100):
        step = (_nominal_time(theta, core, scale) - tau) * scale / np.sqrt(theta * theta + core * core)
        theta = np.maximum(theta - step, 0.0)
        if np.max(np.abs(step)) <= 1e-12 * theta_end:
            break
    return theta
