"""Figures 7.19/7.20: the Bouc-Wen fitted to Table 7.7's 2-mode ZV steady states, and what it predicts."""

from __future__ import annotations

import io
import json
from contextlib import redirect_stdout

import numpy as np
import pytest

from reproduce import fit_hysteresis
from reproduce import piezo_hysteresis as ph
from reproduce.chapter7 import PZ_SETPOINTS, THESIS_77
from reproduce.report import Context


@pytest.fixture(scope="module")
def fitted(tmp_path_factory: pytest.TempPathFactory) -> tuple[ph.HysteresisFit, ph.SteadyStates]:
    """The fit as its command prints it, and the steps at Table 7.7's set points with it."""
    out = io.StringIO()
    with redirect_stdout(out):
        assert fit_hysteresis.main([]) == 0
    printed = json.loads(out.getvalue())
    f = ph.HysteresisFit(**{**printed, "residuals": tuple(printed["residuals"])})
    ctx = Context(out=tmp_path_factory.mktemp("hysteresis"), quick=True)
    return f, ph.steady_states(ctx, f.alpha, f.beta, PZ_SETPOINTS)


def test_the_fit_meets_the_three_zv_steady_states_it_is_fitted_on(
    fitted: tuple[ph.HysteresisFit, ph.SteadyStates],
) -> None:
    f, ss = fitted
    assert 0.0 < f.alpha < 0.95 and 1e4 < f.beta < 1e8
    # three measured steady states, two parameters: met to 0.2 % of the set point (the measured spread is 8 %)
    assert len(f.residuals) == 3 and max(abs(r) for r in f.residuals) < 2e-3
    measured = [ph.thesis_ratio("2-mode ZV", sp * 1e6) for sp in PZ_SETPOINTS]
    assert ss.ratios("2-mode ZV") == pytest.approx(measured, abs=2e-3)


def test_the_fitted_hysteresis_predicts_the_zv_rmse_the_linear_model_misses(
    fitted: tuple[ph.HysteresisFit, ph.SteadyStates],
) -> None:
    """Table 7.7's 2-mode ZV RMSE was not fitted: within 40 % with the hysteresis, 2-5 times off without."""
    _, ss = fitted
    for i, sp in enumerate(PZ_SETPOINTS):
        measured = THESIS_77[round(sp * 1e6, 2), "2-mode ZV"][0] * 1e-6
        hyst, lin = (ss.runs["2-mode ZV", on][i].metrics for on in (True, False))
        assert hyst is not None and lin is not None
        assert abs(hyst.rmse / measured - 1) < 0.4 and lin.rmse > 2 * measured


def test_without_hysteresis_the_zv_steady_state_is_linear_in_the_set_point(
    fitted: tuple[ph.HysteresisFit, ph.SteadyStates],
) -> None:
    _, ss = fitted
    ratios = ss.ratios("2-mode ZV", hysteresis=False)
    assert max(ratios) - min(ratios) < 1e-4


def test_mrzv_removes_the_set_point_dependence_the_hysteresis_gives_the_zv(
    fitted: tuple[ph.HysteresisFit, ph.SteadyStates],
) -> None:
    _, ss = fitted
    spread = {k: float(np.ptp(ph.relative(ss.ratios(k), PZ_SETPOINTS))) for k in ("2-mode ZV", "MRZV")}
    spread["open loop"] = float(np.ptp(ph.relative(ss.open_loop, PZ_SETPOINTS)))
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
