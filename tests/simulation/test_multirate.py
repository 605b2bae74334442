"""The multi-rate loop: channels at their own rates in one compiled kernel."""

from __future__ import annotations

import numpy as np
import pytest

from simulation.controllers import CONTROLLERS, build_controller
from simulation.loop import Loop, Measurement
from simulation.multirate import Channel, MultiRateLoop
from simulation.plants import build_plant
from simulation.plants import hybrid_xy as hx
from simulation.plants.piezo_cruciform import PiezoCruciformParams
from tests.simulation.helpers import make

BALANCE_REST = np.array([4.0, 4.0])  # V: the balance law's outputs at rest at x = 0


@pytest.mark.parametrize(
    ("plant_name", "controller", "rate", "step"),
    [
        ("dual_solenoid", "balance", 10_000, 0.5e-3),
        ("dual_solenoid", "mrzvb", 10_000, 0.95e-3),
        ("dual_solenoid", "zvb", 10_000, 0.95e-3),
        ("piezo_cruciform", "mrzv", 1_000_000, 1e-6),
    ],
)
def test_one_channel_at_the_base_rate_is_the_single_rate_loop_bit_for_bit(
    plant_name: str, controller: str, rate: float, step: float
) -> None:
    plant, design = make(plant_name, controller)
    single = Loop(plant, design, rate)
    u0 = single.outputs
    block = single.run(np.full(3000, step))
    loop = MultiRateLoop(plant, [Channel(design, "position", 0)], rate, plant.rest_state(0.0, u0), u0)
    multi = loop.run(np.full((3000, 1), step))
    assert np.array_equal(multi.outputs["position"], block.position)
    assert np.array_equal(multi.control, block.control)
    if block.model_position is not None:
        assert np.array_equal(multi.model_position[:, 0], block.model_position)


def test_blocks_of_any_size_keep_each_channels_phase() -> None:
    plant, design = make("dual_solenoid", "mrzvb")

    def fresh() -> MultiRateLoop:
        x0 = plant.rest_state(0.0, BALANCE_REST)
        return MultiRateLoop(plant, [Channel(design, "position", 0, every=3)], 10_000, x0, BALANCE_REST)

    whole = fresh().run(np.full((1000, 1), 0.5e-3))
    loop = fresh()
    parts = [loop.run(np.full((k, 1), 0.5e-3)) for k in (7, 100, 1, 892)]
    assert np.array_equal(np.concatenate([b.outputs["position"] for b in parts]), whole.outputs["position"])
    assert np.array_equal(np.concatenate([b.control for b in parts]), whole.control)


def test_hybrid_coarse_at_1_khz_and_fine_at_10_khz() -> None:
    fine = PiezoCruciformParams(zeta_2=0.05, gain_1=0.7692, gain_2=0.2309)  # the piezo-x rig's (5.4)
    params = hx.HybridXYParams(fine_x=fine, fine_y=fine)
    plant = build_plant("hybrid_xy", params)
    solenoid, piezo = build_plant("dual_solenoid", params.coarse_x), build_plant("piezo_cruciform", fine)
    balance = build_controller(solenoid, "balance", CONTROLLERS["dual_solenoid"]["balance"].params())
    pi = build_controller(piezo, "pi", CONTROLLERS["piezo_cruciform"]["pi"].params())
    u0 = np.array([4.0, 4.0, 0.0, 0.0, 0.0, 0.0])
    channels = [Channel(balance, "coarse_x", 0, every=10), Channel(pi, "fine_x", 4)]
    loop = MultiRateLoop(plant, channels, 10_000, hx.rest_xy(params, (0.0, 0.0), u0), u0)
    r = np.tile([0.5e-3, 2e-6], (5000, 1))
    block = loop.run(r)
    assert not block.tripped and set(block.outputs) == set(hx.OUTPUTS)
    n = np.arange(5000)
    # the coils are held for 10 base samples (1 kHz), the piezo drive changes at any sample (10 kHz)
    assert np.array_equal(block.control[:, :2], block.control[10 * (n // 10), :2])
    assert np.count_nonzero(np.diff(block.control[:, 4])[n[1:] % 10 != 0]) > 1000
    assert np.all(block.control[:, [2, 3, 5]] == 0.0)  # inputs no channel drives stay as they were
    out = block.outputs
    assert out["coarse_x"][-1] == pytest.approx(0.5e-3, abs=0.1e-3)  # the balance law's friction error
    # the PI loop holds the fine stage at 2 um relative to its frame while the frame travels 0.5 mm
    assert out["fine_x"][-1] == pytest.approx(2e-6, abs=1e-12)
    assert np.allclose(out["position_x"], out["coarse_x"] + out["fine_x"], rtol=0.0, atol=1e-18)


def test_channel_errors_name_the_field() -> None:
    plant, design = make("dual_solenoid", "balance")
    x0 = plant.rest_state(0.0, BALANCE_REST)
    cases = [
        ([Channel(design, "fine_x", 0)], "channels.0.measure"),
        ([Channel(design, "position", 0, every=0)], "channels.0.every"),
        ([Channel(design, "position", 1)], "channels.0.first_input"),
        ([Channel(design, "position", 0), Channel(design, "position", 0)], "channels:"),
    ]
    for channels, field in cases:
        with pytest.raises(ValueError, match=f"^{field}"):
            MultiRateLoop(plant, channels, 10_000, x0)


def test_each_channel_reads_its_sensor_with_its_resolution_and_noise() -> None:
    plant, design = make("dual_solenoid", "balance")
    single = Loop(plant, design, 10_000, measurement=Measurement(resolution=6e-6))
    u0 = single.outputs
    noise = np.random.default_rng(9).normal(0.0, 0.5e-6, 2000)
    block = single.run(np.full(2000, 0.5e-3), noise=noise)
    channel = Channel(design, "position", 0, resolution=6e-6, noise_std=0.5e-6)
    loop = MultiRateLoop(plant, [channel], 10_000, plant.rest_state(0.0, u0), u0)
    multi = loop.run(np.full((2000, 1), 0.5e-3), noise=noise[:, None])
    assert np.array_equal(multi.control, block.control)
    assert np.array_equal(multi.outputs["position"], block.position)
    # drawn from the channel's own noise_std, reproducibly from the seed
    runs = [
        MultiRateLoop(plant, [channel], 10_000, plant.rest_state(0.0, u0), u0, seed=3).run(
            np.full((500, 1), 0.5e-3)
        )
        for _ in range(2)
    ]
    assert np.array_equal(runs[0].control, runs[1].control)
    assert not np.array_equal(runs[0].control, multi.control[:500])


@pytest.mark.parametrize("coarse", ["zvb", "mrzvb"])
def test_a_fine_loop_on_the_target_takes_the_coarse_residual_only_within_its_stroke(coarse: str) -> None:
    # a 1 mm step on x: the coarse law on the Fotonic's coarse_x, PI on the target (coarse + fine) at 10 kHz
    fine = PiezoCruciformParams(zeta_2=0.05, gain_1=0.7692, gain_2=0.2309)  # the piezo-x rig's (5.4)
    params = hx.HybridXYParams(fine_x=fine, fine_y=fine)
    plant = build_plant("hybrid_xy", params)
    solenoid, piezo = build_plant("dual_solenoid", params.coarse_x), build_plant("piezo_cruciform", fine)
    coarse_law = build_controller(solenoid, coarse, CONTROLLERS["dual_solenoid"][coarse].params())
    pi = build_controller(piezo, "pi", CONTROLLERS["piezo_cruciform"]["pi"].params())
    u0 = np.array([4.0, 4.0, 0.0, 0.0, 0.0, 0.0])
    x0 = hx.rest_xy(params, (-0.5e-3, 0.0), u0)
    channels = [Channel(coarse_law, "coarse_x", 0), Channel(pi, "position_x", 4)]
    out = MultiRateLoop(plant, channels, 10_000, x0, u0).run(np.full((5000, 2), 0.5e-3)).outputs
    residual = 0.5e-3 - out["coarse_x"][-1]  # where stick-slip left the coarse stage
    stroke = hx.fine_range(params)[0]  # 17.9 um with these gains
    error = out["position_x"] - 0.5e-3
    if coarse == "zvb":  # stuck 13 um short: inside the stroke, the fine stage takes it all
        assert 5e-6 < abs(residual) < stroke
        assert abs(error[-1]) < 1e-12 and out["fine_x"][-1] == pytest.approx(residual, abs=1e-12)
        assert np.all(np.abs(error[1000:]) < 10e-9)  # settled into +-10 nm within 100 ms
    else:  # stuck 21 um past: beyond the stroke, the fine stage saturates and the target misses
        assert abs(residual) > stroke
        assert out["fine_x"][-1] == pytest.approx(np.sign(residual) * stroke, rel=1e-6)
        assert error[-1] == pytest.approx(-(residual - np.sign(residual) * stroke), rel=1e-6)
