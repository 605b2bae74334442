"""simulation.compiled: a design compiled for one sample rate, as the loop, the analysis and the hardware
run it."""

from __future__ import annotations

import numpy as np
import pytest

from simulation import kernel
from simulation.compiled import ControllerImage, discretize, kernel_vector, zoh
from tests.simulation.helpers import make


def test_zoh_of_several_inputs_is_that_of_each_input() -> None:
    a = np.array([[0.0, 1.0], [-4.0e4, -40.0]])
    b = np.array([[0.0, 1.0], [4.0e4, -2.0]])
    ad, bd = zoh(a, b, 1e-4)
    for j in range(2):
        ad_j, bd_j = zoh(a, b[:, j], 1e-4)
        assert np.allclose(ad_j, ad, rtol=1e-13, atol=0) and bd_j.shape == (2,)
        assert np.allclose(bd_j, bd[:, j], rtol=1e-13, atol=0)
    # x' = -x + u from rest under u = 1 for 1 s: 1 - e^-1
    assert zoh(np.array([[-1.0]]), np.array([1.0]), 1.0)[1][0] == pytest.approx(1 - np.exp(-1), rel=1e-14)


def test_compiled_design_carries_its_sample_period_and_discrete_reference_model() -> None:
    _, design = make("piezo_cruciform", "mrzv", controller_params={"k_mi": 30.0})
    image = ControllerImage.from_design(design, 10_000.0)
    assert image.cp[kernel.TS] == 1e-4 and design.cp[kernel.TS] == 0.0  # the design is not changed
    assert np.array_equal(image.cp, kernel_vector(design, 1e-4))
    assert design.reference is not None
    ad, bd = discretize(design.reference, 1e-4)
    assert np.array_equal(image.ad, ad) and np.array_equal(image.bd, bd) and image.order == ad.shape[0]
    # at rest the discrete and the continuous reference models agree (ZOH keeps the equilibrium), to the
    # precision of solving with I - A_d, which is ill-conditioned
    rest = image.rest_state(2e-6)
    assert np.allclose(rest, design.reference.rest_state(2e-6), rtol=1e-9, atol=1e-12 * 2e-6)
    assert float(image.cm @ rest) == pytest.approx(2e-6, rel=1e-12)
