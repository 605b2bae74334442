"""Step-response performance metrics as used in the thesis's experiments (Chapters 5 and 7).

Positions are in m and times in s. :func:`step_metrics` measures one recorded step; :func:`summarize` reduces
repeated runs to the mean and the population standard deviation (7.4), as in Tables 7.2-7.7.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field

FloatArray = NDArray[np.float64]


def _vector(name: str, values: ArrayLike) -> FloatArray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 1 or array.size == 0 or not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be a non-empty, finite 1-D array")
    return array


def _trace(t: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
    t_arr, y_arr = _vector("t", t), _vector("y", y)
    if y_arr.shape != t_arr.shape:
        raise ValueError(f"y must have the shape of t {t_arr.shape}, got {y_arr.shape}")
    if np.any(np.diff(t_arr) <= 0.0):
        raise ValueError("t must be strictly increasing")
    return t_arr, y_arr


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one step response.

    Attributes
    ----------
    overshoot_percent : float
        Largest excursion beyond the final value in the step's direction before the final-value window,
        % of ``|setpoint - initial|``, >= 0 (0 for a monotone step, wherever it settles).
    settling_time : float or None
        Time after ``t_step`` when the trace last leaves the band ``+-band |step|`` around the final value,
        s; None if it is outside the band at the end of the record.
    steady_state_error : float
        ``setpoint - final_value``, m (positive when a positive step stops short).
    rmse : float
        Root mean square error (5.7) against the set point over the evaluation window, m.
    peak_time : float or None
        Time after ``t_step`` of that excursion's peak, s; None without overshoot.
    final_value : float
        Mean of the last ``final_window`` fraction of the evaluated record, m.
    rise_time : float or None
        Time from 10 % to 90 % of the step, s; None if 90 % is never reached.
    """

    overshoot_percent: float
    settling_time: float | None
    steady_state_error: float
    rmse: float
    peak_time: float | None
    final_value: float
    rise_time: float | None

    def as_dict(self) -> dict[str, float | None]:
        """Field names mapped to values, for tables and JSON."""
        return {field.name: getattr(self, field.name) for field in fields(self)}


class Metrics(BaseModel):
    """:class:`StepMetrics` as JSON (a capture's, a run's, a scenario's): null where not defined or not
    finite; ``peak_time``, ``final_value`` and ``rise_time`` are left out (or null) where no step was
    measured."""

    model_config = ConfigDict(extra="forbid")

    overshoot_percent: float | None = Field(
        description="Peak beyond the final value in the step's direction, % of the step",
        json_schema_extra={"unit": "%"},
    )
    settling_time: float | None = Field(
        description="Time after the step until it stays in the band, s (None: not settled within the record)",
        json_schema_extra={"unit": "s"},
    )
    steady_state_error: float | None = Field(
        description="Set point minus final value, m", json_schema_extra={"unit": "m"}
    )
    rmse: float | None = Field(
        description="RMS error against the set point over the record after the step, m",
        json_schema_extra={"unit": "m"},
    )
    peak_time: float | None = Field(
        None,
        description="Time of the peak after the step, s (None: no overshoot)",
        json_schema_extra={"unit": "s"},
    )
    final_value: float | None = Field(
        None, description="Mean of the last 10 % of the record, m", json_schema_extra={"unit": "m"}
    )
    rise_time: float | None = Field(
        None, description="10 % to 90 % rise time, s", json_schema_extra={"unit": "s"}
    )


def _first_crossing(t: FloatArray, progress: FloatArray, level: float) -> float | None:
    """Linearly interpolated first time ``progress`` reaches ``level``, or None."""
    above = np.flatnonzero(progress >= level)
    if above.size == 0:
        return None
    i = int(above[0])
    if i == 0:
        return float(t[0])
    fraction = (level - progress[i - 1]) / (progress[i] - progress[i - 1])
    return float(t[i - 1] + fraction * (t[i] - t[i - 1]))


def last_band_entry(t: FloatArray, deviation: FloatArray, tolerance: float) -> float | None:
    """Interpolated time the deviation from the final value last enters ``+-tolerance``, or None."""
    outside = np.flatnonzero(np.abs(deviation) > tolerance)
    if outside.size == 0:
        return float(t[0])
    i = int(outside[-1])
    if i == t.size - 1:
        return None
    edge = math.copysign(tolerance, deviation[i])
    fraction = (deviation[i] - edge) / (deviation[i] - deviation[i + 1])
    return float(t[i] + fraction * (t[i + 1] - t[i]))


def step_metrics(
    t: ArrayLike,
    y: ArrayLike,
    setpoint: float,
    initial: float | None = None,
    *,
    band: float = 0.02,
    t_step: float = 0.0,
    final_window: float = 0.1,
    rmse_window: float | None = None,
) -> StepMetrics:
    """Measure a step response; correct for steps away from zero and for negative steps.

    Only samples with ``t >= t_step`` are evaluated. The final value is the mean of the trailing
    ``final_window``; the overshoot is the peak beyond it before that window, so that where the step
    settles is ``steady_state_error`` alone and never counts as overshoot. Settling is judged on the raw
    trace: measurement noise larger than the band keeps it leaving the band to the end of the record, so
    ``settling_time`` is None (or, if the last sample happens to fall inside, close to the record length).

    Parameters
    ----------
    t, y : array_like, shape (n,)
        Strictly increasing sample times (s) and positions (m).
    setpoint : float
        Commanded final position, m.
    initial : float, optional
        Position before the step, m; defaults to ``y`` interpolated at ``t_step``.
    band : float
        Settling band half-width as a fraction of ``|setpoint - initial|``, > 0.
    t_step : float
        Time the step is commanded, s, within the record.
    final_window : float
        Trailing fraction of the evaluated duration averaged for the final value, in (0, 1].
    rmse_window : float, optional
        Duration after ``t_step`` over which the RMSE is taken, s, > 0; None uses the whole evaluated record.

    Returns
    -------
    StepMetrics
    """
    t_arr, y_arr = _trace(t, y)
    if not (math.isfinite(t_step) and t_arr[0] <= t_step < t_arr[-1]):
        raise ValueError(f"t_step must lie in [t[0], t[-1]), got {t_step!r}")
    if not (math.isfinite(band) and band > 0.0):
        raise ValueError(f"band must be finite and > 0, got {band!r}")
    if not (0.0 < final_window <= 1.0):
        raise ValueError(f"final_window must lie in (0, 1], got {final_window!r}")
    if rmse_window is not None and not (math.isfinite(rmse_window) and rmse_window > 0.0):
        raise ValueError(f"rmse_window must be finite and > 0, got {rmse_window!r}")
    if initial is not None and not math.isfinite(initial):
        raise ValueError(f"initial must be finite, got {initial!r}")
    start = float(np.interp(t_step, t_arr, y_arr)) if initial is None else initial
    step = setpoint - start
    if not (math.isfinite(setpoint) and step != 0.0):
        raise ValueError(f"setpoint must differ from initial ({start!r}), got {setpoint!r}")
    evaluated = t_arr >= t_step
    times, trace = t_arr[evaluated] - t_step, y_arr[evaluated]
    direction, size = math.copysign(1.0, step), abs(step)

    settled = times >= (1.0 - final_window) * times[-1]
    final_value = float(np.mean(trace[settled]))
    before = ~settled if np.any(~settled) else settled
    beyond = direction * (trace[before] - final_value)
    peak = int(np.argmax(beyond))
    overshoot = max(float(beyond[peak]), 0.0) / size * 100.0
    progress = direction * (trace - start) / size
    t10, t90 = _first_crossing(times, progress, 0.1), _first_crossing(times, progress, 0.9)
    in_window = times <= (times[-1] if rmse_window is None else rmse_window)
    return StepMetrics(
        overshoot_percent=overshoot,
        settling_time=last_band_entry(times, trace - final_value, band * size),
        steady_state_error=setpoint - final_value,
        rmse=rmse(trace[in_window], setpoint),
        peak_time=float(times[before][peak]) if overshoot > 0.0 else None,
        final_value=final_value,
        rise_time=None if t10 is None or t90 is None else t90 - t10,
    )


def rmse(y: ArrayLike, r: float | ArrayLike) -> float:
    """Root mean square error (5.7) ``sqrt(mean((y_i - r)^2))``.

    Parameters
    ----------
    y : array_like, shape (n,)
        Sampled positions, m.
    r : float or array_like, shape (n,)
        Reference: a constant set point or one value per sample, m.

    Returns
    -------
    float
        RMSE, m.
    """
    y_arr = _vector("y", y)
    r_arr = np.asarray(r, dtype=np.float64)
    if r_arr.shape not in ((), y_arr.shape) or not np.all(np.isfinite(r_arr)):
        raise ValueError(f"r must be a finite scalar or have the shape of y {y_arr.shape}")
    return float(np.sqrt(np.mean((y_arr - r_arr) ** 2)))


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and population standard deviation (7.4) (divides by N, as the thesis does).

    Parameters
    ----------
    values : sequence of float, length N >= 1
        Repeated measurements, any unit.

    Returns
    -------
    (float, float)
        Mean and standard deviation, in the unit of ``values``.
    """
    array = _vector("values", values)
    return float(np.mean(array)), float(np.std(array))


def l2_norm(e: ArrayLike, dt: float) -> float:
    """l2 norm ``sqrt(sum(e^2) dt)`` of a uniformly sampled error signal (Figure 3.17's ``|e_y|_2``).

    Parameters
    ----------
    e : array_like, shape (n,)
        Error samples, m.
    dt : float
        Sample period, s, > 0.

    Returns
    -------
    float
        Norm, m s^0.5.
    """
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be finite and > 0, got {dt!r}")
    e_arr = _vector("e", e)
    return float(np.sqrt(np.sum(e_arr**2) * dt))


def residual_vibration(t: ArrayLike, y: ArrayLike, final: float, after: float) -> float:
    """Residual vibration amplitude: half the peak-to-peak of ``y - final`` for ``t >= after``, m.

    The measured counterpart of the residual vibration (3.12) of an input-shaped response.

    Parameters
    ----------
    t, y : array_like, shape (n,)
        Strictly increasing sample times (s) and positions (m).
    final : float
        Final value the vibration is taken about, m.
    after : float
        Start of the residual window, s; at least one sample must follow it.

    Returns
    -------
    float
        Amplitude, m.
    """
    t_arr, y_arr = _trace(t, y)
    if not math.isfinite(final):
        raise ValueError(f"final must be finite, got {final!r}")
    window = y_arr[t_arr >= after] - final
    if window.size == 0:
        raise ValueError(f"after must not exceed the last sample time {t_arr[-1]!r}, got {after!r}")
    return float(np.ptp(window)) / 2.0


@dataclass(frozen=True)
class SummaryRow:
    """Mean and population standard deviation (7.4) of repeated runs, one row of Tables 7.2-7.7.

    Units follow :class:`StepMetrics` (%, s, m). The settling entries are None if any run never settled.
    """

    name: str
    n: int
    overshoot_mean: float
    overshoot_std: float
    settling_time_mean: float | None
    settling_time_std: float | None
    steady_state_error_mean: float
    steady_state_error_std: float
    rmse_mean: float
    rmse_std: float


def summarize(name: str, runs: Sequence[StepMetrics]) -> SummaryRow:
    """Summarize repeats of one experiment like Tables 7.2-7.7.

    Parameters
    ----------
    name : str
        Row label, e.g. the control method.
    runs : sequence of StepMetrics, length >= 1
        Metrics of the repeated runs.

    Returns
    -------
    SummaryRow
    """
    if not runs:
        raise ValueError("runs must contain at least one StepMetrics")
    settling = [run.settling_time for run in runs]
    settled = [value for value in settling if value is not None]
    settling_mean, settling_std = mean_std(settled) if len(settled) == len(settling) else (None, None)
    overshoot_mean, overshoot_std = mean_std([run.overshoot_percent for run in runs])
    error_mean, error_std = mean_std([run.steady_state_error for run in runs])
    rmse_mean, rmse_std = mean_std([run.rmse for run in runs])
    return SummaryRow(
        name=name,
        n=len(runs),
        overshoot_mean=overshoot_mean,
        overshoot_std=overshoot_std,
        settling_time_mean=settling_mean,
        settling_time_std=settling_std,
        steady_state_error_mean=error_mean,
        steady_state_error_std=error_std,
        rmse_mean=rmse_mean,
        rmse_std=rmse_std,
    )
