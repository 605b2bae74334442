"""Tests of simulation.tracking: synthetic runs with known answers; the hybrid stage following a raster."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from simulation import trajectories as tr
from simulation.controllers import CONTROLLERS, build_controller
from simulation.controllers.piezo import PiParams
from simulation.multirate import Channel, MultiRateLoop
from simulation.plants import build_plant
from simulation.plants import hybrid_xy as hx
from simulation.plants import piezo_cruciform as pz
from simulation.tracking import tracking_metrics

T = np.linspace(0.0, 1.0, 100_001)
TAU, E0, BAND, A = 0.05, 1e-6, 10e-9, 30e-9  # s, m, m, m


def synthetic() -> tuple[np.ndarray, np.ndarray]:
    """Set points held at (1, 2) um; x approaches by an exponential, y rings by A cos(2 pi 10 t)."""
    r = np.tile([1e-6, 2e-6], (T.size, 1))
    y = np.column_stack([r[:, 0] - E0 * np.exp(-T / TAU), r[:, 1] + A * np.cos(2 * math.pi * 10.0 * T)])
    return r, y


def test_known_answers_of_a_synthetic_run() -> None:
    r, y = synthetic()
    m = tracking_metrics(T, r, y, band=BAND, fine=0.25 * y)
    assert m.x.settling_time == pytest.approx(TAU * math.log(E0 / BAND), rel=1e-6)
    assert m.y.settling_time is None  # it rings beyond the band to the end
    assert m.x.final_error == pytest.approx(E0 * math.exp(-1.0 / TAU), rel=1e-9)
    assert m.y.final_error == pytest.approx(-A, rel=1e-12)
    assert m.y.rms_error == pytest.approx(A / math.sqrt(2), rel=1e-4)  # ten whole periods
    assert m.y.peak_error == pytest.approx(A, rel=1e-6)
    assert m.x.rms_error == pytest.approx(E0 * math.sqrt(TAU / 2 * (1 - math.exp(-2 / TAU))), rel=1e-3)
    assert m.x.peak_error == E0
    assert m.rms_error == pytest.approx(math.hypot(m.x.rms_error, m.y.rms_error), rel=1e-12)
    assert m.peak_error == pytest.approx(math.hypot(E0, A), rel=1e-12)  # at t = 0: both errors largest
    assert m.x.fine_share == pytest.approx(0.25) and m.y.fine_share == pytest.approx(0.25)
    assert m.active_samples == T.size and m.band == BAND


def test_the_active_part_leaves_the_turnarounds_out() -> None:
    r, y = synthetic()
    active = T >= 0.5  # x's approach left out: its error there is below 1 nm
    m = tracking_metrics(T, r, y, band=BAND, active=active)
    assert m.x.peak_error == pytest.approx(E0 * math.exp(-0.5 / TAU), rel=1e-9)
    assert m.y.rms_error == pytest.approx(A / math.sqrt(2), rel=1e-3)
    assert m.active_samples == np.count_nonzero(active)
    assert m.x.fine_share is None  # no fine trace given
    # settling is judged on the whole record, whatever is active
    assert m.x.settling_time == pytest.approx(TAU * math.log(E0 / BAND), rel=1e-6)


def test_bad_input_names_the_argument() -> None:
    r, y = synthetic()
    cases: list[tuple[dict[str, Any], str]] = [
        ({"band": 0.0}, "band"),
        ({"band": BAND, "active": np.zeros(T.size, dtype=bool)}, "active"),
        ({"band": BAND, "active": np.ones(3, dtype=bool)}, "active"),
        ({"band": BAND, "fine": y[:10]}, "fine"),
    ]
    for kwargs, field in cases:
        with pytest.raises(ValueError, match=f"^{field}:"):
            tracking_metrics(T, r, y, **kwargs)
    with pytest.raises(ValueError, match=r"^positions:"):
        tracking_metrics(T, r, y[:, :1], band=BAND)


def test_the_hybrid_stage_follows_a_small_raster_with_its_fine_stage() -> None:
    # per-axis channels of one multi-rate loop: the coarse MRZVB law on each Fotonic reading, a PI on each
    # axis's target position (coarse + fine) driving the piezo, all at 10 kHz
    fine = pz.PiezoCruciformParams(zeta_2=0.05, gain_1=0.7692, gain_2=0.2309)  # the piezo-x rig's (5.4)
    params = hx.HybridXYParams(fine_x=fine, fine_y=fine)
    plant = build_plant("hybrid_xy", params)
    solenoid, piezo = build_plant("dual_solenoid", params.coarse_x), build_plant("piezo_cruciform", fine)
    coarse = build_controller(solenoid, "mrzvb", CONTROLLERS["dual_solenoid"]["mrzvb"].params())
    pi_params = PiParams()
    pi = build_controller(piezo, "pi", pi_params)
    limits = tr.Limits(v_max=1e-3, a_max=0.1, j_max=100.0)
    spec = tr.RasterSpec(width=10e-6, height=2e-6, line_rate=20.0, lines=3, limits=limits)
    scan = tr.raster(spec, 10_000)
    hold = 400  # samples (40 ms) at the last set point after the scan
    r = np.vstack([scan.setpoints, np.tile(scan.setpoints[-1], (hold, 1))])
    active = np.concatenate([scan.active, np.zeros(hold, dtype=bool)])
    u0 = np.array([4.0, 4.0, 4.0, 4.0, 0.0, 0.0])
    x0 = hx.rest_xy(params, (r[0, 0], r[0, 1]), u0)
    channels = [
        Channel(coarse, "coarse_x", 0),
        Channel(coarse, "coarse_y", 2),
        Channel(pi, "position_x", 4),
        Channel(pi, "position_y", 5),
    ]
    block = MultiRateLoop(plant, channels, 10_000, x0, u0).run(r[:, [0, 1, 0, 1]])
    assert not block.tripped and block.t[-1] <= 0.2
    out = block.outputs
    target = np.column_stack([out["position_x"], out["position_y"]])
    m = tracking_metrics(
        block.t, r, target, band=10e-9, active=active, fine=np.column_stack([out["fine_x"], out["fine_y"]])
    )
    # the coarse stages stay stuck within their static friction: the fine stage makes the whole raster
    assert m.x.fine_share is not None and m.x.fine_share > 0.97
    # a PI (type 1) loop lags a line at speed v by v / (k_i G(0)), G(0) the piezo's static gain
    lag = tr.line_speed(spec.width, spec.line_rate, limits) / (pi_params.ki * pz.dc_gain(fine))
    assert m.x.rms_error == pytest.approx(lag, rel=0.05)
    assert lag < m.x.peak_error < 1.2 * lag
    assert m.y.rms_error < 0.1 * lag  # y holds still during the lines
    # at rest after the scan both axes settle into +-10 nm, to the PI's zero static error
    for axis in (m.x, m.y):
        assert axis.settling_time is not None and axis.settling_time < block.t[-1]
        assert abs(axis.final_error) < 1e-9
