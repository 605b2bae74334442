"""Predicted envelope ``e_max(t)`` of the model-reference tracking error ``e = y_m - y`` (3.46) after a step.

The thesis bounds the error in closed form only for MRC (3.42) on the friction oscillator (3.44): Theorem
3.3's (3.70), proved for the gains (3.63). For MRZV (3.75), MRZVB (4.50)-(4.53) and the piezo's MRZV
(5.12) it gives none. So for every controller with a reference model the envelope is predicted from the
sampled linear closed loop (:func:`simulation.analysis.closed_loop`: Coulomb friction ignored, ZOH at the
rig's rate): ``e[k] = y_m[k] - y[k]`` for the shaped step, and ``e_max[k] = max_{j >= k} |e[j]|``, the
smallest non-increasing bound on that prediction. Where Theorem 3.3 applies, (3.70) is added to it: the
theorem covers the friction, the linear loop the sampling that the theorem ignores. Neither covers sensor
noise, which is in every measured error: :func:`check_envelope` says whether (and by how much, and first
when) a measured error left the envelope by more than the noise can explain (:func:`measurement_noise`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from simulation.analysis import closed_loop, stability
from simulation.analytic import error_bound, kmp_for_n
from simulation.compiled import discretize
from simulation.controllers.base import ControllerDesign
from simulation.controllers.generic import MrcParams
from simulation.plants.base import FloatArray, PlantModel
from simulation.plants.friction_oscillator import FrictionOscillatorParams
from simulation.shapers import digitize

GAIN_TOLERANCE = 1e-3  # relative: a k_mp this close to a (3.63) gain counts as one (typed to 4 digits)
TOLERANCE = 1e-4
"""How far a measured error may pass the envelope before it counts, relative to the step: a simulated
plant's RK4 sub-steps and the prediction's exact zero-order hold differ by about 5e-6 of the step."""
NOISE_SIGMAS = 6.0
"""How many rms of measurement noise a measured error may pass the envelope by: over 10^4 samples of
Gaussian noise, with its rms estimated from 200 samples (about 12 % low at worst), the chance that one
sample of noise alone passes it is about 10^-3."""
MIN_NOISE_SAMPLES = 16
_BLOCK = 256  # samples per block of the step-response recursion


def theorem_bound(plant: PlantModel, design: ControllerDesign, step: float) -> float | None:
    """(3.70) in m when Theorem 3.3 covers the loop, else None.

    Its assumptions: MRC (3.42) without shaper on the friction oscillator; the plant's linear part equal to
    the reference model, (3.44) (same omega and zeta, F_v = 0); k_mp a (3.63) gain (within
    ``GAIN_TOLERANCE``) above ``(F_c^2 / (omega^4 r^2) - 1)(1 - zeta^2)``; ``step`` is r (m).
    """
    nominal, params = plant.params, design.params
    if not (isinstance(nominal, FrictionOscillatorParams) and isinstance(params, MrcParams)):
        return None
    omega, zeta = params.mode(plant)
    if design.name != "mrc" or nominal.viscous != 0 or (omega, zeta) != (nominal.omega_n, nominal.zeta):
        return None
    k, coulomb = params.k_mp, nominal.coulomb
    n = round(math.sqrt(max(k / (1 - zeta**2) + 1, 0.0) / 4))
    on_gain = n >= 1 and abs(kmp_for_n(n, zeta) - k) <= GAIN_TOLERANCE * abs(k)
    if not on_gain or step == 0 or k <= (coulomb**2 / (omega**4 * step**2) - 1) * (1 - zeta**2):
        return None
    return error_bound(coulomb, omega, zeta, k)


def _step_states(a: FloatArray, b: FloatArray, n: int) -> FloatArray:
    """States (n x states) of ``x[k+1] = A x[k] + b`` from ``x[0] = 0``: the sampled unit-step response.

    Block by block: ``x[k + B] = A^B x[k] + x[B]``, one matrix product per ``_BLOCK`` samples.
    """
    x = np.zeros((_BLOCK + 1, a.shape[0]))
    for k in range(_BLOCK):
        x[k + 1] = a @ x[k] + b
    jump, offset = np.linalg.matrix_power(a, _BLOCK).T, x[_BLOCK]
    blocks = [x[:_BLOCK]]
    while len(blocks) * _BLOCK < n:
        blocks.append(blocks[-1] @ jump + offset)
    return np.concatenate(blocks)[:n]


def linear_error(
    plant: PlantModel, design: ControllerDesign, sample_rate: float, n: int
) -> FloatArray | None:
    """Predicted ``e[k] = y_m[k] - y[k]`` (m per m of step) ``k = 0 .. n-1`` samples after a shaped unit step.

    From the sampled linear closed loop at ``sample_rate`` (Hz), at rest before the step; None without a
    reference model or when the sampled loop is unstable.
    """
    if design.reference is None or n < 1:
        return None
    loop = closed_loop(plant, design, sample_rate)
    if not stability(loop)["sampled_stable"]:
        return None
    a_m, b_m = discretize(design.reference, 1.0 / sample_rate)
    unit = _step_states(a_m, b_m, n) @ design.reference.c - _step_states(loop.a_d, loop.b_d, n) @ loop.c_d
    e = np.zeros(n)
    for delay, amplitude in zip(*digitize(design.shaper, sample_rate), strict=True):
        e[delay:] += amplitude * unit[: max(n - delay, 0)]
    return e


def unit_envelope(
    plant: PlantModel, design: ControllerDesign, sample_rate: float, n: int
) -> FloatArray | None:
    """``max_{k <= j < n} |e[j]|`` of :func:`linear_error` for ``k = 0 .. n-1``: the linear loop's envelope
    per m of step (without (3.70), which is not proportional to the step); None like :func:`linear_error`.

    The costly part of :func:`error_envelope` (about 1.3 ms for 2000 samples): compute it once per design.
    """
    unit = linear_error(plant, design, sample_rate, max(n, 1))
    return None if unit is None else np.maximum.accumulate(np.abs(unit)[::-1])[::-1]


def error_envelope(
    plant: PlantModel,
    design: ControllerDesign,
    sample_rate: float,
    step: float,
    t: FloatArray,
    unit: FloatArray | None = None,
) -> FloatArray | None:
    """Predicted bound ``e_max(t)`` (m) on ``|y_m - y|`` after a step of ``step`` m at ``t = 0``, or None.

    Parameters
    ----------
    plant, design : PlantModel, ControllerDesign
        The loop, run at ``sample_rate`` (Hz) with zero-order hold.
    step : float
        Set point change, m.
    t : FloatArray
        Sample times relative to the step, s, on the controller's grid (``k / sample_rate``), increasing;
        the envelope is 0 before the step.
    unit : FloatArray, optional
        :func:`unit_envelope` of this loop for ``rint(t[-1] * sample_rate) + 1`` samples, if already
        computed.

    Returns
    -------
    FloatArray or None
        ``e_max`` shaped like ``t``, m; None when the controller has no reference model (or no stable
        linear loop to predict it).
    """
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError("t must be a finite, strictly increasing 1-D array")
    k = np.rint(t * sample_rate).astype(np.int64)
    n = max(int(k[-1]) + 1 if k.size else 0, 1)
    if unit is None or unit.shape != (n,):
        unit = unit_envelope(plant, design, sample_rate, n)
    if unit is None:
        return None
    predicted = abs(step) * unit + (theorem_bound(plant, design, step) or 0.0)
    return np.where(k >= 0, predicted[np.clip(k, 0, None)], 0.0)


@dataclass(frozen=True)
class EnvelopeCheck:
    """How a measured model error ``e = y_m - y`` compares with its predicted envelope ``e_max``.

    Attributes
    ----------
    exceeded : bool
        Whether ``|e| > e_max + tolerance`` at some sample: a model error the noise cannot explain.
    excess : float
        Largest ``|e| - e_max``, m (negative: the smallest margin left).
    first_exceeded : float or None
        First time ``|e| > e_max + tolerance``, s (on the caller's time axis); None if never.
    bound_max, error_max : float
        Largest ``e_max`` and largest ``|e|``, m.
    tolerance : float
        How far ``|e|`` may pass ``e_max`` before it counts, m: ``TOLERANCE * |step| + NOISE_SIGMAS * noise``.
    noise : float
        The measurement noise the tolerance allows for, m rms (0: none measured).
    """

    exceeded: bool
    excess: float
    first_exceeded: float | None
    bound_max: float
    error_max: float
    tolerance: float
    noise: float

    def as_dict(self) -> dict[str, float | bool | None]:
        """Field names mapped to values, for JSON."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def measurement_noise(at_rest: FloatArray) -> float:
    """Rms noise of a position sensor, m, from readings ``at_rest`` (m) of a stage at rest: their spread
    about a straight line (so that a slow drift is not counted), 0 with fewer than ``MIN_NOISE_SAMPLES``.
    Motion in them only makes the estimate larger, never smaller."""
    y = np.asarray(at_rest, dtype=np.float64)
    y = y[np.isfinite(y)]
    if y.size < MIN_NOISE_SAMPLES:
        return 0.0
    k = np.arange(y.size, dtype=np.float64)
    slope, offset = np.polyfit(k, y, 1)
    return float(np.std(y - (slope * k + offset), ddof=2))


def check_envelope(
    t: FloatArray, error: FloatArray, bound: FloatArray, step: float, noise: float = 0.0
) -> EnvelopeCheck:
    """Compare a measured model error ``error`` (m, at times ``t``, s) with its predicted envelope ``bound``
    (m, :func:`error_envelope`) after a step of ``step`` m, measured through a sensor of rms noise ``noise``
    (m, :func:`measurement_noise`), with a tolerance of ``TOLERANCE * |step| + NOISE_SIGMAS * noise``."""
    over = np.abs(error) - bound
    tolerance = TOLERANCE * abs(step) + NOISE_SIGMAS * noise
    beyond = np.flatnonzero(over > tolerance)
    return EnvelopeCheck(
        exceeded=bool(beyond.size),
        excess=float(over.max()),
        first_exceeded=float(t[beyond[0]]) if beyond.size else None,
        bound_max=float(bound.max()),
        error_max=float(np.abs(error).max()),
        tolerance=tolerance,
        noise=noise,
    )
