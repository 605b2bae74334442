"""Input shapers for stage set points (thesis Sections 3.2, 4.4 and 5.2.2).

A shaper is a short impulse train; a set point convolved with it becomes a staircase that leaves a
lightly damped mode without residual vibration. Times in s, frequencies in rad/s, sample rates in Hz.
"""

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
MERGE_TOLERANCE = 1e-12  # s: impulses closer in time than this are merged into one


@dataclass(frozen=True, eq=False)
class Impulses:
    """An input shaper as data: impulse times (s, ascending, first 0) and amplitudes (sum 1).

    Both are kept as read-only 1-D float64 copies of equal length >= 1; times must be >= 0.
    """

    times: FloatArray
    amplitudes: FloatArray

    def __post_init__(self) -> None:
        times = np.array(self.times, dtype=np.float64)
        amplitudes = np.array(self.amplitudes, dtype=np.float64)
        if times.ndim != 1 or times.size == 0 or not np.all(np.isfinite(times)):
            raise ValueError("times must be a non-empty 1-D array of finite values")
        if amplitudes.shape != times.shape or not np.all(np.isfinite(amplitudes)):
            raise ValueError("amplitudes must be finite and have the same 1-D length as times")
        if times[0] < 0 or np.any(np.diff(times) < 0):
            raise ValueError("times must be ascending and >= 0")
        times.flags.writeable = False
        amplitudes.flags.writeable = False
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "amplitudes", amplitudes)

    @property
    def duration(self) -> float:
        """Time of the last impulse (s): the delay the shaper adds to a move."""
        return float(self.times[-1])


IDENTITY = Impulses(np.array([0.0]), np.array([1.0]))
"""The unshaped command: a single unit impulse at 0 s."""


def _check_zeta(zeta: float) -> None:
    if not 0 <= zeta < 1:
        raise ValueError(f"zeta must satisfy 0 <= zeta < 1, got {zeta}")


def _damped_frequency(omega_n: float, zeta: float) -> float:
    """Validate a mode and return its damped frequency omega_d (rad/s), (3.9)."""
    if not (math.isfinite(omega_n) and omega_n > 0):
        raise ValueError(f"omega_n must be finite and > 0 rad/s, got {omega_n}")
    _check_zeta(zeta)
    return omega_n * math.sqrt(1 - zeta**2)


def _overshoot(zeta: float) -> float:
    """Step overshoot fraction M_p of a 2nd-order mode, (3.20)."""
    return math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))


def _two_impulses(ratio: float, t2: float) -> Impulses:
    """Impulses 1/(1+ratio) at 0 and ratio/(1+ratio) at `t2` (s), (3.19)."""
    return Impulses(np.array([0.0, t2]), np.array([1.0, ratio]) / (1 + ratio))


def zv(omega_n: float, zeta: float, n: int = 1) -> Impulses:
    """Zero Vibration shaper, (3.17)-(3.20).

    Parameters
    ----------
    omega_n : float
        Natural frequency of the mode (rad/s), > 0.
    zeta : float
        Damping ratio, 0 <= zeta < 1.
    n : int
        Odd positive integer; the second impulse is at n half damped periods (n = 1 is fastest).
    """
    omega_d = _damped_frequency(omega_n, zeta)
    if n < 1 or n % 2 != 1:
        raise ValueError(f"n must be an odd positive integer, got {n}")
    return _two_impulses(_overshoot(zeta) ** n, n * math.pi / omega_d)


def zvd(omega_n: float, zeta: float) -> Impulses:
    """Zero Vibration and Derivative shaper: amplitudes 1 : 2K : K^2 (normalised), K = M_p.

    Impulses are half a damped period apart. Parameters as for `zv`.
    """
    half_period = math.pi / _damped_frequency(omega_n, zeta)
    k = _overshoot(zeta)
    return Impulses(half_period * np.arange(3.0), np.array([1.0, 2 * k, k**2]) / (1 + k) ** 2)


def ei(omega_n: float, zeta: float, vtol: float = 0.05) -> Impulses:
    """Extra-Insensitive shaper: residual `vtol` at `omega_n`, (near) zero on either side of it.

    Approximation: Singhose's polynomial curve fits in (vtol, zeta) of the numerically optimised
    damped EI give A1, A3 and t2; t3 is one damped period. Valid for 0 <= zeta <= 0.3 and
    0 <= vtol <= 0.15, the residual at `omega_n` is then within a few percent of `vtol`; at zeta = 0
    they match the exact undamped EI ((1+vtol)/4, (1-vtol)/2, (1+vtol)/4 at 0, T/2, T) to ~1e-3.
    `omega_n` (rad/s) as for `zv`; `vtol` is the tolerated residual vibration (fraction, see
    `residual_vibration`).
    """
    period = 2 * math.pi / _damped_frequency(omega_n, zeta)
    if zeta > 0.3:
        raise ValueError(f"zeta must be <= 0.3 for the EI curve fits, got {zeta}")
    if not 0 <= vtol <= 0.15:
        raise ValueError(f"vtol must satisfy 0 <= vtol <= 0.15, got {vtol}")
    v, z = vtol, zeta
    a1 = 0.24968 + 0.24962 * v + 0.80008 * z + 1.23328 * v * z + 0.49599 * z**2 + 3.17316 * v * z**2
    a3 = 0.25149 + 0.21474 * v - 0.83249 * z + 1.41498 * v * z + 0.85181 * z**2 - 4.90094 * v * z**2
    t2 = 0.49990 + 0.46159 * v * z + 4.26169 * v * z**2 + 1.75601 * v * z**3
    t2 += 8.57843 * v**2 * z - 108.644 * v**2 * z**2 + 336.989 * v**2 * z**3
    return Impulses(np.array([0.0, t2, 1.0]) * period, np.array([a1, 1 - a1 - a3, a3]))


def convolve(*shapers: Impulses) -> Impulses:
    """Convolve shapers (multi-mode shaping); impulses within `MERGE_TOLERANCE` s are merged.

    With no argument the result is `IDENTITY`.
    """
    times, amplitudes = IDENTITY.times, IDENTITY.amplitudes
    for shaper in shapers:
        times = np.add.outer(times, shaper.times).ravel()
        amplitudes = np.multiply.outer(amplitudes, shaper.amplitudes).ravel()
    order = np.argsort(times, kind="stable")
    times, amplitudes = times[order], amplitudes[order]
    starts = np.concatenate(([True], np.diff(times) > MERGE_TOLERANCE))
    return Impulses(times[starts], np.bincount(np.cumsum(starts) - 1, weights=amplitudes).astype(np.float64))


def design(modes: Sequence[tuple[float, float]], kind: Literal["zv", "zvd", "ei"] = "zv") -> Impulses:
    """One shaper of `kind` per (omega_n (rad/s), zeta) mode, convolved; `IDENTITY` for no modes."""
    builders: dict[str, Callable[[float, float], Impulses]] = {"zv": zv, "zvd": zvd, "ei": ei}
    if kind not in builders:
        raise ValueError(f"kind must be one of {sorted(builders)}, got {kind!r}")
    return convolve(*(builders[kind](omega_n, zeta) for omega_n, zeta in modes))


def from_step(overshoot: float, peak_time: float) -> Impulses:
    """ZV shaper from a measured step, (4.43): A1 = 1/(1+M_p) at 0 s, A2 = M_p/(1+M_p) at t_p.

    `overshoot` is M_p as a fraction of the step (0 < M_p < 1), `peak_time` is t_p (s, > 0).
    """
    if not 0 < overshoot < 1:
        raise ValueError(f"overshoot must be a fraction with 0 < overshoot < 1, got {overshoot}")
    if not (math.isfinite(peak_time) and peak_time > 0):
        raise ValueError(f"peak_time must be finite and > 0 s, got {peak_time}")
    return _two_impulses(overshoot, peak_time)


def mode_from_step(overshoot: float, peak_time: float) -> tuple[float, float]:
    """``(omega_n, zeta)`` (rad/s, 1) of the second-order mode whose step overshoots by ``overshoot``
    (fraction, 0 < M_p < 1) at ``peak_time`` (s after the step, > 0).

    ``zeta = -ln M_p / sqrt(pi^2 + ln^2 M_p)`` inverts (3.20); the peak comes half a damped period after
    the step, ``t_p = pi / omega_d`` ((3.17) with n = 1, the t_2 = t_p of (4.43)/(4.44)); and
    ``omega_n = omega_d / sqrt(1 - zeta^2)`` by (3.9). ``zv(*mode_from_step(M_p, t_p))`` is ``from_step``.
    """
    from_step(overshoot, peak_time)  # the same validation
    log = math.log(overshoot)
    zeta = -log / math.sqrt(math.pi**2 + log**2)
    return math.pi / peak_time / math.sqrt(1 - zeta**2), zeta


def from_measured_step(t: FloatArray, y: FloatArray, initial: float, final: float) -> Impulses:
    """ZV shaper (`from_step`) from an under-damped step trace, rising or falling, at any offset.

    The peak sample is refined by the parabola through it and its two neighbours.

    Parameters
    ----------
    t : FloatArray
        Sample times (s), strictly increasing; the step is applied at ``t[0]``.
    y : FloatArray
        Measured position, same length as `t`, noise-free or filtered.
    initial, final : float
        Position before the step and settled position after it (units of `y`).
    """
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if t.ndim != 1 or t.size < 3 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError("t must be a finite, strictly increasing 1-D array of >= 3 samples")
    if y.shape != t.shape or not np.all(np.isfinite(y)):
        raise ValueError("y must be finite and have the same length as t")
    if not (math.isfinite(initial) and math.isfinite(final)) or final == initial:
        raise ValueError(f"final must differ from initial, both finite, got {initial} and {final}")
    progress = (y - initial) / (final - initial)
    k = int(np.argmax(progress))
    peak_time, peak = float(t[k]), float(progress[k])
    if 0 < k < t.size - 1:
        span = float(t[k + 1] - t[k - 1])
        a, b, c = np.polyfit((t[k - 1 : k + 2] - t[k]) / span, progress[k - 1 : k + 2], 2)
        if a < 0:
            peak_time, peak = peak_time - span * b / (2 * a), c - b**2 / (4 * a)
    if peak <= 1:
        raise ValueError("y has no overshoot beyond final: the step is not under-damped")
    return from_step(peak - 1, peak_time - float(t[0]))


def sensitivity(shaper: Impulses, omega: FloatArray, zeta: float) -> FloatArray:
    """`residual_vibration` at each natural frequency in `omega` (rad/s, >= 0, any shape)."""
    omega = np.asarray(omega, dtype=np.float64)
    if not np.all(np.isfinite(omega)) or np.any(omega < 0):
        raise ValueError("omega must be finite and >= 0 rad/s")
    _check_zeta(zeta)
    w = omega[..., np.newaxis]
    lag = shaper.duration - shaper.times
    terms = shaper.amplitudes * np.exp(w * (1j * math.sqrt(1 - zeta**2) * shaper.times - zeta * lag))
    return np.asarray(np.abs(terms.sum(axis=-1)), dtype=np.float64)


def residual_vibration(shaper: Impulses, omega_n: float, zeta: float) -> float:
    """Residual vibration (3.12), normalised so that `IDENTITY` gives 1.

    V = exp(-zeta omega_n t_N) sqrt(C^2 + S^2), C = sum A_i exp(zeta omega_n t_i) cos(omega_d t_i),
    S likewise with sin, t_N the last impulse time: the vibration amplitude after the last impulse
    relative to that of a unit impulse applied at t_N. The thesis's B_i = A_i / sqrt(1 - zeta^2)
    is dropped so that the ratio is exactly 1 without shaping.
    """
    _damped_frequency(omega_n, zeta)
    return float(sensitivity(shaper, np.array([omega_n]), zeta)[0])


def digitize(shaper: Impulses, sample_rate: float) -> tuple[NDArray[np.int64], FloatArray]:
    """Distinct delays in whole samples (rounded) at `sample_rate` (Hz) and their summed amplitudes."""
    if not (math.isfinite(sample_rate) and sample_rate > 0):
        raise ValueError(f"sample_rate must be finite and > 0 Hz, got {sample_rate}")
    samples = np.rint(shaper.times * sample_rate).astype(np.int64)
    delays, index = np.unique(samples, return_inverse=True)
    return delays, np.bincount(index, weights=shaper.amplitudes).astype(np.float64)


def shape(
    setpoints: FloatArray, delays: NDArray[np.int64], amplitudes: FloatArray, previous: float | FloatArray
) -> FloatArray:
    """Apply a digitized shaper to a block of set points: out[n] = sum_i A_i r[n - k_i].

    Parameters
    ----------
    setpoints : FloatArray
        Set point r[n] per sample, 1-D.
    delays, amplitudes : NDArray
        Delays k_i (samples, >= 0) and amplitudes A_i, as returned by `digitize`.
    previous : float or FloatArray
        r[m] for m < 0: a constant, or the last max(delays) set points, oldest first.
    """
    r = np.asarray(setpoints, dtype=np.float64)
    k = np.asarray(delays)
    a = np.asarray(amplitudes, dtype=np.float64)
    if r.ndim != 1:
        raise ValueError("setpoints must be a 1-D array")
    if k.ndim != 1 or k.size == 0 or not np.issubdtype(k.dtype, np.integer) or np.any(k < 0):
        raise ValueError("delays must be a non-empty 1-D array of integers >= 0")
    if a.shape != k.shape:
        raise ValueError("amplitudes must have the same length as delays")
    depth = int(k.max())
    history = np.asarray(previous, dtype=np.float64)
    if history.ndim == 0:
        history = np.full(depth, history)
    elif history.shape != (depth,):
        raise ValueError(f"previous must be a scalar or the last max(delays) = {depth} set points")
    padded = np.concatenate((history, r))
    out = np.zeros_like(r)
    for delay, amplitude in zip(k, a, strict=True):
        out += amplitude * padded[depth - delay : depth - delay + r.size]
    return out


class StaircaseShaper:
    """Stateful block shaper for a live loop: keeps the set-point history across blocks.

    `shaper` is digitized at the controller's `sample_rate` (Hz); `initial` is the set point held
    before the first block.
    """

    def __init__(self, shaper: Impulses, sample_rate: float, initial: float) -> None:
        self._delays, self._amplitudes = digitize(shaper, sample_rate)
        self._history = np.full(int(self._delays[-1]), float(initial))
        self._identity = self._delays.size == 1 and self._delays[0] == 0 and self._amplitudes[0] == 1.0

    def process(self, setpoints: FloatArray) -> FloatArray:
        """Shape one block of set points (1-D, one per sample) and remember its history."""
        if self._identity:
            return np.array(setpoints, dtype=np.float64)
        out = shape(setpoints, self._delays, self._amplitudes, self._history)
        padded = np.concatenate((self._history, np.asarray(setpoints, dtype=np.float64)))
        self._history = padded[padded.size - self._history.size :]
        return out

    def reset(self, value: float) -> None:
        """Forget the history and hold `value`, so the shaped output is `value` (bumpless)."""
        self._history = np.full(self._history.size, float(value))
