"""Excitation signals for identification, and their check against a loop's limits before a run.

Four kinds, each sampled at the loop's rate and ``amplitude`` at its peak:
- ``chirp``: logarithmic swept sine from ``f_min`` to ``f_max``, ``periods`` sweeps back to back;
- ``multisine``: Schroeder-phased sum of harmonics of one period (``duration / periods``), repeated
  ``periods`` times: a whole number of periods, so the spectra of each period are leakage-free and
  can be averaged (the first period is discarded as the transient);
- ``prbs``: maximum-length binary sequence (``scipy.signal.max_len_seq``), each bit held so that its
  spectrum is flat to within 3 dB up to ``f_max``, the longest whole period that fits repeated;
- ``stepped_sine``: ``points`` log-spaced sines in turn, each a whole number of cycles (a multiple
  of 4) after a settling third of its dwell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.signal
from pydantic import ValidationInfo, field_validator

from simulation.catalog import ScenarioError
from simulation.params import Params, quantity
from simulation.plants.base import FloatArray

Kind = Literal["chirp", "multisine", "prbs", "stepped_sine"]
Injection = Literal["setpoint", "plant_input"]
MAX_LINES = 400
"""A multisine excites at most this many harmonics (log-spaced among those in the band)."""
MAX_PRBS_BITS = 22


class ExcitationParams(Params):
    """One excitation: what, where, how strong, over which band, for how long."""

    kind: Kind = quantity(..., "", "Signal: chirp (log swept sine), multisine, prbs or stepped_sine")
    injection: Injection = quantity(
        "setpoint",
        "",
        "Where it is added: the set point (closed-loop response) or the controller's output (the plant "
        "input, loop closed)",
    )
    amplitude: float = quantity(
        ...,
        "m at the set point; the plant input's unit at the plant input",
        "Peak amplitude, in the unit of the injection point: m at the set point, the plant input's "
        "unit (V for the solenoid's differential drive, m for the input-referred drives) at the plant input",
        gt=0.0,
    )
    f_min: float = quantity(..., "Hz", "Lowest frequency of the band", gt=0.0)
    f_max: float = quantity(..., "Hz", "Highest frequency of the band (at most the loop's Nyquist)", gt=0.0)
    duration: float = quantity(..., "s", "Length of the excitation", gt=0.0, le=3600.0)
    periods: int = quantity(
        4, "1", "Repetitions: chirp sweeps, multisine or PRBS periods (multisine: at least 2)", ge=1, le=1000
    )
    points: int = quantity(30, "1", "Frequencies of a stepped sine", ge=2, le=1000)

    @field_validator("f_max")
    @classmethod
    def _band(cls, v: float, info: ValidationInfo) -> float:
        f_min = info.data.get("f_min")
        if f_min is not None and v <= f_min:
            raise ValueError(f"must exceed f_min ({f_min} Hz)")
        return v


@dataclass(frozen=True)
class Signal:
    """A sampled excitation (unit of the injection point) with what its estimator needs.

    ``period`` (samples) and ``skip`` (leading samples to discard) are set for periodic signals;
    ``lines`` are the excited frequencies (Hz) of a multisine or a stepped sine; ``windows`` holds
    each stepped-sine point's integration window ``[start, stop)`` in samples.
    """

    params: ExcitationParams
    values: FloatArray
    sample_rate: float
    period: int | None = None
    skip: int = 0
    lines: FloatArray | None = None
    windows: tuple[tuple[int, int], ...] = ()


def _fail(field: str, message: str) -> ScenarioError:
    return ScenarioError(f"excitation.{field}", message)


def generate(params: ExcitationParams, sample_rate: float) -> Signal:
    """The samples of ``params`` at ``sample_rate`` (Hz); ScenarioError names the field that cannot fit."""
    fs = float(sample_rate)
    if params.f_max > fs / 2:
        raise _fail("f_max", f"{params.f_max:.6g} Hz is above the loop's Nyquist frequency {fs / 2:.6g} Hz")
    n = round(params.duration * fs)
    if params.kind == "chirp":
        return _chirp(params, fs, n)
    if params.kind == "multisine":
        return _multisine(params, fs, n)
    if params.kind == "prbs":
        return _prbs(params, fs, n)
    return _stepped_sine(params, fs, n)


def _chirp(params: ExcitationParams, fs: float, n: int) -> Signal:
    sweep = n // params.periods
    if sweep / fs < 4.0 / params.f_min:
        raise _fail(
            "duration",
            f"one sweep (duration / periods = {sweep / fs:.4g} s) must last at least 4 / f_min "
            f"= {4.0 / params.f_min:.4g} s",
        )
    t = np.arange(sweep) / fs
    one = scipy.signal.chirp(t, params.f_min, t[-1], params.f_max, method="logarithmic", phi=-90.0)
    return Signal(params, params.amplitude * np.tile(one, params.periods), fs)


def _multisine(params: ExcitationParams, fs: float, n: int) -> Signal:
    if params.periods < 2:
        raise _fail("periods", "a multisine needs at least 2 periods (the first is the transient)")
    period = n // params.periods
    resolution = fs / period
    first, last = math.ceil(params.f_min / resolution - 1e-9), math.floor(params.f_max / resolution + 1e-9)
    if resolution > params.f_min or last < first:
        raise _fail(
            "duration",
            f"one period (duration / periods = {period / fs:.4g} s) must last at least 1 / f_min "
            f"= {1 / params.f_min:.4g} s",
        )
    harmonics = np.arange(first, last + 1)
    if harmonics.size > MAX_LINES:
        harmonics = np.unique(np.round(np.geomspace(first, last, MAX_LINES)).astype(int))
    k = np.arange(1, harmonics.size + 1)
    phases = -np.pi * k * (k - 1) / harmonics.size  # Schroeder: a low crest factor for a flat spectrum
    t = np.arange(period) / fs
    one = np.cos(2 * np.pi * np.outer(t, harmonics * resolution) + phases).sum(axis=1)
    one *= params.amplitude / np.max(np.abs(one))
    return Signal(
        params,
        np.tile(one, params.periods),
        fs,
        period=period,
        skip=period,
        lines=np.asarray(harmonics * resolution, dtype=np.float64),
    )


def _prbs(params: ExcitationParams, fs: float, n: int) -> Signal:
    hold = max(1, math.floor(0.44 * fs / params.f_max))  # the held PRBS's spectrum is -3 dB at 0.44 / bit
    available = n // params.periods // hold
    bits = min(MAX_PRBS_BITS, math.floor(math.log2(available + 1))) if available >= 3 else 0
    length = (2**bits - 1) * hold
    if bits < 2 or length / fs < 1 / params.f_min:
        raise _fail(
            "duration",
            f"one PRBS period (at most duration / periods = {n / params.periods / fs:.4g} s, whole "
            f"sequences of {hold} samples per bit) must last at least 1 / f_min = {1 / params.f_min:.4g} s",
        )
    sequence = scipy.signal.max_len_seq(bits)[0].astype(float) * 2.0 - 1.0
    one = np.repeat(sequence, hold) * params.amplitude
    return Signal(params, np.tile(one, params.periods), fs, period=length)


def _stepped_sine(params: ExcitationParams, fs: float, n: int) -> Signal:
    dwell = n // params.points
    settle = dwell // 3
    window = dwell - settle
    if window / fs * params.f_min < 4:
        raise _fail(
            "duration",
            f"each of the {params.points} points integrates over {window / fs:.4g} s, less than 4 cycles "
            f"of f_min ({4 / params.f_min:.4g} s); raise duration or lower points",
        )
    values = np.zeros(dwell * params.points)
    lines, windows = [], []
    for k, f in enumerate(np.geomspace(params.f_min, params.f_max, params.points)):
        cycles = 4 * max(1, round(f * window / fs / 4))
        f_exact = min(cycles * fs / window, fs / 2)
        start = k * dwell
        t = np.arange(dwell) / fs
        values[start : start + dwell] = params.amplitude * np.sin(2 * np.pi * f_exact * t)
        lines.append(f_exact)
        windows.append((start + settle, start + dwell))
    return Signal(params, values, fs, lines=np.array(lines), windows=tuple(windows))


@dataclass(frozen=True)
class Limits:
    """What an excitation must respect on a loop, at its operating point (SI units).

    ``direction`` is how a scalar plant-input excitation is spread over the plant's inputs
    (``u = controller output + direction * excitation``); ``slew`` is each input's largest rate
    (unit/s, inf: none); ``travel`` the position's range (m).
    """

    operating_position: float
    travel: tuple[float, float]
    operating_outputs: FloatArray
    output_low: FloatArray
    output_high: FloatArray
    slew: FloatArray
    direction: FloatArray
    inputs: tuple[str, ...]
    input_units: tuple[str, ...]


def check(signal: Signal, limits: Limits) -> None:
    """Raise ScenarioError naming ``excitation.amplitude`` if ``signal`` leaves the travel (set point)
    or an input's clamp or slew limit (plant input) at the operating point.

    The controller's own reaction to the excitation is not predicted here: a trip during the run
    still stops it safely and keeps what was measured."""
    peak = float(np.max(np.abs(signal.values)))
    if signal.params.injection == "setpoint":
        low, high = limits.operating_position - peak, limits.operating_position + peak
        if low < limits.travel[0] or high > limits.travel[1]:
            raise _fail(
                "amplitude",
                f"the set point would span [{low:.6g}, {high:.6g}] m, outside the travel "
                f"[{limits.travel[0]:.6g}, {limits.travel[1]:.6g}] m",
            )
        return
    rate = (
        float(np.max(np.abs(np.diff(signal.values)))) * signal.sample_rate if signal.values.size > 1 else 0.0
    )
    for j, name in enumerate(limits.inputs):
        swing = peak * abs(limits.direction[j])
        low, high = limits.operating_outputs[j] - swing, limits.operating_outputs[j] + swing
        unit = limits.input_units[j]
        if low < limits.output_low[j] or high > limits.output_high[j]:
            raise _fail(
                "amplitude",
                f"input {name} would span [{low:.6g}, {high:.6g}] {unit} about its operating value "
                f"{limits.operating_outputs[j]:.6g} {unit}, outside its clamp "
                f"[{limits.output_low[j]:.6g}, {limits.output_high[j]:.6g}] {unit}",
            )
        if rate * abs(limits.direction[j]) > limits.slew[j]:
            raise _fail(
                "amplitude",
                f"input {name} would change at {rate * abs(limits.direction[j]):.6g} {unit}/s, above its "
                f"slew limit {limits.slew[j]:.6g} {unit}/s",
            )
