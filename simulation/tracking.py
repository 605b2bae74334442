"""Two-axis tracking metrics of a run (docs/trajectories.md): per axis the settling time into a band and
the final error, the RMS and peak tracking error per axis and as a vector over the scan's active part,
and the fine stage's share of the travel. Positions in m, times in s."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from pydantic import BaseModel, ConfigDict, Field

from simulation.metrics import last_band_entry
from simulation.params import quantity
from simulation.plants.base import FloatArray


class AxisTracking(BaseModel):
    """One axis's tracking of its set points."""

    model_config = ConfigDict(extra="forbid")

    settling_time: float | None = quantity(
        ...,
        "s",
        "From the record's start until the axis stays within the band of its last set point (None: never)",
    )
    final_error: float = quantity(..., "m", "Last set point minus last position")
    rms_error: float = quantity(..., "m", "RMS of set point minus position over the active part")
    peak_error: float = quantity(..., "m", "Largest |set point - position| over the active part")
    fine_share: float | None = quantity(
        ..., "1", "Fine stage's displacement range over the target's (None: no fine trace or no travel)"
    )


class TrackingMetrics(BaseModel):
    """A two-axis run's tracking: each axis, and the error as a vector (its Euclidean length)."""

    model_config = ConfigDict(extra="forbid")

    x: AxisTracking = Field(description="The x axis")
    y: AxisTracking = Field(description="The y axis")
    rms_error: float = quantity(..., "m", "RMS of the error vector's length over the active part")
    peak_error: float = quantity(..., "m", "Largest length of the error vector over the active part")
    band: float = quantity(..., "m", "Half-width of the settling band")
    active_samples: int = quantity(..., "1", "Samples of the active part the errors are taken over")


def _pairs(name: str, values: ArrayLike, samples: int | None = None) -> FloatArray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 2 or array.shape[0] < 2 or not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: must be a finite samples x 2 array (x, y) of at least 2 samples")
    if samples is not None and array.shape[0] != samples:
        raise ValueError(f"{name}: must have {samples} samples, as t")
    return array


def tracking_metrics(
    t: ArrayLike,
    setpoints: ArrayLike,
    positions: ArrayLike,
    *,
    band: float,
    active: ArrayLike | None = None,
    fine: ArrayLike | None = None,
) -> TrackingMetrics:
    """The tracking of ``positions`` (samples x 2, m; the target's) against ``setpoints`` (samples x 2, m)
    at times ``t`` (s, increasing): settling into ``+-band`` (m, > 0) of each axis's last set point, the
    errors over the samples where ``active`` (a mask, e.g. ``Trajectory.active``; None: every sample) is
    true, and the range of ``fine`` (samples x 2, m: the fine stage's displacement) over the target's."""
    times = np.asarray(t, dtype=np.float64)
    if times.ndim != 1 or times.size < 2 or not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
        raise ValueError("t: must be a finite, increasing 1-D array of at least 2 samples")
    r = _pairs("setpoints", setpoints, times.size)
    y = _pairs("positions", positions, times.size)
    f = None if fine is None else _pairs("fine", fine, times.size)
    if not (np.isfinite(band) and band > 0.0):
        raise ValueError("band: must be a finite half-width > 0 m")
    mask = np.ones(times.size, dtype=bool) if active is None else np.asarray(active, dtype=bool)
    if mask.shape != times.shape:
        raise ValueError("active: must be one flag per sample")
    if not np.any(mask):
        raise ValueError("active: no sample is active")
    error = r - y
    part = error[mask]
    axes = []
    for k in range(2):
        travel = float(np.ptp(y[:, k]))
        share = None if f is None or travel == 0.0 else float(np.ptp(f[:, k])) / travel
        axes.append(
            AxisTracking(
                settling_time=last_band_entry(times - times[0], y[:, k] - r[-1, k], band),
                final_error=float(error[-1, k]),
                rms_error=float(np.sqrt(np.mean(part[:, k] ** 2))),
                peak_error=float(np.max(np.abs(part[:, k]))),
                fine_share=share,
            )
        )
    length = np.hypot(part[:, 0], part[:, 1])
    return TrackingMetrics(
        x=axes[0],
        y=axes[1],
        rms_error=float(np.sqrt(np.mean(length**2))),
        peak_error=float(np.max(length)),
        band=float(band),
        active_samples=int(np.count_nonzero(mask)),
    )
