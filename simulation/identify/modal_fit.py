"""A modal model fitted to a measured frequency response.

The model is a delay times a sum of second-order modes,
``H(s) = exp(-s delay) sum_k omega_k^2 (gain_k + rate_k s) / (s^2 + 2 zeta_k omega_k s + omega_k^2)``,
so ``gain_k`` is each mode's share of the DC gain and ``rate_k`` (s) its numerator's zero; a mode with
``zeta >= 1`` is a pair of real poles. Fitted in two stages: vector fitting (Gustavsen and Semlyen's
pole relocation, on the response with each candidate delay removed) gives starting poles and
residues, then nonlinear least squares refines every parameter and the delay together, on the
relative complex error weighted by coherence (or by the measured noise).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.optimize

from simulation.identify.estimate import FrequencyResponse
from simulation.identify.sampled import ComplexArray
from simulation.plants.base import FloatArray

MAX_AUTO_MODES = 4
AUTO_TOLERANCE = 1.5
"""``modes="auto"``: modes are added one at a time while each lowers the weighted error by more than
this factor (up to ``MAX_AUTO_MODES``)."""


@dataclass(frozen=True)
class Mode:
    """One second-order term: natural frequency (rad/s), damping ratio, DC gain share (unit of the
    response), numerator zero coefficient ``rate`` (s)."""

    omega_n: float
    zeta: float
    gain: float
    rate: float


@dataclass(frozen=True)
class ModalModel:
    """A fitted modal model (see the module docstring): its ``modes``, ``delay`` (s) and the
    weighted rms relative error of the fit (1)."""

    modes: tuple[Mode, ...]
    delay: float
    error: float

    @property
    def dc_gain(self) -> float:
        """The static gain: the sum of the modes' gains."""
        return float(sum(m.gain for m in self.modes))

    def response(self, frequencies: FloatArray) -> ComplexArray:
        """The model's frequency response at ``frequencies`` (Hz)."""
        return _response(_vector(self.modes, self.delay), 2j * np.pi * np.asarray(frequencies, dtype=float))

    def transfer_function(self, pade_order: int | None = None) -> Any:
        """The model as a ``control.TransferFunction``: the modes' rational part, times a Padé
        approximant of the delay of ``pade_order`` if given (otherwise the delay is left out)."""
        import control

        total = control.tf([0.0], [1.0])
        for m in self.modes:
            w2 = m.omega_n**2
            total = total + control.tf([w2 * m.rate, w2 * m.gain], [1.0, 2 * m.zeta * m.omega_n, w2])
        if pade_order is not None and self.delay > 0:
            num, den = control.pade(self.delay, pade_order)
            total = total * control.tf(num, den)
        return control.minreal(total, verbose=False) if pade_order is not None else total

    def state_space(self) -> Any:
        """The modes as a ``control.StateSpace`` (block-diagonal, states ``[q_k, dq_k/dt]`` per mode);
        the delay is left out (``transfer_function(pade_order)`` includes it)."""
        import control

        n = 2 * len(self.modes)
        a, b, c = np.zeros((n, n)), np.zeros((n, 1)), np.zeros((1, n))
        for k, m in enumerate(self.modes):
            i = 2 * k
            a[i, i + 1] = 1.0
            a[i + 1, i], a[i + 1, i + 1] = -(m.omega_n**2), -2 * m.zeta * m.omega_n
            b[i + 1, 0] = 1.0
            c[0, i], c[0, i + 1] = m.omega_n**2 * m.gain, m.omega_n**2 * m.rate
        return control.ss(a, b, c, np.zeros((1, 1)))


def _vector(modes: Sequence[Mode], delay: float) -> FloatArray:
    return np.array([*(v for m in modes for v in (np.log(m.omega_n), np.log(m.zeta), m.gain, m.rate)), delay])


def _response(theta: FloatArray, s: ComplexArray) -> ComplexArray:
    out = np.zeros(s.shape, dtype=complex)
    for k in range((theta.size - 1) // 4):
        lw, lz, g, r = theta[4 * k : 4 * k + 4]
        w, z = np.exp(lw), np.exp(lz)
        out += w * w * (g + r * s) / (s * s + 2 * z * w * s + w * w)
    return np.asarray(out * np.exp(-s * theta[-1]))


def weights(measured: FrequencyResponse) -> FloatArray:
    """Residual weights of each frequency: ``|H| / noise`` where the noise is measured, else the
    signal-to-noise amplitude ratio implied by the coherence, ``sqrt(g / (1 - g))`` (capped at 100)."""
    if measured.noise is not None:
        w = np.abs(measured.response) / np.maximum(measured.noise, 1e-300)
    else:
        g = np.clip(measured.coherence, 0.0, 0.9999)
        w = np.sqrt(g / (1.0 - g))
    return np.asarray(np.where(np.isfinite(w), w, 0.0))


def _basis(poles: ComplexArray, s: ComplexArray) -> ComplexArray:
    cols = []
    for p in poles:
        if p.imag > 0:
            cols += [1 / (s - p) + 1 / (s - p.conjugate()), 1j / (s - p) - 1j / (s - p.conjugate())]
        else:
            cols.append(1 / (s - p.real))
    return np.array(cols).T


def _split(poles: ComplexArray) -> ComplexArray:
    """Stable poles, one of each complex pair (positive imaginary part) and the real ones; unstable
    poles are mirrored and none is left closer to the imaginary axis than 1e-6 of its magnitude."""
    magnitude = np.maximum(np.abs(poles), 1e-12)
    p = np.minimum(-np.abs(poles.real), -1e-6 * magnitude) + 1j * poles.imag
    tol = 1e-9 * np.maximum(magnitude, 1.0)
    real = p[np.abs(p.imag) <= tol].real
    upper = p[p.imag > tol]
    return np.concatenate([upper, real.astype(complex)])


def _solve(a: ComplexArray, b: ComplexArray, w: FloatArray) -> FloatArray:
    rows = np.vstack([(a * w[:, None]).real, (a * w[:, None]).imag])
    rhs = np.concatenate([(b * w).real, (b * w).imag])
    scale = np.linalg.norm(rows, axis=0)
    scale[scale == 0] = 1.0
    x = np.linalg.lstsq(rows / scale, rhs, rcond=None)[0]
    return np.asarray(x / scale)


def _vector_fit(
    h: ComplexArray, s: ComplexArray, w: FloatArray, n_modes: int, iterations: int = 20
) -> ComplexArray:
    """Poles of a ``2 n_modes``-pole rational fit of ``h`` by vector fitting."""
    w_abs = np.abs(s.imag)
    beta = np.geomspace(w_abs.min(), w_abs.max(), n_modes + 2)[1:-1]
    poles = -beta / 100 + 1j * beta
    for _ in range(iterations):
        phi = _basis(poles, s)
        n = phi.shape[1]
        x = _solve(np.hstack([phi, -h[:, None] * phi]), h, w)
        ct = x[n:]
        a, b = np.zeros((n, n)), np.zeros(n)
        i = 0
        for p in poles:
            if p.imag > 0:
                a[i : i + 2, i : i + 2] = [[p.real, p.imag], [-p.imag, p.real]]
                b[i] = 2.0
                i += 2
            else:
                a[i, i], b[i] = p.real, 1.0
                i += 1
        poles = _split(np.linalg.eigvals(a - np.outer(b, ct)).astype(np.complex128))
    return poles


def _sections(poles: ComplexArray, h: ComplexArray, s: ComplexArray, w: FloatArray) -> list[Mode]:
    """Residues for fixed ``poles``, grouped into second-order modes (real poles paired by size)."""
    x = _solve(_basis(poles, s), h, w)
    modes, reals, i = [], [], 0
    for p in poles:
        if p.imag > 0:
            r = x[i] + 1j * x[i + 1]
            w2 = abs(p) ** 2
            modes.append(
                Mode(
                    float(np.sqrt(w2)),
                    float(-p.real / abs(p)),
                    float(-2 * (r * p.conjugate()).real / w2),
                    float(2 * r.real / w2),
                )
            )
            i += 2
        else:
            reals.append((p.real, x[i]))
            i += 1
    reals.sort()
    for (p1, r1), (p2, r2) in zip(reals[::2], reals[1::2], strict=True):
        w2 = p1 * p2
        modes.append(
            Mode(
                float(np.sqrt(w2)),
                float(-(p1 + p2) / (2 * np.sqrt(w2))),
                float(-(r1 * p2 + r2 * p1) / w2),
                float((r1 + r2) / w2),
            )
        )
    return modes


def _jacobian(theta: FloatArray, s: ComplexArray) -> ComplexArray:
    """``d H / d theta`` (frequencies x parameters) of ``_response``."""
    e = np.exp(-s * theta[-1])
    jac = np.empty((s.size, theta.size), dtype=complex)
    total = np.zeros(s.shape, dtype=complex)
    for k in range((theta.size - 1) // 4):
        lw, lz, g, r = theta[4 * k : 4 * k + 4]
        w, z = np.exp(lw), np.exp(lz)
        num, den = g + r * s, s * s + 2 * z * w * s + w * w
        term = w * w * num / den
        total += term
        jac[:, 4 * k] = w * (2 * w * num / den - w * w * num * (2 * z * s + 2 * w) / den**2) * e
        jac[:, 4 * k + 1] = -z * w * w * num * 2 * w * s / den**2 * e
        jac[:, 4 * k + 2] = w * w / den * e
        jac[:, 4 * k + 3] = w * w * s / den * e
    jac[:, -1] = -s * total * e
    return jac


def _refine(
    modes: list[Mode], delay: float, h: ComplexArray, s: ComplexArray, w: FloatArray, max_delay: float
) -> ModalModel:
    rel = w / np.abs(h)

    def residual(theta: FloatArray) -> FloatArray:
        e = (_response(theta, s) - h) * rel
        return np.concatenate([e.real, e.imag])

    def jacobian(theta: FloatArray) -> FloatArray:
        j = _jacobian(theta, s) * rel[:, None]
        return np.vstack([j.real, j.imag])

    theta0 = _vector(modes, min(max(delay, 0.0), max_delay))
    lo = np.full(theta0.size, -np.inf)
    hi = np.full(theta0.size, np.inf)
    lo[-1], hi[-1] = 0.0, max_delay
    theta = scipy.optimize.least_squares(
        residual, theta0, jac=jacobian, bounds=(lo, hi), x_scale="jac", tr_solver="lsmr", max_nfev=200
    ).x
    fitted = tuple(
        sorted(
            (
                Mode(
                    float(np.exp(theta[4 * k])),
                    float(np.exp(theta[4 * k + 1])),
                    float(theta[4 * k + 2]),
                    float(theta[4 * k + 3]),
                )
                for k in range(len(modes))
            ),
            key=lambda m: m.omega_n,
        )
    )
    error = float(np.sqrt(np.mean(residual(theta) ** 2) * 2) / max(np.sqrt(np.mean(w**2)), 1e-300))
    return ModalModel(fitted, float(theta[-1]), error)


def fit_modes(
    measured: FrequencyResponse, modes: int | str = "auto", sample_rate: float | None = None
) -> ModalModel:
    """Fit ``modes`` second-order modes (an int, or ``"auto"``: 1 to ``MAX_AUTO_MODES``) and a delay
    (0 to 4 sample periods of ``sample_rate``, Hz; 0 to 1 / the highest frequency without one) to
    ``measured``; only frequencies with a positive weight take part."""
    w = weights(measured)
    keep = (w > 0) & np.isfinite(measured.response) & (np.abs(measured.response) > 0)
    f, h, w = measured.frequencies[keep], measured.response[keep], w[keep]
    if f.size < 4:
        raise ValueError("fit: fewer than 4 usable frequencies (coherence too low)")
    s = np.asarray(2j * np.pi * f, dtype=np.complex128)
    period = 1.0 / sample_rate if sample_rate else 0.25 / f.max()
    max_delay = 4 * period
    counts = range(1, MAX_AUTO_MODES + 1) if modes == "auto" else [int(modes)]
    fits: list[ModalModel] = []
    for n in counts:
        if 4 * n + 1 > 2 * f.size:
            break
        best: ModalModel | None = None
        for delay in (0.0, 0.5 * period, period):
            hc = h * np.exp(s * delay)
            try:
                poles = _vector_fit(hc, s, w / np.abs(h), n)
                reals = int(np.sum(poles.imag <= 0))
                if reals % 2 or poles.size + (poles.size - reals) != 2 * n:
                    continue
                model = _refine(_sections(poles, hc, s, w / np.abs(h)), delay, h, s, w, max_delay)
            except np.linalg.LinAlgError:
                continue  # an ill-conditioned start (too few frequencies for n modes): try the next
            if not np.isfinite(model.error):
                continue
            if best is None or model.error < best.error:
                best = model
        if best is None:
            continue
        if fits and best.error * AUTO_TOLERANCE > fits[-1].error:
            break  # one more mode does not pay: keep the fewer
        fits.append(best)
    if not fits:
        raise ValueError("fit: no modal model could be fitted")
    return fits[-1]
