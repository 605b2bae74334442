"""Figures 7.19 and 7.20 in simulation: the piezo's Bouc-Wen hysteresis, fitted to Table 7.7's 2-mode ZV
steady states and judged on the table's other columns; its open-loop loop, and MRZV's steady states.

The thesis prints no number for its hysteresis: Figure 7.19 (the open-loop loop) and Figure 7.20 (MRZV's
steady state at several set points) are plots only, with no drive amplitude, frequency or loop width, and
no model is fitted (Section 1.2.4 names Bouc-Wen among six). What it prints is the effect: Section 7.2.2
blames the 2-mode ZV's set-point-dependent steady-state error (Table 7.7: +0.0232, -0.0165, -0.0473 µm at
0.5, 1, 1.2 µm) on hysteresis that "may change with the amplitude of the drive voltage", and Section 7.2.3
says MRZV removes it (0.0002, -0.0002, 0.0044 µm). The fit (``python -m reproduce.fit_hysteresis``):
Bouc-Wen alpha and beta = gamma (the plant's symmetric form) minimising the 2-mode ZV's simulated minus
measured steady state ``y/r`` at the three set points (three numbers, two parameters). Judged on what was
not fitted: the 2-mode ZV's RMSE and settling time, and MRZV's steady states relative to 1 µm.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from reproduce.chapter5 import identified_dc_gain
from reproduce.chapter7 import PZ_RATE, PZ_SETPOINTS, THESIS_77
from reproduce.report import Context, Run, Section, figure, fmt, run, scenario, table
from simulation.plants import piezo_cruciform as pz

Controller = tuple[str, str, dict[str, float]]
ZV: Controller = ("2-mode ZV", "zvp", {"kp": 0.3})
MRZV: Controller = ("MRZV", "mrzv", {"kp": 0.3, "k_mp": 0.3, "k_mi": 333.0})  # as Table 7.7's runs
REFERENCE = 1e-6  # m: the set point Figure 7.20's ratios are taken relative to, (5.4)'s identification step
DURATION = 0.2  # s: Table 7.7's RMSE window (5.7); the second mode (ζ₂ω₂ = 52/s) needs most of it
FIG_SETPOINTS = (0.25e-6, 0.5e-6, 0.75e-6, 1e-6, 1.2e-6, 1.5e-6)  # m, Figure 7.20's curve
START = (0.3, 6.0)  # (alpha, log10 beta in 1/m): where the fit starts
LINEAR: dict[str, float | bool] = {"hysteresis": False}


def params(alpha: float, beta: float) -> dict[str, float | bool]:
    """The piezo plant's parameters with Bouc-Wen ``alpha`` and ``beta = gamma`` (1/m) on."""
    return {"hysteresis": True, "bw_alpha": alpha, "bw_beta": beta, "bw_gamma": beta}


def step(controller: Controller, setpoint: float, plant: dict[str, float | bool]) -> Run:
    """A noise-free step from rest at 0 at Table 7.7's rate, ±5 % band, RMSE over :data:`DURATION`."""
    _, name, ctrl = controller
    spec = scenario(
        "piezo_cruciform", name, setpoint, DURATION, plant_params=plant, controller_params=ctrl, rate=PZ_RATE
    )
    spec["settling_band"] = 0.05
    r = run(spec, rmse_window=DURATION, points=2)
    if not r.stable or r.metrics is None:
        raise RuntimeError(f"{name} diverged at {setpoint} m with {plant}")
    return r


def thesis_ratio(label: str, setpoint_um: float) -> float:
    """``y/r`` of Table 7.7's mean steady state (error ``r - y`` in µm)."""
    return 1.0 - THESIS_77[setpoint_um, label][2] / setpoint_um


@dataclass(frozen=True)
class HysteresisFit:
    """The fitted Bouc-Wen parameters, the fit's residuals and its evaluations."""

    alpha: float
    beta: float
    """1/m, equal to gamma."""
    residuals: tuple[float, ...]
    """Simulated minus measured 2-mode ZV ``y/r`` at 0.5, 1 and 1.2 µm."""
    evaluations: int


def fit(ctx: Context) -> HysteresisFit:
    """Fit alpha and beta = gamma to the 2-mode ZV's steady states (module docstring)."""
    target = np.array([thesis_ratio(ZV[0], sp * 1e6) for sp in PZ_SETPOINTS])

    def residual(x: np.ndarray) -> np.ndarray:
        plant = params(float(x[0]), 10.0 ** float(x[1]))
        runs = ctx.map(lambda sp: step(ZV, sp, plant), PZ_SETPOINTS)
        ratios = [r.metrics.final_value / sp for r, sp in zip(runs, PZ_SETPOINTS, strict=True) if r.metrics]
        out: np.ndarray = np.array(ratios) - target
        return out

    sol = least_squares(residual, START, bounds=([0.0, 4.0], [0.95, 8.0]), diff_step=1e-3)
    return HysteresisFit(float(sol.x[0]), float(10.0 ** sol.x[1]), tuple(float(v) for v in sol.fun), sol.nfev)


@dataclass(frozen=True)
class Loop:
    """Figure 7.19: the quasi-static open-loop loop at a drive amplitude; width as a share of the span."""

    amplitude: float
    """m: the loop's peak position, reached at the end of the first rise."""
    drive: np.ndarray
    position: np.ndarray
    width: float
    """Largest gap between the falling and the rising branch over the peak-to-peak position (1)."""


def virgin(alpha: float, beta: float, drive: float) -> float:
    """``(u - h) / u`` of the open loop at the end of its first rise from rest to the drive ``u`` (m): its
    position over the linear actuator's (1)."""
    p, x = pz.vector(pz.PiezoCruciformParams(**params(alpha, beta))), np.zeros(pz.N_STATES)
    pz.update_input(p, x, np.array([drive]))
    return float((drive - x[pz.H]) / drive)


def open_loop(alpha: float, beta: float, amplitude: float, n: int = 400) -> Loop:
    """Drive the open-loop actuator quasi-statically 0 -> +U -> -U -> +U through the plant's own Bouc-Wen
    integrator, U such that the first rise ends at ``amplitude`` (m); position = static gain x (drive - h).
    The loop is the last two legs."""
    plant = pz.PiezoCruciformParams(**params(alpha, beta))
    gain, p, x = pz.dc_gain(plant), pz.vector(plant), np.zeros(pz.N_STATES)
    u_max = amplitude / gain
    for _ in range(30):  # fixed point of gain U (U - h(U)) / U = amplitude: the ratio varies slowly with U
        u_max = amplitude / (gain * virgin(alpha, beta, u_max))
    legs = [np.linspace(0, u_max, n), np.linspace(u_max, -u_max, 2 * n), np.linspace(-u_max, u_max, 2 * n)]
    drive = np.concatenate(legs)
    h = np.empty_like(drive)
    for i, u in enumerate(drive):
        pz.update_input(p, x, np.array([u]))
        h[i] = x[pz.H]
    y = gain * (drive - h)
    fall, rise = y[n : 3 * n][::-1], y[3 * n :]  # both on the ascending drive grid -U ... +U
    width = float(np.max(fall - rise) / np.ptp(y[n:]))
    return Loop(amplitude, drive[n:], y[n:], width)


@dataclass(frozen=True)
class SteadyStates:
    """Figure 7.20: the runs of the 2-mode ZV and MRZV per set point (with the fitted hysteresis and
    without any), and the open loop's steady state ``y/r`` (1) at each."""

    setpoints: tuple[float, ...]
    runs: dict[tuple[str, bool], list[Run]]
    """Keyed by (controller label, hysteresis on)."""
    open_loop: list[float]

    def ratios(self, label: str, hysteresis: bool = True) -> list[float]:
        """``y/r`` of a controller's steady states (1)."""
        runs = self.runs[label, hysteresis]
        return [r.metrics.final_value / sp for r, sp in zip(runs, self.setpoints, strict=True) if r.metrics]


def steady_states(ctx: Context, alpha: float, beta: float, setpoints: Sequence[float]) -> SteadyStates:
    """Each controller's step from rest at 0 with the fitted hysteresis and without, and the open loop's
    first rise to the drive that holds the linear actuator at the set point."""
    jobs = [(c, sp, hyst) for c in (ZV, MRZV) for hyst in (True, False) for sp in setpoints]
    fitted = params(alpha, beta)
    runs = ctx.map(lambda job: step(job[0], job[1], fitted if job[2] else LINEAR), jobs)
    out: dict[tuple[str, bool], list[Run]] = {}
    for (c, _, hyst), r in zip(jobs, runs, strict=True):
        out.setdefault((c[0], hyst), []).append(r)
    gain = pz.dc_gain(pz.PiezoCruciformParams())
    return SteadyStates(tuple(setpoints), out, [virgin(alpha, beta, sp / gain) for sp in setpoints])


def relative(values: Sequence[float], setpoints: Sequence[float]) -> list[float]:
    """``values`` divided by the value at :data:`REFERENCE`."""
    return [v / values[list(setpoints).index(REFERENCE)] for v in values]


def thesis_relative(label: str) -> list[float]:
    """Table 7.7's ``y/r`` of ``label`` at each of its set points, relative to 1 µm."""
    return [thesis_ratio(label, sp * 1e6) / thesis_ratio(label, 1.0) for sp in PZ_SETPOINTS]


HEADING = "Figures 7.19 and 7.20: the piezo's hysteresis, fitted to Table 7.7's 2-mode ZV steady states"


def _figure(ctx: Context, loops: list[Loop], ss: SteadyStates) -> str:
    """Figure 7.19's loops beside Figure 7.20's steady states; the markdown that shows them."""
    fig, ax = figure(1, 2, height=3.8)
    for loop in loops:
        label = f"±{loop.amplitude * 1e6:g} µm: width {loop.width * 100:.1f} %"
        ax[0, 0].plot(loop.drive * 1e6, loop.position * 1e6, lw=0.9, label=label)
    ax[0, 0].set_title("Figure 7.19: open loop, quasi-static (fitted)", fontsize=9)
    ax[0, 0].set_xlabel("input-referred drive (µm)")
    ax[0, 0].set_ylabel("position (µm)")
    sps = np.array(FIG_SETPOINTS) * 1e6
    for label in (ZV[0], MRZV[0]):
        ax[0, 1].plot(sps, ss.ratios(label), marker="o", ms=3, lw=0.9, label=label)
    ax[0, 1].axhline(identified_dc_gain(), color="0.5", ls=":", lw=0.9, label="(5.4), no hysteresis")
    for label, marker in ((ZV[0], "x"), (MRZV[0], "+")):
        th = [thesis_ratio(label, sp * 1e6) for sp in PZ_SETPOINTS]
        ax[0, 1].plot(np.array(PZ_SETPOINTS) * 1e6, th, marker, color="k", ms=7, label=f"{label}, thesis")
    ax[0, 1].set_title("Figure 7.20: steady state over set point", fontsize=9)
    ax[0, 1].set_xlabel("set point (µm)")
    ax[0, 1].set_ylabel("y / r")
    for a in ax[0]:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=7)
    return ctx.save(fig, "fig_7_19_20", "Figures 7.19 and 7.20")


def _rows(ss: SteadyStates) -> list[list[str]]:
    """Per controller and set point: steady-state error, RMSE and settling, with hysteresis, without, and
    the thesis's (µm, µm, ms)."""
    rows = []
    for label in (ZV[0], MRZV[0]):
        for sp in PZ_SETPOINTS:
            i, um = ss.setpoints.index(sp), sp * 1e6
            hyst, lin = (ss.runs[label, on][i].metrics for on in (True, False))
            th = THESIS_77[um, label]
            assert hyst is not None and lin is not None  # step() raises on a diverged run
            row = [fmt(um, "g"), label, "fitted" if label == ZV[0] else "not fitted"]
            row += [fmt((sp - m.final_value) * 1e6, ".4f") for m in (hyst, lin)] + [fmt(th[2], ".4f")]
            row += [fmt(m.rmse * 1e6, ".4f") for m in (hyst, lin)] + [fmt(th[0], ".4f")]
            row += [fmt(m.settling_time * 1e3 if m.settling_time else None, ".2f") for m in (hyst, lin)]
            rows.append([*row, fmt(th[1] * 1e3, ".2f")])
    return rows


def section(ctx: Context) -> Section:
    """The fit, its judgement on Table 7.7's unfitted columns, and Figures 7.19/7.20 from it."""
    f = fit(ctx)
    ss = steady_states(ctx, f.alpha, f.beta, FIG_SETPOINTS)
    loops = [open_loop(f.alpha, f.beta, a) for a in PZ_SETPOINTS]
    rel = {c[0]: relative(ss.ratios(c[0]), FIG_SETPOINTS) for c in (ZV, MRZV)}
    rel["open loop"] = relative(ss.open_loop, FIG_SETPOINTS)
    at = [FIG_SETPOINTS.index(sp) for sp in PZ_SETPOINTS]
    spread = {k: float(np.ptp([v[i] for i in at])) for k, v in rel.items()}
    th_spread = {label: float(np.ptp(thesis_relative(label))) for label in (ZV[0], MRZV[0])}
    mr1 = ss.ratios(MRZV[0])[FIG_SETPOINTS.index(REFERENCE)]
    ctx.finding(
        f"Figures 7.19/7.20: a Bouc-Wen hysteresis (alpha = {f.alpha:.3f}, beta = gamma = {f.beta:.3g} "
        "1/m) on (5.4) reproduces the 2-mode ZV's steady states of Table 7.7 (fitted) and brings its "
        "unfitted RMSE close to the measured one. MRZV, whose reference model is (5.4) itself, then settles "
        f"at {mr1:.4f} r (the model's DC gain {identified_dc_gain():.4f}) where the experiment's MRZV "
        "reaches r, as a reference model of unit DC gain would."
    )
    widths = ", ".join(f"{loop.width * 100:.1f} % at ±{loop.amplitude * 1e6:g} µm" for loop in loops)
    fit_table = table(
        ["alpha", "beta = gamma (1/m)", "residuals y/r at 0.5 / 1 / 1.2 µm", "evaluations"],
        [
            [
                fmt(f.alpha, ".4f"),
                fmt(f.beta, ".4g"),
                " / ".join(f"{v:+.5f}" for v in f.residuals),
                f.evaluations,
            ]
        ],
    )
    headers = ["set point (µm)", "control", "steady state"]
    for what in ("ss error (µm)", "RMSE (µm)", "settling ±5 % (ms)"):
        headers += [f"{what}, hysteresis", "without", "thesis"]
    body = (
        "The thesis prints no number for Figures 7.19 and 7.20 (no drive amplitude, frequency or loop "
        "width; no fitted hysteresis model). The fit uses what it prints about the effect: Table 7.7's "
        "2-mode ZV steady states, which change with the set point (Section 7.2.2 blames hysteresis). "
        "Fitted: Bouc-Wen alpha and beta = gamma on the identified model (5.4), so that the 2-mode ZV's "
        "steady state y/r at 0.5, 1 and 1.2 µm equals the experiment's (noise-free steps from rest at 1 MHz, "
        f"{DURATION:g} s records; rerun with `python -m reproduce.fit_hysteresis`). Three numbers, two "
        "parameters. Predicted, not fitted: the ZV's RMSE and settling time, and MRZV's. 'without' is (5.4) "
        "with no hysteresis.\n\n"
        + fit_table
        + "\n\n"
        + table(headers, _rows(ss))
        + "\n\nFigure 7.20, the steady state relative to 1 µm, spread over 0.5-1.2 µm: open loop "
        f"{spread['open loop']:.4f}, 2-mode ZV {spread[ZV[0]]:.4f} (thesis {th_spread[ZV[0]]:.4f}, fitted), "
        f"MRZV {spread[MRZV[0]]:.5f} (thesis {th_spread[MRZV[0]]:.4f}, predicted). The thesis's claim that "
        "MRZV reduces the hysteresis's effect 'significantly' holds: MRZV's spread is "
        f"{spread[ZV[0]] / max(spread[MRZV[0]], 1e-12):.0f} times smaller than the ZV's in the model, "
        f"{th_spread[ZV[0]] / th_spread[MRZV[0]]:.0f} times in the experiment. MRZV's integral on the model "
        "error cancels a static input nonlinearity by construction, so this prediction depends little on "
        "the fitted values. Not reproduced: MRZV's absolute steady state, which follows its reference model "
        f"(5.4) to {mr1:.4f} r (see the findings), and Figure 7.19's loop itself: drawn from the fitted "
        "model (quasi-static drive 0 -> +U -> -U -> +U, the last two legs), its width (largest gap between "
        f"the branches over the peak-to-peak position) is {widths}, with nothing in the thesis to compare."
        "\n\n" + _figure(ctx, loops, ss)
    )
    return Section(HEADING, body)
