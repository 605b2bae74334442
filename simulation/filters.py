"""Filter stages in series with a controller's output: notch, second-order low-pass and lead-lag.

Each stage is an analog prototype ``H(s) = (n2 s^2 + n1 s + n0) / (d2 s^2 + d1 s + d0)`` with unit DC
gain, discretised at the loop's period ``T`` as one biquad by the bilinear (Tustin) transform prewarped
at the stage's frequency ``w0`` (rad/s): ``s = K (z - 1) / (z + 1)``, ``K = w0 / tan(w0 T / 2)``, so the
biquad's response at ``w0`` equals the prototype's there and at DC exactly (``z = 1`` is ``s = 0``):

- notch: ``(s^2 + 2 zeta_z w0 s + w0^2) / (s^2 + 2 zeta_p w0 s + w0^2)``, ``zeta_p`` its ``damping`` (the
  width: the -3 dB band of a deep notch is about ``2 zeta_p f0``) and ``zeta_z = zeta_p 10^(-depth/20)``,
  so that ``|H(j w0)|`` is ``-depth`` dB;
- low-pass: ``w0^2 / (s^2 + 2 zeta w0 s + w0^2)``;
- lead-lag: ``(s / w_z + 1) / (s / w_p + 1)``, prewarped at ``sqrt(w_z w_p)`` (where its phase peaks);
  first order, so its biquad has ``b2 = a2 = 0``.

The biquad ``(b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)`` of a second-order prototype has
``b0 = (n2 K^2 + n1 K + n0) / a0``, ``b1 = 2 (n0 - n2 K^2) / a0``, ``b2 = (n2 K^2 - n1 K + n0) / a0``,
``a1 = 2 (d0 - d2 K^2) / a0``, ``a2 = (d2 K^2 - d1 K + d0) / a0`` with ``a0 = d2 K^2 + d1 K + d0``; of a
first-order one ``b0 = (n1 K + n0) / a0``, ``b1 = (n0 - n1 K) / a0``, ``a1 = (d0 - d1 K) / a0`` with
``a0 = d1 K + d0``. The kernel runs the cascade in direct form II transposed
(:func:`simulation.kernel.controller_step`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np
from pydantic import ValidationError, model_validator
from pydantic_core import InitErrorDetails, PydanticCustomError

from simulation.params import Params, quantity
from simulation.plants.base import FloatArray

MAX_STAGES = 4
_FIELDS = {
    "notch": ("frequency", "depth", "damping"),
    "low_pass": ("frequency", "damping"),
    "lead_lag": ("zero", "pole"),
}
_DEFAULTS = {("notch", "depth"): 20.0, ("notch", "damping"): 0.1, ("low_pass", "damping"): 1 / math.sqrt(2)}


def _field_error(field: str, message: str) -> ValidationError:
    error = PydanticCustomError("filter_stage", message)
    details = [InitErrorDetails(type=error, loc=(field,), input=None)]
    return ValidationError.from_exception_data("FilterStage", details)


class FilterStage(Params):
    """One filter stage; the fields a kind does not use must be left out."""

    kind: Literal["notch", "low_pass", "lead_lag"] = quantity(
        ..., "", "Stage: notch, second-order low-pass or lead-lag, each with unit DC gain"
    )
    frequency: float | None = quantity(
        None, "Hz", "Notch centre or low-pass corner frequency (below the loop's Nyquist frequency)", gt=0.0
    )
    depth: float | None = quantity(None, "dB", "Notch attenuation at its frequency (default 20 dB)", gt=0.0)
    damping: float | None = quantity(
        None,
        "1",
        "Pole damping ratio: the notch's width (default 0.1) or the low-pass's damping (default 0.707)",
        gt=0.0,
        le=10.0,
    )
    zero: float | None = quantity(None, "Hz", "Lead-lag zero frequency", gt=0.0)
    pole: float | None = quantity(None, "Hz", "Lead-lag pole frequency (above the zero: lead)", gt=0.0)

    @model_validator(mode="after")
    def _fields_of_kind(self) -> FilterStage:
        used = _FIELDS[self.kind]
        for name in ("frequency", "depth", "damping", "zero", "pole"):
            given = getattr(self, name) is not None
            if given and name not in used:
                raise _field_error(
                    name, f"not a parameter of a {self.kind} stage (it takes {', '.join(used)})"
                )
            if not given and name in used and (self.kind, name) not in _DEFAULTS:
                raise _field_error(name, f"a {self.kind} stage needs its {name}")
        return self

    def value(self, name: str) -> float:
        """Field ``name`` with the kind's default filled in."""
        given = getattr(self, name)
        return float(_DEFAULTS[(self.kind, name)] if given is None else given)

    def frequencies(self) -> list[tuple[str, float]]:
        """The stage's frequencies (Hz), each with the field that sets it."""
        return [(n, self.value(n)) for n in ("frequency", "zero", "pole") if n in _FIELDS[self.kind]]

    def prototype(self) -> tuple[FloatArray, FloatArray, float]:
        """The analog prototype: numerator and denominator ``[s^2, s, 1]`` coefficients and the prewarping
        frequency (rad/s)."""
        if self.kind == "lead_lag":
            wz, wp = 2 * math.pi * self.value("zero"), 2 * math.pi * self.value("pole")
            return np.array([0.0, 1 / wz, 1.0]), np.array([0.0, 1 / wp, 1.0]), math.sqrt(wz * wp)
        w0 = 2 * math.pi * self.value("frequency")
        zeta_p = self.value("damping")
        den = np.array([1.0, 2 * zeta_p * w0, w0 * w0])
        if self.kind == "low_pass":
            return np.array([0.0, 0.0, w0 * w0]), den, w0
        zeta_z = zeta_p * 10 ** (-self.value("depth") / 20)
        return np.array([1.0, 2 * zeta_z * w0, w0 * w0]), den, w0

    def biquad(self, sample_rate: float) -> FloatArray:
        """``[b0, b1, b2, a1, a2]`` at ``sample_rate`` Hz (see the module's formulas)."""
        (n2, n1, n0), (d2, d1, d0), w0 = self.prototype()
        k = w0 / math.tan(w0 / (2 * sample_rate))
        if d2 == 0.0:
            a0 = d1 * k + d0
            first: FloatArray = np.array([n1 * k + n0, n0 - n1 * k, 0.0, d0 - d1 * k, 0.0]) / a0
            return first
        k2 = k * k
        a0 = d2 * k2 + d1 * k + d0
        b = [n2 * k2 + n1 * k + n0, 2 * (n0 - n2 * k2), n2 * k2 - n1 * k + n0]
        second: FloatArray = np.array([*b, 2 * (d0 - d2 * k2), d2 * k2 - d1 * k + d0]) / a0
        return second


class FilterFields(Params):
    """Filter stages in series with the controller's output, before the output clamp."""

    filters: list[FilterStage] = quantity(
        [],
        "",
        "Filter stages in series with the controller's output (notch, low-pass, lead-lag; biquads at the "
        "loop rate), at most 4",
        max_length=MAX_STAGES,
    )


def check_rate(stages: Sequence[FilterStage], sample_rate: float) -> None:
    """Refuse a stage frequency at or above the Nyquist frequency of ``sample_rate`` (Hz): ValueError
    naming ``filters.<i>.<field>``."""
    nyquist = 0.5 * sample_rate
    for i, stage in enumerate(stages):
        for name, f in stage.frequencies():
            if f >= nyquist:
                raise ValueError(
                    f"filters.{i}.{name}: {f:g} Hz is not below the Nyquist frequency {nyquist:g} Hz of the "
                    f"loop rate {sample_rate:g} Hz"
                )


def sos(stages: Sequence[FilterStage], sample_rate: float) -> FloatArray:
    """The cascade as second-order sections (stages x 6, ``[b0, b1, b2, 1, a1, a2]``: scipy's layout)."""
    check_rate(stages, sample_rate)
    out = np.zeros((len(stages), 6))
    for i, stage in enumerate(stages):
        b0, b1, b2, a1, a2 = stage.biquad(sample_rate)
        out[i] = [b0, b1, b2, 1.0, a1, a2]
    return out


def analog_state_space(stages: Sequence[FilterStage]) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """The cascade of analog prototypes as ``(A, B, C, D)``: ``x' = A x + B w``, ``f = C x + D w``
    (one state per prototype order; none without stages)."""
    a, b, c, d = np.zeros((0, 0)), np.zeros(0), np.zeros(0), 1.0
    for stage in stages:
        num, den, _ = stage.prototype()
        order = 2 if den[0] != 0.0 else 1
        num, den = num[2 - order :] / den[2 - order], den[2 - order :] / den[2 - order]
        ds = float(num[0])
        rest = num[1:] - ds * den[1:]  # strictly proper part, controllable canonical form
        a_s = np.zeros((order, order))
        a_s[0, :] = -den[1:]
        a_s[1:, :-1] = np.eye(order - 1)
        b_s, c_s = np.eye(order)[0], rest
        n = a.shape[0]
        a_new = np.zeros((n + order, n + order))
        a_new[:n, :n], a_new[n:, n:] = a, a_s
        a_new[n:, :n] = np.outer(b_s, c)
        a, b = a_new, np.concatenate([b, b_s * d])
        c, d = np.concatenate([ds * c, c_s]), ds * d
    return a, b, c, d
