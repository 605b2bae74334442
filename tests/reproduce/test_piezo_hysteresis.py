"""Figures 7.19/7.20: the Bouc-Wen fitted to Table 7.7's 2-mode ZV steady states, and what it predicts."""

from __future__ import annotations

import numpy as np
import pytest

from reproduce import piezo_hysteresis as ph
from reproduce.chapter7 import PZ_SETPOINTS
from reproduce.report import Context


@pytest.fixture(scope="module")
def fitted(tmp_path_factory: pytest.TempPathFactory) -> tuple[ph.HysteresisFit, ph.SteadyStates]:
    ctx = Context(out=tmp_path_factory.mktemp("hysteresis"), quick=True)
    f = ph.fit(ctx)
    return f, ph.steady_states(ctx, f.alpha, f.beta, PZ_SETPOINTS)


def test_the_fit_meets_the_two_zv_ratios_it_is_fitted_on(
    fitted: tuple[ph.HysteresisFit, ph.SteadyStates],
) -> None:
    f, ss = fitted
    assert 0.0 < f.alpha < 0.95 and 1e4 < f.beta < 1e8
    assert max(abs(r) for r in f.residuals) < 1e-4
    assert ph.relative(ss.ratios["2-mode ZV"], PZ_SETPOINTS) == pytest.approx(
        ph.thesis_relative("2-mode ZV"), abs=1e-4
    )


def test_without_hysteresis_the_zv_steady_state_is_linear_in_the_set_point() -> None:
    linear = {"hysteresis": False}
    ratios = [ph.steady(ph.ZV, sp, linear) / sp for sp in (0.5e-6, 1e-6)]
    assert ratios[0] == pytest.approx(ratios[1], rel=1e-4)


def test_mrzv_removes_the_set_point_dependence_the_hysteresis_gives_the_zv(
    fitted: tuple[ph.HysteresisFit, ph.SteadyStates],
) -> None:
    _, ss = fitted
    spread = {k: float(np.ptp(ph.relative(v, PZ_SETPOINTS))) for k, v in ss.ratios.items()}
    zv, mrzv = spread["2-mode ZV"], spread["MRZV"]
    assert zv > 0.05 and mrzv < 0.01 * zv
    # the open loop, with no feedback at all, keeps a set-point dependence of the same order as the ZV's
    assert spread["open loop"] > 0.5 * zv


def test_the_open_loop_loop_falls_above_its_rise_and_widens_with_the_drive(
    fitted: tuple[ph.HysteresisFit, ph.SteadyStates],
) -> None:
    f, _ = fitted
    loops = [ph.open_loop(f.alpha, f.beta, a) for a in (0.5e-6, 1e-6, 1.2e-6)]
    assert all(loop.width > 0.01 for loop in loops)
    assert loops[0].width < loops[1].width < loops[2].width
