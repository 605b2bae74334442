"""Dual-stage control of the hybrid XY stage (issue 13): the kernel's retry pulses, a channel's reading
fed another channel's drive, the fine integrator's anti-windup, the two registered designs, the
measured claim and the Monte Carlo over friction."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from simulation import kernel
from simulation.catalog import ScenarioError
from simulation.channels import Channel
from simulation.controllers import CONTROLLERS, LoopMismatchError, build_controller, build_dual_stage
from simulation.controllers.base import ControllerDesign
from simulation.controllers.dual_stage import fine_pi
from simulation.hybrid_moves import MoveResult, alone, friction_monte_carlo, move, tally
from simulation.loop import HOLD_PARAMS
from simulation.multirate import MultiRateLoop
from simulation.plants import build_plant
from simulation.plants import hybrid_xy as hx
from simulation.scenario import prepare

PARAMS = hx.HybridXYParams()
PLANT = build_plant("hybrid_xy", PARAMS)
STROKE = hx.fine_range(PARAMS)[0]
REST = np.array([4.0, 4.0, 4.0, 4.0, 0.0, 0.0])  # coils at the balance level, piezo drives 0


def step(cp: np.ndarray, cs: np.ndarray, r: float, y: float) -> np.ndarray:
    """One sample of ``cp``'s kernel law with the coils' 0-10 V clamps."""
    u = np.zeros(2)
    kind = kernel.CTRL_RETRY if cp.shape[0] == kernel.RETRY_SIZE else kernel.CTRL_BALANCE
    kernel.controller_step(kind, cp, cs, r, y, 0.0, np.zeros(2), np.full(2, 10.0), u)
    return u


def test_a_stage_resting_outside_the_band_gets_retry_pulses_towards_its_set_point() -> None:
    bal, k, k_mo = 4.0, 7500.0, 0.8615
    cp = kernel.retry_vector(bal, k, k_mo, 0.0, band=8e-6, pulse=2.0, on=3, wait=5)
    balance = kernel.balance_vector(bal, k, k_mo)
    cs, cs_b = np.zeros(kernel.state_size(kernel.CTRL_RETRY, 0)), np.zeros(kernel.state_size(1, 0))
    r, y = 1e-3, 1e-3 - 30e-6  # resting 30 um short
    diffs = []
    for _ in range(20):
        u, u_b = step(cp, cs, r, y), step(balance, cs_b, r, y)
        diffs.append((u[1] - u[0]) - (u_b[1] - u_b[0]))
    # rested 5 samples (the first reading starts the count), then +2 V on k e for 3 samples, again after
    # 5 more samples at rest
    pulses = np.flatnonzero(np.isclose(diffs, 4.0))
    assert list(pulses) == [5, 6, 7, 12, 13, 14, 19] and np.allclose(np.delete(diffs, pulses), 0.0)
    assert cs[kernel.RS_COUNT] == 3
    # past the set point the pulse pushes back; within the band, or moving, no pulse at all
    cs = np.zeros_like(cs)
    assert min((lambda u: u[1] - u[0])(step(cp, cs, r, r + 30e-6)) for _ in range(8)) < -3.9
    cs = np.zeros_like(cs)
    for y_k in [r - 7e-6] * 20 + list(r - 30e-6 + 5e-6 * np.arange(20)):  # inside; then sliding past
        assert np.array_equal(step(cp, cs, r, y_k), step(balance, cs_b, r, y_k))
    assert cs[kernel.RS_COUNT] == 0


def test_a_channel_reads_its_output_minus_the_drives_fed_to_it() -> None:
    hold = ControllerDesign("hold", kernel.CTRL_HOLD, np.array([5e-6]), HOLD_PARAMS)
    echo = ControllerDesign("echo", kernel.CTRL_LINEAR, kernel.linear_vector(0.0, -1.0), HOLD_PARAMS)
    gain = 1.5
    channels = [Channel(hold, "fine_x", 4), Channel(echo, "position_x", 5, feed=((4, gain),))]
    block = MultiRateLoop(PLANT, channels, 10_000, hx.rest_xy(PARAMS, (0.0, 0.0), REST), REST).run(
        np.zeros((300, 2))
    )
    # the echo channel writes its reading to u_y: the target's x minus gain times the held x drive
    expected = block.outputs["position_x"] - gain * 5e-6
    assert np.allclose(block.control[:, 5], expected, rtol=0.0, atol=1e-20)
    assert np.ptp(block.outputs["position_x"]) > 5e-6
    with pytest.raises(ValueError, match=r"^channels\.1\.feed\.0"):
        MultiRateLoop(PLANT, [channels[0], Channel(echo, "position_x", 5, feed=((6, 1.0),))], 10_000, REST)


def test_the_fine_integrator_unwinds_as_soon_as_its_error_turns() -> None:
    # the default fine law: pure integral action under a 150 Hz low-pass, whose lag let the old rule (hold
    # only while the filtered output is clamped) wind the integrator far past the rails and latch there
    fine = build_controller(build_plant("piezo_cruciform", PARAMS.fine_x), "pi", fine_pi())
    x0 = hx.rest_xy(PARAMS, (0, 0), REST)
    loop = MultiRateLoop(PLANT, [Channel(fine, "position_x", 4)], 10_000, x0, REST)
    r = np.concatenate([np.full(500, 2 * STROKE), np.full(1500, 5e-6)])  # beyond the stroke, then inside
    block = loop.run(np.column_stack([r]))
    fine_x = block.outputs["fine_x"]
    assert fine_x[499] == pytest.approx(STROKE, rel=1e-3)  # at the rails
    assert fine_x[-1] == pytest.approx(5e-6, abs=1e-9)  # back on the set point, not latched at the rail
    # it held its integrator at the rails: it leaves them within a few ms of the set point's change
    leaves = int(np.flatnonzero(block.control[500:, 4] < PARAMS.drive_limit)[0])
    assert leaves < 50


@pytest.mark.parametrize("name", ["mrzvb_pi", "split"])
def test_the_designs_are_registered_data_and_refused_by_the_single_rate_builder(name: str) -> None:
    spec = CONTROLLERS["hybrid_xy"][name]
    design = build_dual_stage(PLANT, name, spec.params())
    coarse, fine = design.channels[0], design.channels[1]
    assert [ch.measure[-1] for ch in design.channels] == ["x", "x", "y", "y"]
    assert coarse.design.kind == kernel.CTRL_RETRY and coarse.every == 10  # 1 kHz on the 10 kHz base
    assert fine.design.kind == kernel.CTRL_LINEAR and fine.every == 1 and fine.resolution == 1e-9
    assert coarse.measure == ("position_x" if name == "split" else "coarse_x")
    if name == "split":  # the fine share: each drive through (5.4)'s open-loop DC gain, 1.959, y's via kappa
        (x_drive, gain), (y_drive, cross) = coarse.feed
        assert (x_drive, y_drive) == (4, 5) and gain == pytest.approx(1.959, rel=1e-3)
        assert cross == pytest.approx(PARAMS.cross_coupling * gain, rel=1e-12)
    else:
        assert coarse.feed == () and coarse.resolution == 6e-6
    # 2 ms pulses after 5 ms at rest, counted in 1 kHz coarse samples; the balance slots are (7.3)'s
    cp = coarse.design.cp
    assert (cp[kernel.R_ON], cp[kernel.R_WAIT], cp[kernel.BAL], cp[kernel.K]) == (2, 5, 4.0, 7500.0)
    with pytest.raises(LoopMismatchError, match=r"dual-stage"):
        build_controller(PLANT, name, spec.params())
    # a single-rate scenario asking for one is refused naming the controller, not a parameter
    scenario = {
        "plant": {"model": "hybrid_xy"},
        "controller": {"name": name},
        "setpoint": 1e-3,
        "duration": 0.1,
    }
    with pytest.raises(ScenarioError) as info:
        prepare(scenario)
    assert info.value.field == "controller.name" and "multi-rate" in info.value.detail


@pytest.mark.parametrize(
    ("values", "field"),
    [
        ({"coarse_rate": 3000.0}, "coarse_rate"),
        ({"coarse_rate": 100.0}, "coarse_rate"),
        ({"retry_pulse": 11.0}, "retry_pulse"),
        ({"retry_band": 0.0}, "retry_band"),
        ({"fine": {"ki": -1.0}}, "fine.ki"),
        ({"coarse": {"k": -5.0}}, "coarse.k"),
    ],
)
def test_parameter_errors_name_the_field(values: dict[str, Any], field: str) -> None:
    for name in ("mrzvb_pi", "split"):
        with pytest.raises(ValidationError) as info:
            CONTROLLERS["hybrid_xy"][name].params(**values)
        named = {".".join(str(p) for p in e["loc"]) for e in info.value.errors()}
        assert field in named or any(
            e["msg"].startswith(f"Value error, {field}:") for e in info.value.errors()
        )


MOVES = {"x step": (1e-3, 0.0), "diagonal": (1e-3, 0.5e-3)}
DURATION = 0.2  # s of stage time per move


@pytest.fixture(scope="module")
def moves() -> dict[tuple[str, str, str], MoveResult]:
    """Every move under both designs, and under each design's coarse and fine stage alone."""
    out = {}
    for name in ("mrzvb_pi", "split"):
        design = build_dual_stage(PLANT, name, CONTROLLERS["hybrid_xy"][name].params())
        for stage, variant in (
            ("both", design),
            ("coarse", alone(design, "coarse")),
            ("fine", alone(design, "fine")),
        ):
            for label, target in MOVES.items():
                out[name, stage, label] = move(PLANT, variant, target, DURATION)
    return out


@pytest.mark.parametrize("name", ["mrzvb_pi", "split"])
@pytest.mark.parametrize("label", list(MOVES))
def test_both_stages_end_within_5_nm_settle_into_10_nm_in_100_ms_and_keep_the_fine_range(
    moves: dict[tuple[str, str, str], MoveResult], name: str, label: str
) -> None:
    result = moves[name, "both", label]
    assert not result.block.tripped
    for axis in range(2):
        assert abs(result.final_error[axis]) <= 5e-9
        settled = result.settling_time[axis]
        assert settled is not None and settled < 0.1
        assert abs(result.fine_at_rest[axis]) <= 0.8
    # the coarse stage rested outside the band and was retried on the axis that moved 1 mm
    assert result.retries[0] >= 1
    out = result.block.outputs
    assert np.allclose(out["position_x"], out["coarse_x"] + out["fine_x"], rtol=0.0, atol=1e-18)


@pytest.mark.parametrize("name", ["mrzvb_pi", "split"])
@pytest.mark.parametrize("label", list(MOVES))
def test_the_solenoid_alone_is_micrometre_class_and_the_piezo_alone_range_limited(
    moves: dict[tuple[str, str, str], MoveResult], name: str, label: str
) -> None:
    target = MOVES[label]
    coarse, fine = moves[name, "coarse", label], moves[name, "fine", label]
    moved = [axis for axis in range(2) if target[axis] != 0.0]
    for axis in moved:
        # the retried solenoid ends within a few micrometres, never within the 10 nm band
        assert 0.5e-6 < abs(coarse.final_error[axis]) < 10e-6 and coarse.settling_time[axis] is None
        assert np.all(coarse.block.control[:, 4 + axis] == 0.0)  # the piezo undriven
        # the piezo alone stops at its stroke: the rest of the move is missing
        assert fine.final_error[axis] == pytest.approx(target[axis] - STROKE, rel=1e-3)


def test_a_monte_carlo_over_friction_counts_how_often_each_case_occurs() -> None:
    spec = CONTROLLERS["hybrid_xy"]["mrzvb_pi"]
    draws = friction_monte_carlo(PARAMS, "mrzvb_pi", spec.params(), draws=200, seed=13, duration=0.2)
    counts = tally(draws)
    assert sum(counts.values()) == 200
    residuals = np.array([d.stuck_residual for d in draws])
    fc, fs = np.array([d.coulomb for d in draws]), np.array([d.static for d in draws])
    assert fc.min() >= 0.5 and fc.max() <= 1.6 and np.all(fc <= fs) and np.all(fs <= fc + 0.8)
    # without retries, friction leaves the coarse stage farther from the target than the fine stroke in
    # most draws
    assert np.mean(np.abs(residuals) > STROKE) > 0.5
    # the fine stage alone never holds a draw whose coarse stage rests beyond 80 % of its range
    for d in draws:
        if abs(d.stuck_residual) > 0.8 * STROKE:
            assert not d.fine_alone_holds
    # the retries recover at least 95 % of them
    assert counts["not recovered"] <= 10
    assert (
        counts["stuck outside, recovered by retries"]
        >= 0.95 * sum(not d.fine_alone_holds for d in draws) - 1e-9
    )
