"""Filter stages in series with a controller's output: biquads, the kernel's cascade, the loop and the
linear analysis that include them."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
import scipy.signal

from simulation import kernel
from simulation.analysis import closed_loop, stability
from simulation.catalog import ScenarioError
from simulation.compiled import ControllerImage
from simulation.filters import FilterStage
from simulation.identify.experiment import input_direction
from simulation.identify.margins import margins
from simulation.identify.predict import predict
from simulation.identify.sampled import controller_response, plant_response
from simulation.loop import Loop
from simulation.multirate import Channel, MultiRateLoop
from simulation.scenario import prepare
from tests.simulation.helpers import make

RATE = 10_000.0
STAGES = [
    {"kind": "notch", "frequency": 500.0, "depth": 25.0, "damping": 0.1},
    {"kind": "low_pass", "frequency": 1200.0, "damping": 0.5},
    {"kind": "lead_lag", "zero": 80.0, "pole": 400.0},
]
PIEZO_MODE_HZ = 1569.77  # the lightly damped mode (zeta 0.0053) of the piezo plant's linear model


def _notch(depth: float = 30.0, damping: float = 0.1) -> dict[str, Any]:
    return {"kind": "notch", "frequency": PIEZO_MODE_HZ, "depth": depth, "damping": damping}


@pytest.mark.parametrize("stage", STAGES, ids=[s["kind"] for s in STAGES])
def test_each_biquad_is_the_prewarped_bilinear_transform_of_its_prototype(stage: dict[str, Any]) -> None:
    s = FilterStage(**stage)
    num, den, w0 = s.prototype()
    k = w0 / math.tan(w0 / (2 * RATE))
    b, a = scipy.signal.bilinear(np.trim_zeros(num, "f"), np.trim_zeros(den, "f"), fs=k / 2)
    f = np.geomspace(1.0, 0.49 * RATE, 400)
    _, ours = scipy.signal.sosfreqz(
        np.concatenate([s.biquad(RATE)[:3], [1.0], s.biquad(RATE)[3:]]), f, fs=RATE
    )
    _, theirs = scipy.signal.freqz(b, a, f, fs=RATE)
    assert np.max(np.abs(ours - theirs)) < 1e-9
    _, at_w0 = scipy.signal.sosfreqz(
        np.r_[s.biquad(RATE)[:3], 1.0, s.biquad(RATE)[3:]], [w0 / (2 * math.pi)], fs=RATE
    )
    analog = np.polyval(num, 1j * w0) / np.polyval(den, 1j * w0)
    assert abs(at_w0[0] - analog) < 1e-9  # prewarped: exact at the stage's frequency
    assert abs(np.sum(s.biquad(RATE)[:3]) / (1 + np.sum(s.biquad(RATE)[3:])) - 1.0) < 1e-12  # unit DC gain


def test_the_kernel_runs_the_cascade_as_scipy_filters_its_sections() -> None:
    _, design = make("friction_oscillator", "open_loop", controller_params={"filters": STAGES})
    image = ControllerImage.from_design(design, RATE)
    assert image.stages == 3 and image.sos.shape == (3, 6)
    n = 1 << 14
    x = np.zeros(n)
    x[0] = 1.0
    cs, u = np.zeros(kernel.state_size(image.kind, image.stages)), np.zeros(1)
    lo, hi = np.full(1, -np.inf), np.full(1, np.inf)
    h = np.empty(n)
    for i in range(n):
        kernel.controller_step(image.kind, image.cp, cs, x[i], 0.0, 0.0, lo, hi, u)
        h[i] = u[0]
    assert np.max(np.abs(h - scipy.signal.sosfilt(image.sos, x))) < 1e-12
    f = np.fft.rfftfreq(n, 1 / RATE)[1:-1]
    _, expected = scipy.signal.sosfreqz(image.sos, f, fs=RATE)
    assert np.max(np.abs(np.fft.rfft(h)[1:-1] - expected)) < 1e-9


def test_a_notch_in_the_loop_attenuates_a_sinusoid_at_its_frequency_by_its_depth() -> None:
    f0, depth = 200.0, 20.0
    notch = {"kind": "notch", "frequency": f0, "depth": depth, "damping": 0.1}
    plant, design = make("friction_oscillator", "open_loop", controller_params={"filters": [notch]})
    loop = Loop(plant, design, RATE)
    t = np.arange(int(0.6 * RATE)) / RATE
    r = 1e-3 * np.sin(2 * np.pi * f0 * t)
    block = loop.run(r)
    tail = slice(int(0.4 * RATE), None)  # 40 periods, after the notch's poles (tau 8 ms) have settled
    basis = np.column_stack([np.sin(2 * np.pi * f0 * t[tail]), np.cos(2 * np.pi * f0 * t[tail])])
    coef = np.linalg.lstsq(basis, block.control[tail, 0], rcond=None)[0]
    assert abs(20 * np.log10(np.hypot(*coef) / 1e-3) + depth) < 1e-6
    assert np.array_equal(block.internals[:, kernel.CS_RAW], block.command)  # u = r before the filter
    assert np.array_equal(block.internals[:, kernel.CS_FILTERED], block.control[:, 0])


@pytest.mark.parametrize(
    ("stages", "field"),
    [
        ([{"kind": "notch", "frequency": 5000.0}], "controller.params.filters.0.frequency"),
        (
            [STAGES[0], {"kind": "lead_lag", "zero": 100.0, "pole": 6000.0}],
            "controller.params.filters.1.pole",
        ),
        ([{"kind": "notch"}], "controller.params.filters.0.frequency"),
        ([{"kind": "low_pass", "frequency": 100.0, "depth": 3.0}], "controller.params.filters.0.depth"),
        ([{"kind": "band_stop", "frequency": 100.0}], "controller.params.filters.0.kind"),
        ([STAGES[0]] * 5, "controller.params.filters"),
    ],
)
def test_bad_stages_are_refused_naming_the_field(stages: list[dict[str, Any]], field: str) -> None:
    scenario = {
        "plant": {"model": "piezo_cruciform"},
        "controller": {"name": "p", "params": {"filters": stages}},
        "setpoint": 1e-6,
        "duration": 0.01,
        "sample_rate": RATE,
    }
    with pytest.raises(ScenarioError) as e:
        prepare(scenario)
    assert e.value.field == field


def test_a_relay_refuses_filters_naming_them() -> None:
    scenario = {
        "plant": {"model": "dual_solenoid"},
        "controller": {"name": "on_off", "params": {"filters": [STAGES[1]]}},
        "setpoint": 1e-4,
        "duration": 0.01,
    }
    with pytest.raises(ScenarioError) as e:
        prepare(scenario)
    assert e.value.field == "controller.params.filters" and "relay" in e.value.detail


def test_a_notch_at_the_piezo_mode_makes_the_sampled_loop_stable_and_the_check_says_so() -> None:
    """The P loop (5.3) at 10 kHz is unstable when sampled (the 1.57 kHz mode); a notch on it stabilises
    it. The check and the simulated loop agree, each way."""
    plant, bare = make("piezo_cruciform", "p")
    _, notched = make("piezo_cruciform", "p", controller_params={"filters": [_notch()]})
    before, after = stability(closed_loop(plant, bare, RATE)), stability(closed_loop(plant, notched, RATE))
    assert not before["sampled_stable"] and after["sampled_stable"]
    for design, stable in ((bare, False), (notched, True)):
        block = Loop(plant, design, RATE, limit=1e-3).run(np.full(int(0.5 * RATE), 1e-6))
        late = np.abs(block.position[-500:] - block.position[-1]).max() if not block.tripped else np.inf
        assert (late < 1e-9) == stable


def test_the_predicted_margins_include_the_filter_as_the_exact_discrete_loop_says() -> None:
    plant, bare = make("piezo_cruciform", "p")
    _, notched = make("piezo_cruciform", "p", controller_params={"filters": [_notch()]})
    f = np.geomspace(10.0, 0.499 * RATE, 3000)
    direction = input_direction(plant)
    measured = plant_response(plant, bare, RATE, direction, f)
    sos = ControllerImage.from_design(notched, RATE).sos
    _, notch = scipy.signal.sosfreqz(sos, f, fs=RATE)
    exact = measured * controller_response(plant, bare, RATE, direction, f).feedback * notch
    predicted = predict(f, measured, plant, notched, RATE)
    assert np.max(np.abs(predicted.loop_gain - exact)) < 1e-9 * np.max(np.abs(exact))
    bare_margins = predict(f, measured, plant, bare, RATE).margins
    for name, value in vars(margins(f, exact)).items():
        assert getattr(predicted.margins, name) == pytest.approx(value, rel=1e-9)
    assert bare_margins.gain_margin_db is not None and bare_margins.gain_margin_db < 0  # unstable
    assert predicted.margins.gain_margin_db is not None and predicted.margins.gain_margin_db > 6


def test_a_low_pass_too_low_destabilises_a_stable_loop_and_the_check_catches_it() -> None:
    plant, stable = make("piezo_cruciform", "p", controller_params={"filters": [_notch()]})
    slow = {"kind": "low_pass", "frequency": 300.0, "damping": 0.1}
    _, lagged = make("piezo_cruciform", "p", controller_params={"filters": [_notch(), slow]})
    assert stability(closed_loop(plant, stable, RATE))["sampled_stable"]
    check = stability(closed_loop(plant, lagged, RATE))
    assert not check["sampled_stable"] and not check["continuous_stable"]
    assert Loop(plant, lagged, RATE, limit=1e-3).run(np.full(int(0.5 * RATE), 1e-6)).tripped


@pytest.mark.parametrize(
    ("plant_name", "controller"), [("piezo_cruciform", "p"), ("dual_solenoid", "balance")]
)
def test_the_continuous_loop_carries_the_analog_prototypes(plant_name: str, controller: str) -> None:
    """At 1 MHz the sampled loop's poles approach the continuous loop's, filters included (on u, and on
    the balance law's differential drive k e)."""
    plant, design = make(plant_name, controller, controller_params={"filters": STAGES})
    loop = closed_loop(plant, design, 1e6)
    _, bare = make(plant_name, controller)
    assert loop.continuous.a.shape[0] == closed_loop(plant, bare, 1e6).continuous.a.shape[0] + 5  # 2 + 2 + 1
    continuous = np.linalg.eigvals(loop.continuous.a)
    sampled = np.log(np.linalg.eigvals(loop.a_d).astype(complex)) * 1e6
    for p in continuous:
        assert np.min(np.abs(sampled - p)) < 0.01 * abs(p)


def test_a_restored_loop_with_filters_runs_its_block_again_bit_for_bit() -> None:
    plant, design = make("piezo_cruciform", "pi", controller_params={"filters": STAGES})
    loop = Loop(plant, design, RATE)
    loop.run(np.full(700, 1e-6))
    saved = loop.save()
    first = loop.run(np.full(900, 2e-6))
    _, other = make("piezo_cruciform", "pi", controller_params={"filters": STAGES[:1]})
    loop.retune(other)
    loop.run(np.full(50, 0.0))
    loop.restore(saved)
    again = loop.run(np.full(900, 2e-6))
    for name in ("position", "control", "internals", "measured"):
        assert np.array_equal(getattr(first, name), getattr(again, name))


def test_a_retune_at_rest_is_bumpless_and_unchanged_filters_keep_their_state() -> None:
    plant, design = make("piezo_cruciform", "p", controller_params={"filters": [_notch()]})
    loop = Loop(plant, design, RATE)
    loop.run(np.full(int(0.5 * RATE), 1e-6))
    u_rest = loop.outputs
    moved = {**_notch(), "frequency": 1500.0, "depth": 10.0}
    _, retuned = make("piezo_cruciform", "p", controller_params={"filters": [moved]})
    loop.retune(retuned)
    after = loop.run(np.full(10, 1e-6)).control[:, 0]
    assert np.max(np.abs(after - u_rest[0])) < 1e-9 * abs(u_rest[0])  # the new notch starts at rest
    loop.run(np.full(300, 2e-6))  # moving: the filter states are not at rest
    cs = loop._cs.copy()
    _, gains = make("piezo_cruciform", "p", controller_params={"kp": 0.28, "filters": [moved]})
    loop.retune(gains)
    assert np.array_equal(loop._cs, cs)  # same stages: integrators and filter states kept


def test_a_switch_to_an_integrating_controller_with_filters_is_bumpless() -> None:
    plant, design = make("piezo_cruciform", "p", controller_params={"filters": [_notch()]})
    loop = Loop(plant, design, RATE)
    loop.run(np.full(int(0.5 * RATE), 1e-6))
    u_rest = loop.outputs[0]
    _, pi = make("piezo_cruciform", "pi", controller_params={"filters": [STAGES[2], _notch(20.0)]})
    loop.switch(pi)
    block = loop.run(np.full(5, 1e-6))
    assert abs(block.control[0, 0] - u_rest) < 1e-9 * abs(u_rest)  # then PI removes P's static error
    assert block.internals[0, kernel.CS_IE] != 0.0  # the integrator carries the output


@pytest.mark.parametrize(
    ("plant_name", "controller", "params", "step"),
    [
        ("dual_solenoid", "balance", {"filters": [{"kind": "low_pass", "frequency": 800.0}]}, 0.5e-3),
        ("piezo_cruciform", "p", {"filters": [_notch(), STAGES[2]]}, 1e-6),
    ],
)
def test_the_multi_rate_kernel_runs_the_same_filters(
    plant_name: str, controller: str, params: dict[str, Any], step: float
) -> None:
    plant, design = make(plant_name, controller, controller_params=params)
    single = Loop(plant, design, RATE)
    u0 = single.outputs
    block = single.run(np.full(2000, step))
    loop = MultiRateLoop(plant, [Channel(design, "position", 0)], RATE, plant.rest_state(0.0, u0), u0)
    multi = loop.run(np.full((2000, 1), step))
    # to rounding: the single-rate loop's sensor low-pass (alpha = 1) rounds the reading to an ulp
    np.testing.assert_allclose(multi.control, block.control, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(multi.outputs["position"], block.position, rtol=1e-12, atol=1e-21)
