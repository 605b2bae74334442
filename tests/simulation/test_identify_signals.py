"""Excitation signals, their pre-run checks, plant-input injection in the loop, margins and PSD."""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.signal

from simulation.catalog import ScenarioError
from simulation.identify.estimate import psd
from simulation.identify.excitation import ExcitationParams, Limits, check, generate
from simulation.identify.experiment import limits_of, run_excitation
from simulation.identify.margins import margins
from simulation.loop import Loop, Measurement
from tests.simulation.helpers import make

RATE = 1000.0


def params(**overrides: object) -> ExcitationParams:
    base: dict[str, object] = {
        "kind": "chirp",
        "amplitude": 1e-3,
        "f_min": 2.0,
        "f_max": 100.0,
        "duration": 20.0,
    }
    return ExcitationParams.model_validate(base | overrides)


@pytest.mark.parametrize("kind", ["chirp", "multisine", "prbs", "stepped_sine"])
def test_every_kind_peaks_at_its_amplitude_and_fills_the_duration(kind: str) -> None:
    s = generate(params(kind=kind, points=5), RATE)
    assert 0.999e-3 <= np.max(np.abs(s.values)) <= 1e-3
    assert 0.5 * 20.0 * RATE <= s.values.size <= 20.0 * RATE


def test_multisine_repeats_whole_periods_with_its_lines_in_the_band() -> None:
    s = generate(params(kind="multisine", periods=4), RATE)
    assert s.period is not None and s.lines is not None
    p = s.period
    np.testing.assert_array_equal(s.values[:p], s.values[3 * p : 4 * p])
    spectrum = np.abs(np.fft.rfft(s.values[:p]))
    excited = np.flatnonzero(spectrum > 1e-6 * spectrum.max()) * RATE / p
    np.testing.assert_allclose(excited, s.lines)
    assert s.lines.min() >= 2.0 and s.lines.max() <= 100.0
    # Schroeder phases: a crest factor far below that of the same lines in phase
    t = np.arange(p) / RATE
    aligned = np.cos(2 * np.pi * np.outer(t, s.lines)).sum(axis=1)
    crest = np.max(np.abs(s.values)) / np.std(s.values)
    assert crest < 0.3 * np.max(np.abs(aligned)) / np.std(aligned)


def test_prbs_is_flat_to_3_db_over_the_band() -> None:
    s = generate(params(kind="prbs", periods=1), RATE)
    f, pxx = scipy.signal.welch(s.values, fs=RATE, nperseg=1024)
    band = (f >= 2.0) & (f <= 100.0)
    level = 10 * np.log10(pxx[band] / np.median(pxx[band]))
    assert level.min() > -3.0 and level.max() < 3.0


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"f_max": 600.0}, "excitation.f_max"),  # above Nyquist (500 Hz)
        ({"kind": "multisine", "periods": 1}, "excitation.periods"),
        ({"kind": "multisine", "duration": 1.0}, "excitation.duration"),  # 0.25 s periods < 1/f_min
        ({"kind": "chirp", "duration": 1.0}, "excitation.duration"),
        ({"kind": "prbs", "duration": 0.3}, "excitation.duration"),
        ({"kind": "stepped_sine", "points": 200}, "excitation.duration"),
    ],
)
def test_a_signal_that_cannot_fit_names_the_field(overrides: dict[str, object], field: str) -> None:
    with pytest.raises(ScenarioError) as e:
        generate(params(**overrides), RATE)
    assert e.value.field == field


def test_the_band_must_be_ordered() -> None:
    with pytest.raises(ValueError, match="f_max"):
        params(f_min=50.0, f_max=20.0)


def test_checks_against_travel_clamps_and_slew() -> None:
    plant, design = make("dual_solenoid", "balance")
    loop = Loop(plant, design, 10_000.0)
    limits = limits_of(loop)
    np.testing.assert_array_equal(limits.operating_outputs, [4.0, 4.0])  # Bal on both coils
    too_far = generate(params(amplitude=2e-3), 10_000.0)  # the end stops are at +-1.5 mm
    with pytest.raises(ScenarioError, match="travel") as e:
        check(too_far, limits)
    assert e.value.field == "excitation.amplitude"
    too_strong = generate(params(injection="plant_input", amplitude=5.0), 10_000.0)  # u1 = 4 - 5 < 0 V
    with pytest.raises(ScenarioError, match="clamp") as e:
        check(too_strong, limits)
    assert e.value.field == "excitation.amplitude"
    check(generate(params(injection="plant_input", amplitude=1.0), 10_000.0), limits)
    slow = Limits(**{**limits.__dict__, "slew": np.array([100.0, 100.0])})  # V/s
    with pytest.raises(ScenarioError, match="slew"):
        check(generate(params(kind="prbs", injection="plant_input", amplitude=1.0), 10_000.0), slow)


def test_no_injection_and_zero_injection_run_the_same_loop() -> None:
    plant, design = make("friction_oscillator", "mrc", {"coulomb": 1.5}, {"k_mp": 1.0})
    setpoints = np.full(2000, 1e-3)
    a = Loop(plant, design, RATE, 0.0, Measurement(noise_std=1e-6, seed=3)).run(setpoints)
    b = Loop(plant, design, RATE, 0.0, Measurement(noise_std=1e-6, seed=3)).run(
        setpoints, injection=np.zeros((2000, 1))
    )
    np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(a.control, b.control)
    with pytest.raises(ValueError, match="injection"):
        Loop(plant, design, RATE).run(setpoints, injection=np.zeros(2000))


def test_plant_input_injection_adds_to_the_controller_output_and_is_clamped() -> None:
    plant, design = make("dual_solenoid", "balance", {"coulomb": 0.0})
    loop = Loop(plant, design, 10_000.0)
    signal = generate(
        params(
            kind="stepped_sine", injection="plant_input", amplitude=0.5, duration=2.0, f_min=20.0, points=4
        ),
        10_000.0,
    )
    rec = run_excitation(loop, signal)
    # the plant input is the differential drive (u2 - u1) / 2 about Bal: controller output + excitation
    assert np.max(np.abs(rec.plant_input - rec.excitation)) > 0  # the loop reacts ...
    np.testing.assert_allclose(rec.control.sum(axis=1), 8.0, atol=1e-9)  # ... and never in common mode
    huge = Loop(plant, design, 10_000.0).run(np.zeros(100), injection=np.tile([-20.0, 20.0], (100, 1)))
    assert huge.control.min() >= 0.0 and huge.control.max() <= 10.0


def test_margins_match_python_control_on_a_sampled_loop() -> None:
    dt = 1e-3
    loop_gain = control.sample_system(control.tf([2000.0], [1.0, 30.0, 0.0]), dt)  # ZOH: a finite gain margin
    gm, pm, sm, _, wgc, _ = control.stability_margins(loop_gain, method="frd")
    f = np.geomspace(0.1, 499.0, 4000)
    m = margins(f, control.frequency_response(loop_gain, 2 * np.pi * f).complex)
    assert m.gain_margin_db == pytest.approx(20 * np.log10(gm), abs=0.05)
    assert m.phase_margin_deg == pytest.approx(pm, abs=0.1)
    assert m.crossover_hz == pytest.approx(wgc / (2 * np.pi), rel=0.002)
    assert m.modulus_margin == pytest.approx(sm, rel=1e-3)


def test_margins_without_crossings_are_none() -> None:
    f = np.geomspace(1.0, 100.0, 50)
    m = margins(f, 0.1 / (1 + 1j * f / 10.0))
    assert m.gain_margin_db is None and m.phase_margin_deg is None and m.crossover_hz is None
    assert m.modulus_margin is not None and m.modulus_margin > 0.9


def test_psd_of_white_noise_is_its_variance_over_half_the_rate() -> None:
    sigma = 2e-9  # m
    x = np.random.default_rng(1).normal(0.0, sigma, 200_000)
    f, pxx = psd(x, 10_000.0)
    assert np.median(pxx[1:-1]) == pytest.approx(2 * sigma**2 / 10_000.0, rel=0.05)
    f, pxx = psd(x, 10_000.0, resolution=10.0)
    assert f[1] - f[0] <= 10.0
