"""The block loop: block-split invariance, live switching and retuning, trips."""

from __future__ import annotations

import numpy as np
import pytest

from simulation.loop import Loop, Measurement
from tests.simulation.helpers import make


def test_blocks_of_any_size_give_the_same_trace() -> None:
    plant, ctrl = make("dual_solenoid", "mrzvb")
    r = np.full(3000, 0.3e-3)
    whole = Loop(plant, ctrl, 10_000, -0.65e-3).run(r)
    loop = Loop(plant, ctrl, 10_000, -0.65e-3)
    parts = [loop.run(r[a:b]) for a, b in [(0, 1), (1, 100), (100, 1777), (1777, 3000)]]
    assert np.array_equal(np.concatenate([p.position for p in parts]), whole.position)
    assert np.array_equal(np.concatenate([p.t for p in parts]), whole.t)
    assert np.array_equal(np.concatenate([p.command for p in parts]), whole.command)


def test_a_restored_loop_runs_its_block_again_exactly() -> None:
    plant, ctrl = make("dual_solenoid", "mrzvb")  # a shaper, a reference model, integrators, friction
    loop = Loop(plant, ctrl, 10_000, -0.65e-3, Measurement(bandwidth=2e3, noise_std=1e-6, seed=3))
    loop.run(np.full(700, 0.3e-3))
    saved = loop.save()
    first = loop.run(np.full(450, 0.5e-3))
    loop.hold(np.zeros(2))  # what a trip does after the block: restored too
    loop.run(np.full(50, 0.5e-3))
    loop.restore(saved)
    again = loop.run(np.full(450, 0.5e-3))
    for name in ("t", "command", "position", "measured", "model_position", "control"):
        assert np.array_equal(getattr(again, name), getattr(first, name)), name
    assert loop.design.name == "mrzvb" and loop.samples == 1150


def test_switch_controller_between_samples_keeps_the_plant_state() -> None:
    plant, balance = make("dual_solenoid", "balance")
    _, mrzvb = make("dual_solenoid", "mrzvb")
    loop = Loop(plant, balance, 10_000, -0.65e-3)
    measured = loop.run(np.full(1500, 0.3e-3)).measured[-1]
    x_before = loop.x.copy()
    loop.switch(mrzvb)
    assert np.array_equal(loop.x, x_before)
    block = loop.run(np.full(3000, 0.3e-3))
    assert loop.design.name == "mrzvb"
    # the new reference model starts from the last measured position, not from zero
    assert block.model_position is not None
    assert block.model_position[0] == pytest.approx(measured, abs=1e-12)
    assert not block.tripped


def test_switch_to_an_integrating_controller_is_bumpless() -> None:
    plant, p_ctrl = make("piezo_cruciform", "p")
    _, pi_ctrl = make("piezo_cruciform", "pi")
    loop = Loop(plant, p_ctrl, 1e6)
    before = loop.run(np.full(20_000, 1e-6))
    loop.switch(pi_ctrl)
    after = loop.run(np.full(10, 1e-6))
    # the integrator is preset so the output continues where it was (no bump)
    assert after.control[0, 0] == pytest.approx(before.control[-1, 0], rel=1e-3, abs=1e-12)


def test_retune_takes_effect_at_the_next_sample_and_keeps_integrators() -> None:
    plant, ctrl = make("piezo_cruciform", "pi", controller_params={"kp": 0.3, "ki": 333.0})
    _, retuned = make("piezo_cruciform", "pi", controller_params={"kp": 0.1, "ki": 333.0})
    loop = Loop(plant, ctrl, 1e6)
    loop.run(np.full(5000, 1e-6))
    integrator = loop._cs.copy()
    loop.retune(retuned)
    assert np.array_equal(loop._cs, integrator)
    block = loop.run(np.full(1, 1e-6))
    e = 1e-6 - block.measured[0]
    expected = 0.1 * e + 333.0 * (integrator[0] + 1e-6 * e)
    assert block.control[0, 0] == pytest.approx(expected, rel=1e-6)


def test_nonfinite_state_trips_at_that_sample_and_latches() -> None:
    plant, ctrl = make("piezo_cruciform", "p")
    loop = Loop(plant, ctrl, 10_000, limit=1e-3)  # the P loop is unstable at 10 kHz (|z| = 1.015)
    block = loop.run(np.full(20_000, 1e-6))
    assert block.tripped and 0 < len(block.t) < 20_000
    assert np.all(np.isfinite(block.position)) and np.max(np.abs(block.position)) <= 1e-3
    assert len(loop.run(np.full(10, 1e-6)).t) == 0


def test_measurement_noise_is_reproducible_and_quantised() -> None:
    plant, ctrl = make("piezo_cruciform", "zvp")
    sensor = Measurement(bandwidth=1000.0, noise_std=0.5e-9, resolution=1e-9, seed=7)
    a = Loop(plant, ctrl, 1e5, measurement=sensor).run(np.full(2000, 1e-6))
    b = Loop(plant, ctrl, 1e5, measurement=sensor).run(np.full(2000, 1e-6))
    assert np.array_equal(a.measured, b.measured)
    assert np.allclose(a.measured / 1e-9, np.round(a.measured / 1e-9), atol=1e-6)


def test_an_integer_initial_position_is_a_position_in_metres() -> None:
    plant, ctrl = make("dual_solenoid", "mrzvb")
    as_int = Loop(plant, ctrl, 10_000, 0).run(np.full(500, 0.3e-3))
    as_float = Loop(plant, ctrl, 10_000, 0.0).run(np.full(500, 0.3e-3))
    assert np.array_equal(as_int.measured, as_float.measured) and as_int.measured[-1] > 0.1e-3
