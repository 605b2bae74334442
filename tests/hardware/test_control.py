"""The hardware's discrete controller (the station's and the target emulator's) runs the loop's law."""

from __future__ import annotations

import numpy as np

from hardware.control import DiscreteController
from simulation.compiled import ControllerImage
from simulation.loop import Loop
from tests.simulation.helpers import make

RATE = 10_000.0
STAGES = [
    {"kind": "notch", "frequency": 1582.6, "depth": 20.0},
    {"kind": "lead_lag", "zero": 1e3, "pole": 2e3},
]


def test_the_discrete_controller_runs_the_filter_stages_as_the_loop_does() -> None:
    plant, design = make("piezo_cruciform", "mrzv", {"zeta_2": 0.05}, {"filters": STAGES})
    block = Loop(plant, design, RATE).run(np.full(800, 1e-6))
    image = ControllerImage.from_design(design, RATE)
    ctrl = DiscreteController(image, RATE, plant.input_low, plant.input_high)
    ctrl.reset(0.0, 0.0)
    command = ctrl.command(np.full(800, 1e-6))
    u = np.array([ctrl.step(c, y)[0] for c, y in zip(command, block.measured, strict=True)])
    # to rounding: the reference model's update sums in another order (numpy's matrix product)
    np.testing.assert_allclose(u, block.control[:, 0], rtol=1e-9, atol=1e-18)
    assert np.any(block.internals[:, 3] != block.internals[:, 2])  # the stages shaped the output
