"""Tests of simulation.trajectories: limits by finite differences, exact end points, the S-curve's
closed-form durations, the shaped moves' residual vibration, rasters and spirals."""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import pytest
from pydantic import ValidationError

from simulation import trajectories as tr
from simulation.plants.base import FloatArray
from simulation.shapers import Impulses, design, digitize, residual_vibration

RATE = 100_000.0  # Hz
LIMITS = tr.Limits(v_max=10e-3, a_max=1.0, j_max=1000.0)


def peaks(setpoints: FloatArray, rate: float = RATE) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Each axis's largest |speed|, |acceleration| and |jerk| by finite differences."""
    return tuple(np.max(np.abs(np.diff(setpoints, k, axis=0)), axis=0) * rate**k for k in (1, 2, 3))


def within(setpoints: FloatArray, limits: tr.Limits, slack: float = 1e-5) -> bool:
    v, a, j = peaks(setpoints)
    return bool(
        np.all(v <= limits.v_max * (1 + slack))
        and np.all(a <= limits.a_max * (1 + slack))
        and np.all(j <= limits.j_max * (1 + slack))
    )


@pytest.mark.parametrize(
    ("end", "duration"),
    [
        # v_max, a_max and j_max reached: L / v + v / a + a / j
        ((1e-3, 0.5e-3), 1e-3 / 10e-3 + 10e-3 / 1.0 + 1.0 / 1000.0),
        # a_max and j_max reached, not v_max: a / j + sqrt((a / j)^2 + 4 L / a)
        ((30e-6, -40e-6), 1e-3 + math.sqrt(1e-6 + 4 * 40e-6)),
        # j_max alone: 4 (L / (2 j))^(1/3)
        ((1e-6, 0.5e-6), 4 * (1e-6 / 2000.0) ** (1 / 3)),
    ],
)
def test_an_s_curve_move_keeps_each_axis_within_its_limits_and_arrives_exactly_on_time(
    end: tuple[float, float], duration: float
) -> None:
    move = tr.move(tr.MoveSpec(start=(0.0, 0.0), end=end, limits=LIMITS), RATE)
    p = move.setpoints
    assert within(p, LIMITS)
    assert np.array_equal(p[-1], end) and np.array_equal(p[0], [0.0, 0.0])
    # the last sample is the first at or after the closed-form duration; both axes arrive there together
    assert (p.shape[0] - 1) / RATE == pytest.approx(duration, abs=1.0 / RATE)
    lead = int(np.argmax(np.abs(end)))
    unfinished = np.abs(np.asarray(end) - p[-3]) > 0
    assert unfinished[lead] and unfinished[1 - lead]
    # on the straight line, the leading axis at its limit
    assert np.allclose(p[:, 1] * end[0], p[:, 0] * end[1], rtol=0, atol=1e-18)
    v, a, j = peaks(p)
    reached = {"v": v[lead] / LIMITS.v_max, "a": a[lead] / LIMITS.a_max, "j": j[lead] / LIMITS.j_max}
    assert reached["j"] == pytest.approx(1.0, rel=1e-3)
    if end == (1e-3, 0.5e-3):
        assert reached["v"] == pytest.approx(1.0, rel=1e-6) and reached["a"] == pytest.approx(1.0, rel=1e-3)


@pytest.mark.parametrize("kind", ["zv", "zvd", "ei"])
def test_a_shaped_move_leaves_the_design_mode_with_the_shapers_own_residual(
    kind: Literal["zv", "zvd", "ei"],
) -> None:
    omega, zeta = 2 * math.pi * 50.0, 0.02  # a lightly damped mode much slower than the move
    end = (30e-6, -40e-6)
    plain = tr.move(tr.MoveSpec(end=end, limits=LIMITS), RATE).setpoints
    shaping = tr.Shaping(kind=kind, omega_n=omega, zeta=zeta)
    shaped = tr.move(tr.MoveSpec(end=end, limits=LIMITS, shaping=shaping), RATE).setpoints
    shaper = design([(omega, zeta)], kind)
    delays, amplitudes = digitize(shaper, RATE)
    digital = Impulses(delays / RATE, amplitudes)

    def vibration(p: FloatArray) -> float:  # the staircase's steps as impulses, (3.12)
        steps = np.diff(p[:, 1], prepend=0.0) / end[1]
        return residual_vibration(Impulses(np.arange(p.shape[0]) / RATE, steps), omega, zeta)

    assert vibration(plain) > 0.5  # the move is short against the mode: most of a step's vibration
    assert vibration(shaped) == pytest.approx(
        vibration(plain) * residual_vibration(digital, omega, zeta), rel=1e-6
    )
    assert vibration(shaped) <= residual_vibration(shaper, omega, zeta) + 2e-3  # 0 for zv/zvd, ~vtol for ei
    # convolved with positive impulses of unit sum: the limits still hold, the end is still exact, later
    assert within(shaped, LIMITS) and np.array_equal(shaped[-1], end)
    assert shaped.shape[0] == plain.shape[0] + delays[-1]


def test_a_move_refuses_a_zero_travel_and_bad_fields() -> None:
    with pytest.raises(ValueError, match=r"^end:"):
        tr.move(tr.MoveSpec(start=(1e-3, 1e-3), end=(1e-3, 1e-3)), RATE)
    with pytest.raises(ValueError, match=r"^sample_rate:"):
        tr.move(tr.MoveSpec(end=(1e-3, 0.0)), 0.0)
    crawl = tr.Limits(v_max=1e-9, a_max=1.0, j_max=1000.0)  # 1 mm at 1 nm/s: 11.6 days of samples
    with pytest.raises(ValueError, match=r"^limits: .* exceeds 10000000 samples"):
        tr.move(tr.MoveSpec(end=(1e-3, 0.0), limits=crawl), RATE)
    for data, field in (
        ({"end": (1e-3, 0.0), "limits": {"a_max": -1.0}}, ("limits", "a_max")),
        ({"end": (1e-3,)}, ("end",)),
        ({"end": (1e-3, 0.0), "shaping": {"kind": "zv", "omega_n": 100.0, "zeta": 0.5}}, ("shaping", "zeta")),
    ):
        with pytest.raises(ValidationError) as e:
            tr.MoveSpec.model_validate(data)
        assert e.value.errors()[0]["loc"][: len(field)] == field


RASTER = tr.RasterSpec(
    origin=(1e-6, 2e-6), width=20e-6, height=20e-6, line_rate=10.0, lines=11, limits=LIMITS
)


def test_a_raster_crosses_the_field_at_constant_speed_at_its_line_rate_within_the_limits() -> None:
    scan = tr.raster(RASTER, RATE)
    p, active = scan.setpoints, scan.active
    assert within(p, LIMITS)
    assert np.all(np.diff(p[:2], axis=0) < 1e-12) and np.all(np.abs(np.diff(p[-2:], axis=0)) < 1e-12)  # rest
    starts = np.flatnonzero(np.diff(active.astype(int)) == 1) + 1
    ends = np.flatnonzero(np.diff(active.astype(int)) == -1)
    assert starts.size == ends.size == RASTER.lines
    # one line and its turnaround per 1 / line_rate
    assert np.allclose(np.diff(starts) / RATE, 1.0 / RASTER.line_rate, atol=1.5 / RATE)
    x0, y0 = RASTER.origin
    for k, (a, b) in enumerate(zip(starts, ends, strict=True)):
        x, y = p[a : b + 1, 0], p[a : b + 1, 1]
        assert np.allclose(y, y0 + k * RASTER.height / (RASTER.lines - 1), rtol=0, atol=1e-15)
        assert np.ptp(np.diff(x)) < 1e-15  # constant speed
        edges = (x0, x0 + RASTER.width) if k % 2 == 0 else (x0 + RASTER.width, x0)
        step = abs(x[1] - x[0])  # the line's first and last samples: within a sample of the edges
        assert x[0] == pytest.approx(edges[0], abs=step) and x[-1] == pytest.approx(edges[1], abs=step)
        assert math.copysign(1.0, x[-1] - x[0]) == (1.0 if k % 2 == 0 else -1.0)
    # the turnarounds lie beyond the field's edges, never inside it across a line
    assert np.all((p[~active, 0] <= x0 + 1e-15) | (p[~active, 0] >= x0 + RASTER.width - 1e-15))


def test_a_raster_refuses_what_the_limits_cannot_do() -> None:
    fast = RASTER.model_copy(update={"line_rate": 2000.0})
    with pytest.raises(ValueError, match=r"^line_rate: at most"):
        tr.raster(fast, RATE)
    with pytest.raises(ValidationError) as e:
        tr.RasterSpec.model_validate({"width": 1e-6, "height": 0.0, "line_rate": 1.0, "lines": 1})
    assert e.value.errors()[0]["loc"] == ("lines",)


@pytest.mark.parametrize(
    "spec",
    [
        tr.SpiralSpec(radius=20e-6, pitch=1e-6, mode="cav", angular_velocity=2 * math.pi * 20, limits=LIMITS),
        tr.SpiralSpec(
            centre=(5e-6, -5e-6), radius=60e-6, pitch=2e-6, mode="clv", linear_velocity=2e-3, limits=LIMITS
        ),
    ],
)
def test_a_spiral_follows_its_archimedean_path_from_rest_to_rest_within_the_limits(
    spec: tr.SpiralSpec,
) -> None:
    scan = tr.spiral(spec, RATE)
    p = scan.setpoints
    assert within(p, LIMITS, slack=1e-2)  # finite differences of a smooth (not piecewise-cubic) path
    d = p - np.asarray(spec.centre)
    r, theta = np.hypot(d[:, 0], d[:, 1]), np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    assert r[0] == 0.0 and r[-1] == pytest.approx(spec.radius, rel=1e-12)
    b = spec.pitch / (2 * math.pi)
    away = r > 1e-9  # the angle of the samples within 1 nm of the centre is lost to rounding
    assert np.allclose(r[away], b * theta[away], rtol=1e-9)  # r = pitch theta / (2 pi)
    assert np.all(np.abs(np.diff(p[-2:], axis=0)) < 1e-12)  # ends at rest
    steady = scan.active[1:] & scan.active[:-1]
    if spec.mode == "cav":
        assert spec.angular_velocity is not None
        rate = np.diff(theta) * RATE
        assert np.allclose(rate[steady], spec.angular_velocity, rtol=1e-6)
    else:
        assert spec.linear_velocity is not None
        speed = np.hypot(*np.diff(p, axis=0).T) * RATE
        core = 2 * spec.linear_velocity**2 / LIMITS.a_max  # where v^2 / r is half the acceleration limit
        outer = steady & (r[1:] > 4 * core)
        assert outer.sum() > 0.3 * steady.sum()
        assert np.all(speed <= spec.linear_velocity * (1 + 1e-6))
        assert np.allclose(speed[outer], spec.linear_velocity, rtol=0.03)


def test_a_spiral_too_fast_for_the_limits_names_its_speed() -> None:
    fast = tr.SpiralSpec(radius=20e-6, pitch=1e-6, angular_velocity=2 * math.pi * 60, limits=LIMITS)
    with pytest.raises(ValueError, match=r"^angular_velocity: the spiral needs an axis acceleration"):
        tr.spiral(fast, RATE)
    gentle = tr.Limits(v_max=1.0, a_max=0.01, j_max=1.0)  # too gentle to reach 1000 rad/s in 1 um
    brief = tr.SpiralSpec(radius=1e-6, pitch=0.1e-6, angular_velocity=1000.0, limits=gentle)
    with pytest.raises(ValueError, match=r"^angular_velocity: not reached"):
        tr.spiral(brief, RATE)
    with pytest.raises(ValidationError) as e:
        tr.SpiralSpec.model_validate({"radius": 1e-5, "pitch": 1e-6, "mode": "clv"})
    assert "linear_velocity: required" in str(e.value)
