"""Stability margins from a measured loop gain ``L`` (negative feedback: the loop is ``1 + L``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from simulation.identify.sampled import ComplexArray
from simulation.plants.base import FloatArray


@dataclass(frozen=True)
class Margins:
    """Gain margin (dB) at the lowest-margin phase crossover, phase margin (deg) at the lowest-margin
    gain crossover and that crossover's frequency (Hz), modulus margin ``min |1 + L|`` (1); None
    where the measured band holds no such crossing."""

    gain_margin_db: float | None
    phase_margin_deg: float | None
    crossover_hz: float | None
    modulus_margin: float | None


def _crossings(values: FloatArray) -> NDArray[np.intp]:
    """Indices ``i`` where ``values`` changes sign between ``i`` and ``i + 1``."""
    return np.flatnonzero(np.signbit(values[:-1]) != np.signbit(values[1:]))


def _between(wa: float, wb: float) -> float:
    """Linear interpolation weight in [0, 1] of the zero between ``wa`` and ``wb``."""
    return float(wa / (wa - wb)) if wa != wb else 0.0


def margins(frequencies: FloatArray, loop_gain: ComplexArray) -> Margins:
    """The margins of ``loop_gain`` measured at ``frequencies`` (Hz, increasing), interpolating
    linearly (in log frequency) between the two measured points around each crossing."""
    f = np.asarray(frequencies, dtype=float)
    L = np.asarray(loop_gain, dtype=complex)
    ok = np.isfinite(L)
    f, L = f[ok], L[ok]
    if f.size < 2:
        return Margins(None, None, None, None)
    logf = np.log(f)
    gm = pm = fc = None
    # phase crossover: Im L = 0 with Re L < 0
    for i in _crossings(L.imag):
        w = _between(L[i].imag, L[i + 1].imag)
        at = L[i] + w * (L[i + 1] - L[i])
        if at.real < 0:
            g = -20 * np.log10(abs(at.real))
            gm = g if gm is None or g < gm else gm
    # gain crossover: |L| = 1
    level = np.log(np.abs(L))
    for i in _crossings(level):
        w = _between(level[i], level[i + 1])
        at = L[i] + w * (L[i + 1] - L[i])
        p = float(np.degrees(np.angle(-at)))
        if pm is None or p < pm:
            pm, fc = p, float(np.exp(logf[i] + w * (logf[i + 1] - logf[i])))
    return Margins(None if gm is None else float(gm), pm, fc, float(np.min(np.abs(1.0 + L))))
