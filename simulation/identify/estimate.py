"""Frequency-response estimates from a recorded excitation: the plant, the closed loop, the loop gain
and the sensitivity, with coherence (and, for periodic and stepped excitations, a noise estimate).

- chirp and PRBS: H1 by Welch's averaged cross-spectra (``scipy.signal.csd`` / ``welch``, Hann
  windows, 50 % overlap), ``H = S_xy / S_xx`` with ``x`` the excitation;
- multisine: the spectra of each whole period at the excited lines, averaged over the periods after
  the first; the noise is the scatter of the per-period estimates;
- stepped sine: the same at each point's one frequency, over 4 equal parts of its window.

The plant is estimated by the indirect method from the same data: ``P = (Y/X) / (U/X)`` with ``U`` the
measured plant input, so noise fed back by the controller does not bias it. The loop gain is
``L = 1/S - 1`` from the measured sensitivity ``S = U/D`` for a plant-input excitation, and
``L = P C`` with the controller's known sampled law ``C`` for a set-point excitation; the closed loop
from the set point is ``Y/R`` measured, or ``P F / (1 + L)`` from the measured plant and the known law.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

from simulation.identify.excitation import Signal
from simulation.identify.experiment import Recording
from simulation.identify.sampled import ComplexArray, ControllerResponse
from simulation.plants.base import FloatArray

MIN_SEGMENTS = 8
"""Welch averages at least this many half-overlapping segments where the record allows."""


@dataclass(frozen=True)
class FrequencyResponse:
    """A measured response at ``frequencies`` (Hz): complex ``response``, the ``coherence`` of the
    excitation with its output (0-1), and the standard deviation of the estimate (same unit as
    the response; None where the method gives none)."""

    frequencies: FloatArray
    response: ComplexArray
    coherence: FloatArray
    noise: FloatArray | None = None

    def magnitude_db(self) -> FloatArray:
        """``20 log10 |H|`` (dB)."""
        return magnitude_db(self.response)

    def phase_deg(self) -> FloatArray:
        """Unwrapped phase (degrees)."""
        return phase_deg(self.response)


def magnitude_db(response: ComplexArray) -> FloatArray:
    """``20 log10 |H|`` of a response (dB)."""
    return np.asarray(20 * np.log10(np.abs(response)))


def phase_deg(response: ComplexArray) -> FloatArray:
    """The unwrapped phase of a response along its frequencies (degrees)."""
    return np.asarray(np.degrees(np.unwrap(np.angle(response))))


@dataclass(frozen=True)
class Estimate:
    """Every estimate of one run on the same frequencies: the plant (position per scalar plant
    input), the closed loop (position per set point), the loop gain and the sensitivity (1)."""

    plant: FrequencyResponse
    closed_loop: FrequencyResponse
    loop_gain: FrequencyResponse
    sensitivity: FrequencyResponse
    fine_plant: FrequencyResponse
    fine_closed_loop: FrequencyResponse


@dataclass(frozen=True)
class _Spectra:
    """Auto- and cross-spectra of the excitation ``x`` with the plant input ``u`` and the output ``y``."""

    frequencies: FloatArray
    xx: ComplexArray
    xu: ComplexArray
    xy: ComplexArray
    uu: FloatArray
    yy: FloatArray
    noise_u: FloatArray | None = None
    noise_y: FloatArray | None = None
    segments: int = 1

    def at(self, frequencies: FloatArray) -> _Spectra:
        """Linearly interpolated onto ``frequencies`` (Hz)."""

        def interp(a: ComplexArray | FloatArray) -> ComplexArray:
            return _at(np.asarray(a, dtype=complex), self.frequencies, frequencies)

        def interp_real(a: FloatArray | None) -> FloatArray | None:
            return None if a is None else np.asarray(np.interp(frequencies, self.frequencies, a))

        return _Spectra(
            np.asarray(frequencies, dtype=float),
            interp(self.xx),
            interp(self.xu),
            interp(self.xy),
            np.interp(frequencies, self.frequencies, self.uu),
            np.interp(frequencies, self.frequencies, self.yy),
            interp_real(self.noise_u),
            interp_real(self.noise_y),
            self.segments,
        )


def welch_segment(samples: int) -> int:
    """Welch segment length: the longest power of two that gives ``MIN_SEGMENTS`` half-overlapping
    segments. Long segments keep the window's leakage narrower than a lightly damped mode (a Hann
    window smooths the response over about 2 / segment length, the bias that shorter segments
    trade for less variance)."""
    return int(2 ** int(np.floor(np.log2(max(16, 2 * samples // (MIN_SEGMENTS + 1))))))


def _welch(x: FloatArray, u: FloatArray, y: FloatArray, fs: float, nperseg: int) -> _Spectra:
    kw = {"fs": fs, "nperseg": nperseg, "window": "hann", "noverlap": nperseg // 2}
    f, xx = scipy.signal.welch(x, **kw)
    _, uu = scipy.signal.welch(u, **kw)
    _, yy = scipy.signal.welch(y, **kw)
    _, xu = scipy.signal.csd(x, u, **kw)
    _, xy = scipy.signal.csd(x, y, **kw)
    return _Spectra(f, xx.astype(complex), xu, xy, uu, yy, segments=max(1, 2 * x.size // nperseg - 1))


def _periods(x: FloatArray, u: FloatArray, y: FloatArray, fs: float, signal: Signal) -> _Spectra:
    """Averaged one-period spectra at the multisine's lines, with the scatter of each output."""
    assert signal.period is not None and signal.lines is not None
    p = signal.period
    m = (x.size - signal.skip) // p
    if m < 1:
        raise ValueError("recording: shorter than the transient period and one more")
    bins = np.round(signal.lines * p / fs).astype(int)

    def spectra(a: FloatArray) -> ComplexArray:
        seg = a[signal.skip : signal.skip + m * p].reshape(m, p)
        return np.fft.rfft(seg - seg.mean(axis=1, keepdims=True), axis=1)[:, bins]

    return _from_parts(signal.lines, spectra(x), spectra(u), spectra(y))


def _stepped(x: FloatArray, u: FloatArray, y: FloatArray, fs: float, signal: Signal) -> _Spectra:
    """Each point's spectra at its own frequency over 4 equal parts (whole cycles) of its window."""
    assert signal.lines is not None
    done = [(k, w) for k, w in enumerate(signal.windows) if w[1] <= x.size]
    lines = signal.lines[[k for k, _ in done]]
    parts = 4
    xs, us, ys = (np.empty((parts, len(done)), dtype=complex) for _ in range(3))
    for j, (k, (start, stop)) in enumerate(done):
        size = (stop - start) // parts
        n = np.arange(size)
        kernel = np.exp(-2j * np.pi * signal.lines[k] * n / fs)
        for i in range(parts):
            sl = slice(start + i * size, start + (i + 1) * size)
            xs[i, j] = (x[sl] - x[sl].mean()) @ kernel
            us[i, j] = (u[sl] - u[sl].mean()) @ kernel
            ys[i, j] = (y[sl] - y[sl].mean()) @ kernel
    return _from_parts(lines, xs, us, ys)


def _from_parts(lines: FloatArray, xs: ComplexArray, us: ComplexArray, ys: ComplexArray) -> _Spectra:
    """Spectra averaged over parts (rows), and each output's per-part estimate scatter (std of the mean)."""
    m = xs.shape[0]

    def scatter(out: ComplexArray) -> FloatArray | None:
        if m < 2:
            return None
        per_part = out / xs
        return np.asarray(np.std(per_part, axis=0, ddof=1) / np.sqrt(m))

    return _Spectra(
        lines,
        np.mean(np.abs(xs) ** 2, axis=0).astype(complex),
        np.mean(np.conj(xs) * us, axis=0),
        np.mean(np.conj(xs) * ys, axis=0),
        np.mean(np.abs(us) ** 2, axis=0),
        np.mean(np.abs(ys) ** 2, axis=0),
        scatter(us),
        scatter(ys),
        m,
    )


def log_grid(f_min: float, f_max: float, points: int) -> FloatArray:
    """``points`` log-spaced frequencies from ``f_min`` to ``f_max`` (Hz)."""
    return np.geomspace(f_min, f_max, points)


def coherence(cross: ComplexArray, xx: FloatArray, yy: FloatArray, averages: int) -> FloatArray:
    """Magnitude-squared coherence ``|S_xy|^2 / (S_xx S_yy)`` corrected for the bias of ``averages``
    averaged segments (``(n g - 1) / (n - 1)``: an estimate from n averages of pure noise is about
    1/n, not 0), in [0, 1]."""
    raw = np.abs(cross) ** 2 / (xx * yy)
    n = max(averages, 2)
    return np.asarray(np.clip((n * raw - 1.0) / (n - 1.0), 0.0, 1.0))


def _responses(
    s: _Spectra, injection: str, controller: ControllerResponse | None
) -> tuple[FrequencyResponse, FrequencyResponse, FrequencyResponse, FrequencyResponse]:
    gu, gy = s.xu / s.xx, s.xy / s.xx  # excitation -> plant input, excitation -> output
    coh_y = coherence(s.xy, s.xx.real, s.yy, s.segments)
    coh_u = coherence(s.xu, s.xx.real, s.uu, s.segments)
    plant = gy / gu
    noise_p = None
    if s.noise_y is not None and s.noise_u is not None:
        noise_p = np.abs(plant) * np.hypot(s.noise_y / np.abs(gy), s.noise_u / np.abs(gu))
    p = FrequencyResponse(s.frequencies, plant, np.minimum(coh_y, coh_u), noise_p)
    if injection == "setpoint":
        cl = FrequencyResponse(s.frequencies, gy, coh_y, s.noise_y)
        if controller is None:
            raise ValueError("controller: the loop gain of a set-point excitation needs the controller's law")
        loop = plant * _at(controller.feedback, controller.frequencies, s.frequencies)
        sens = 1.0 / (1.0 + loop)
    else:
        sens = gu
        loop = 1.0 / sens - 1.0
        if controller is None:
            raise ValueError(
                "controller: the closed loop of a plant-input excitation needs the controller's law"
            )
        cl_resp = plant * _at(controller.feedforward, controller.frequencies, s.frequencies) * sens
        cl = FrequencyResponse(s.frequencies, cl_resp, p.coherence)
    return (
        p,
        cl,
        FrequencyResponse(s.frequencies, loop, p.coherence),
        FrequencyResponse(s.frequencies, sens, coh_u if injection == "plant_input" else p.coherence),
    )


def _at(values: ComplexArray, known: FloatArray, frequencies: FloatArray) -> ComplexArray:
    """``values`` known at ``known`` (Hz), interpolated onto ``frequencies``."""
    if known.shape == frequencies.shape and np.allclose(known, frequencies):
        return values
    return np.asarray(
        np.interp(frequencies, known, values.real) + 1j * np.interp(frequencies, known, values.imag)
    )


def estimate(
    recording: Recording,
    signal: Signal,
    controller: ControllerResponse | None,
    frequencies: FloatArray | None = None,
) -> Estimate:
    """Every estimate of ``recording`` (excited by ``signal``), reported at ``frequencies`` (Hz;
    default 200 log-spaced across the band; a multisine or stepped sine reports at its lines).

    ``controller`` is the loop's known sampled law on the same or any frequencies (interpolated)."""
    fs = recording.sample_rate
    x, u, y = recording.excitation, recording.plant_input, recording.measured
    params = signal.params
    if params.kind in ("chirp", "prbs"):
        fine = _welch(x, u, y, fs, welch_segment(x.size))
        keep = (fine.frequencies >= params.f_min) & (fine.frequencies <= params.f_max)
        fine_in_band = fine.at(fine.frequencies[keep])
        grid = log_grid(params.f_min, params.f_max, 200) if frequencies is None else frequencies
        coarse = fine.at(grid)
    else:
        fine_in_band = (_periods if params.kind == "multisine" else _stepped)(x, u, y, fs, signal)
        coarse = fine_in_band
    fine_p, fine_cl, _, _ = _responses(fine_in_band, recording.injection, controller)
    p, cl, loop, sens = _responses(coarse, recording.injection, controller)
    return Estimate(p, cl, loop, sens, fine_p, fine_cl)


def psd(
    values: FloatArray, sample_rate: float, resolution: float | None = None
) -> tuple[FloatArray, FloatArray]:
    """Welch power spectral density of ``values`` (unit^2/Hz, one-sided) at frequencies (Hz), with
    segments resolving ``resolution`` (Hz; default: the finest that still averages 8 segments)."""
    x = np.asarray(values, dtype=float)
    nperseg = welch_segment(x.size)
    if resolution is not None:
        nperseg = min(nperseg, int(2 ** np.ceil(np.log2(sample_rate / resolution))))
    f, pxx = scipy.signal.welch(x, fs=sample_rate, nperseg=nperseg, window="hann")
    return np.asarray(f), np.asarray(pxx)
