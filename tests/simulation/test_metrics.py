"""Tests of simulation.metrics on exact closed-form traces and on the thesis's own Tables 7.2-7.5."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.optimize import brentq

from simulation.metrics import (
    StepMetrics,
    l2_norm,
    mean_std,
    residual_vibration,
    rmse,
    step_metrics,
    summarize,
)

ZETA, W = 0.03, 100.0
WD = W * math.sqrt(1.0 - ZETA**2)
T = np.linspace(0.0, 4.0, 40001)


def unit_step(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Exact unit step response of ``w^2 / (s^2 + 2 zeta w s + w^2)``."""
    phase = math.acos(ZETA)
    return 1.0 - np.exp(-ZETA * W * t) / math.sqrt(1.0 - ZETA**2) * np.sin(WD * t + phase)


def test_exact_second_order_step() -> None:
    m = step_metrics(T, unit_step(T), 1.0)
    assert m.overshoot_percent == pytest.approx(
        100.0 * math.exp(-math.pi * ZETA / math.sqrt(1 - ZETA**2)), abs=2e-3
    )
    assert m.overshoot_percent == pytest.approx(91.0, abs=0.05)
    assert m.peak_time == pytest.approx(math.pi / WD, abs=1e-4)
    envelope_estimate = math.log(1.0 / (0.02 * math.sqrt(1.0 - ZETA**2))) / (ZETA * W)
    assert m.settling_time is not None
    assert envelope_estimate - math.pi / WD <= m.settling_time <= envelope_estimate
    assert m.final_value == pytest.approx(1.0, abs=1e-5)
    assert m.steady_state_error == pytest.approx(0.0, abs=1e-5)

    def level(fraction: float) -> float:
        return float(brentq(lambda s: unit_step(np.array([s]))[0] - fraction, 0.0, math.pi / WD))

    assert m.rise_time == pytest.approx(level(0.9) - level(0.1), abs=1e-6)  # interpolated between samples


def _same_shape_metrics(a: StepMetrics, b: StepMetrics) -> None:
    for name in ("overshoot_percent", "settling_time", "peak_time", "rise_time"):
        assert getattr(a, name) == pytest.approx(getattr(b, name), rel=1e-9), name


@pytest.mark.parametrize(("initial", "setpoint"), [(-0.65e-3, 0.3e-3), (0.3e-3, -0.65e-3), (0.0, -1.0)])
def test_offset_and_negative_steps_match_the_unit_step(initial: float, setpoint: float) -> None:
    y = initial + (setpoint - initial) * unit_step(T)
    shifted = step_metrics(T, y, setpoint)
    _same_shape_metrics(shifted, step_metrics(T, unit_step(T), 1.0))
    assert shifted.steady_state_error == pytest.approx(0.0, abs=1e-5 * abs(setpoint - initial))


def test_step_time_and_explicit_initial_value() -> None:
    delayed = np.where(T >= 0.5, unit_step(T - 0.5), 0.0)
    m = step_metrics(T, delayed, 1.0, 0.0, t_step=0.5)
    reference = step_metrics(T[T <= 3.5], unit_step(T[T <= 3.5]), 1.0)
    _same_shape_metrics(m, reference)


@pytest.mark.parametrize(("setpoint", "error"), [(1.0, 0.1), (-1.0, -0.1)])
def test_steady_state_error_sign_convention(setpoint: float, error: float) -> None:
    short = 0.9 * setpoint * unit_step(T)  # stops 10 % short of the step
    m = step_metrics(T, short, setpoint, 0.0)
    assert m.steady_state_error == pytest.approx(error, abs=1e-5)


def test_settling_is_measured_against_the_final_value() -> None:
    # Like Balance control in Table 7.3: from 0.85 mm to 1.8 mm, settled within 2 % but 9 % short
    initial, setpoint = 0.85e-3, 1.8e-3
    y = initial + 0.91 * (setpoint - initial) * unit_step(T)
    m = step_metrics(T, y, setpoint)
    assert m.steady_state_error == pytest.approx(0.09 * 0.95e-3, rel=1e-3)
    assert m.settling_time is not None
    assert m.settling_time < T[-1] / 2


def test_settling_is_none_when_outside_the_band_at_the_end() -> None:
    ringing = 1.0 + 0.05 * np.sin(50.0 * T) * (T > 0.1)
    m = step_metrics(T, ringing, 1.0, 0.0)
    assert m.settling_time is None


@pytest.mark.parametrize("seed", range(4))
def test_noise_above_the_band_never_settles_before_the_end(seed: int) -> None:
    noisy = unit_step(T) + np.random.default_rng(seed).normal(0.0, 0.05, T.size)
    settling = step_metrics(T, noisy, 1.0, 0.0).settling_time
    assert settling is None or settling > 0.99 * T[-1]


def test_monotone_response_has_no_peak_time_and_no_overshoot() -> None:
    y = 1.0 - np.exp(-10.0 * T)
    m = step_metrics(T, y, 1.0)
    assert m.overshoot_percent == 0.0
    assert m.peak_time is None
    assert m.rise_time == pytest.approx(math.log(9.0) / 10.0, abs=1e-8)


@pytest.mark.parametrize(("initial", "setpoint"), [(0.85e-3, 1.8e-3), (1.8e-3, 0.85e-3)])
def test_a_monotone_step_that_settles_past_the_set_point_has_no_overshoot(
    initial: float, setpoint: float
) -> None:
    # The defect of issue 10: a step rising without a peak that settles 21 um past its set point read 2.41 %
    past = math.copysign(21e-6, setpoint - initial)
    y = initial + (setpoint + past - initial) * (1.0 - np.exp(-10.0 * T))
    m = step_metrics(T, y, setpoint)
    assert m.overshoot_percent == 0.0
    assert m.peak_time is None
    assert m.steady_state_error == pytest.approx(-past, rel=1e-3)


@pytest.mark.parametrize("final", [0.9, 1.0, 1.1])
def test_overshoot_is_the_peak_beyond_the_final_value(final: float) -> None:
    # Table 7.4's ZVB run 2 reads 0 % with a final value 69 um (7 % of the step) past the set point: the
    # overshoot is taken about the final value, in % of the commanded step; the offset is the error
    m = step_metrics(T, final * unit_step(T), 1.0, 0.0)
    peak = float(np.max(final * unit_step(T)))
    assert m.final_value == pytest.approx(final, abs=1e-5)
    assert m.overshoot_percent == pytest.approx((peak - final) * 100.0, abs=2e-3)
    assert m.steady_state_error == pytest.approx(1.0 - final, abs=1e-5)
    assert m.peak_time == pytest.approx(math.pi / WD, abs=1e-4)


def test_a_negative_step_overshoots_downwards_about_its_final_value() -> None:
    y = 1.0 - 1.05 * unit_step(T)  # from 1 to -0.05: settles 0.05 past a set point of 0
    m = step_metrics(T, y, 0.0, 1.0)
    assert m.overshoot_percent == pytest.approx(1.05 * (float(np.max(unit_step(T))) - 1.0) * 100.0, abs=2e-3)
    assert m.steady_state_error == pytest.approx(0.05, abs=1e-5)


def test_rise_time_is_none_below_ninety_percent() -> None:
    assert step_metrics(T, 0.5 * (1.0 - np.exp(-10.0 * T)), 1.0).rise_time is None


def test_rmse_equals_5_7_by_hand() -> None:
    assert rmse([1.0, 2.0, 3.0], 2.0) == pytest.approx(math.sqrt(2.0 / 3.0), rel=1e-15)
    assert rmse([1.0, 2.0], np.array([0.0, 0.0])) == pytest.approx(math.sqrt(2.5), rel=1e-15)
    y = unit_step(T)
    window = T <= 0.2  # the 0.2 s evaluation time of Tables 5.2 and 7.6
    by_hand = math.sqrt(sum((v - 1.0) ** 2 for v in y[window]) / int(window.sum()))
    assert step_metrics(T, y, 1.0, rmse_window=0.2).rmse == pytest.approx(by_hand, rel=1e-12)
    assert step_metrics(T, y, 1.0).rmse == pytest.approx(rmse(y, 1.0), rel=1e-15)


def test_mean_std_is_the_population_deviation_7_4() -> None:
    assert mean_std([1.0, 2.0, 3.0]) == pytest.approx((2.0, math.sqrt(2.0 / 3.0)), rel=1e-15)
    assert mean_std([4.0]) == (4.0, 0.0)


# Rows of Tables 7.2-7.5: the three printed runs, and the mean and deviation exactly as printed
TABLE_ROWS: dict[str, tuple[list[float], str, str | None]] = {
    "7.2 on-off steady state (mm)": ([1.783, 1.823, 1.780], "1.795", "0.020"),
    "7.2 on-off settling (s)": ([0.164, 0.165, 0.124], "0.151", None),
    "7.2 ZVOO settling (s)": ([0.047, 0.049, 0.048], "0.048", None),
    "7.3 Balance steady error (mm)": ([-0.084, -0.149, -0.153], "-0.1287", "0.0316"),
    "7.3 Balance settling (s)": ([0.536, 0.492, 0.492], "0.5067", None),
    "7.3 ZVB steady error (mm)": ([0.008, 0.038, 0.023], "0.0230", "0.0122"),
    "7.3 ZVB settling (s)": ([0.052, 0.034, 0.032], "0.0393", None),
    "7.3 MRZVB steady error (mm)": ([0.008, 0.018, 0.023], "0.0163", "0.0062"),
    "7.3 MRZVB settling (s)": ([0.032, 0.032, 0.030], "0.0313", None),
    "7.4 ZVB steady error (mm)": ([-0.036, -0.069, -0.031], "-0.045", "0.0169"),
    "7.4 VMRZVB steady error (mm)": ([0.023, 0.018, 0.033], "0.0247", "0.0062"),
    "7.5 ZVB steady error (mm)": ([-0.046, -0.051, 0.028], "-0.023", "0.0361"),
    "7.5 VMRZVB steady error (mm)": ([0.028, 0.023, 0.028], "0.0263", "0.0024"),
}


@pytest.mark.parametrize("row", list(TABLE_ROWS))
def test_mean_std_reproduces_the_thesis_tables(row: str) -> None:
    runs, mean, deviation = TABLE_ROWS[row]
    computed_mean, computed_std = mean_std(runs)
    assert f"{computed_mean:.{len(mean.split('.')[1])}f}" == mean
    if deviation is not None:
        assert f"{computed_std:.{len(deviation.split('.')[1])}f}" == deviation


def test_table_7_2_zvoo_deviation_disagrees_with_its_runs() -> None:
    # Printed: 1.800, 1.790, 1.785 mm with deviation 0.010 mm (also "10 microns" in the text of 7.1.2)
    _, std = mean_std([1.800, 1.790, 1.785])
    assert std == pytest.approx(0.00624, abs=1e-5)
    assert math.sqrt(3.0 / 2.0) * std == pytest.approx(0.00764, abs=1e-5)  # N - 1 does not explain it either


def _metrics(overshoot: float, settling: float | None, error: float, rms: float) -> StepMetrics:
    return StepMetrics(overshoot, settling, error, rms, None, 1.8e-3 - error, None)


def test_summarize_like_table_7_3() -> None:
    runs = [
        _metrics(99.71, 0.536, -0.084e-3, 1e-4),
        _metrics(89.99, 0.492, -0.149e-3, 2e-4),
        _metrics(89.85, 0.492, -0.153e-3, 3e-4),
    ]
    row = summarize("Balance", runs)
    assert (row.name, row.n) == ("Balance", 3)
    assert row.settling_time_mean == pytest.approx(0.50667, abs=1e-5)
    assert row.steady_state_error_mean == pytest.approx(-0.1287e-3, abs=1e-7)
    assert row.steady_state_error_std == pytest.approx(0.0316e-3, abs=1e-7)
    assert (row.rmse_mean, row.rmse_std) == pytest.approx((2e-4, math.sqrt(2.0 / 3.0) * 1e-4), rel=1e-12)
    assert row.overshoot_mean == pytest.approx(93.1833, abs=1e-4)


def test_summarize_without_settling_in_one_run() -> None:
    row = summarize("x", [_metrics(1.0, 0.1, 0.0, 1.0), _metrics(1.0, None, 0.0, 1.0)])
    assert row.settling_time_mean is None
    assert row.settling_time_std is None


def test_as_dict() -> None:
    m = _metrics(5.0, None, 1e-5, 2e-5)
    assert m.as_dict() == {
        "overshoot_percent": 5.0,
        "settling_time": None,
        "steady_state_error": 1e-5,
        "rmse": 2e-5,
        "peak_time": None,
        "final_value": 1.8e-3 - 1e-5,
        "rise_time": None,
    }


def test_l2_norm_by_hand() -> None:
    assert l2_norm(np.array([3e-6, 4e-6]), 0.01) == pytest.approx(5e-6 * 0.1, rel=1e-15)


def test_residual_vibration_of_a_sinusoid() -> None:
    y = 1e-3 + 2e-6 * np.sin(2.0 * math.pi * 10.0 * T) * (T >= 1.0) + 1e-3 * (T < 1.0)
    assert residual_vibration(T, y, 1e-3, 1.0) == pytest.approx(2e-6, rel=1e-6)


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: step_metrics(T, unit_step(T), 0.0, 0.0), "setpoint"),
        (lambda: step_metrics(T, unit_step(T)[:-1], 1.0), "y"),
        (lambda: step_metrics(T[::-1], unit_step(T), 1.0), "t"),
        (lambda: step_metrics(T, unit_step(T), 1.0, band=0.0), "band"),
        (lambda: step_metrics(T, unit_step(T), 1.0, t_step=5.0), "t_step"),
        (lambda: step_metrics(T, unit_step(T), 1.0, final_window=0.0), "final_window"),
        (lambda: step_metrics(T, unit_step(T), 1.0, rmse_window=-1.0), "rmse_window"),
        (lambda: step_metrics(T, unit_step(T), 1.0, math.nan), "initial"),
        (lambda: rmse([], 0.0), "y"),
        (lambda: rmse([1.0, 2.0], np.zeros(3)), "r"),
        (lambda: mean_std([]), "values"),
        (lambda: l2_norm(np.ones(3), 0.0), "dt"),
        (lambda: residual_vibration(T, unit_step(T), 1.0, 5.0), "after"),
        (lambda: summarize("x", []), "runs"),
    ],
)
def test_bad_arguments_raise_value_error_naming_them(call: Callable[[], object], name: str) -> None:
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        call()
