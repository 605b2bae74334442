"""Figures 7.19 and 7.20 in simulation: the piezo's Bouc-Wen hysteresis, fitted to Table 7.7's 2-mode ZV
steady states and judged on the others, its open-loop loop, and MRZV's steady state at several set points.

The thesis prints no number for its hysteresis: Figure 7.19 (the open-loop loop) and Figure 7.20 (MRZV's
steady state at several set points) are plots only, with no drive amplitude, frequency or loop width, and
no model is fitted (Section 1.2.4 names Bouc-Wen among six). What it prints is the effect: Section 7.2.2
blames the 2-mode ZV's set-point-dependent steady-state error (Table 7.7: +0.0232, -0.0165, -0.0473 µm at
0.5, 1, 1.2 µm) on hysteresis that "may change with the amplitude of the drive voltage", and Section 7.2.3
says MRZV removes it (0.0002, -0.0002, 0.0044 µm). So the fit (``python -m reproduce.piezo_hysteresis``):
Bouc-Wen alpha and beta = gamma (the plant's symmetric reading) minimising the 2-mode ZV's steady-state
ratio ``y/r`` at 0.5 and 1.2 µm relative to 1 µm against the thesis's (two numbers, two parameters; the
absolute gain at 1 µm is the DC-gain question of (5.4), not fitted). Judged on what was not fitted: the
2-mode ZV's absolute steady-state errors, and MRZV's relative steady states.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from reproduce.chapter5 import identified_dc_gain
from reproduce.chapter7 import PZ_RATE, PZ_SETPOINTS, THESIS_77
from reproduce.report import Context, Section, figure, fmt, run, scenario, table
from simulation.plants import piezo_cruciform as pz

ZV = ("2-mode ZV", "zvp", {"kp": 0.3})
MRZV = ("MRZV", "mrzv", {"kp": 0.3, "k_mp": 0.3, "k_mi": 333.0})  # Table 7.7's runs (chapter7)
REFERENCE = 1e-6  # m: the set point the ratios are taken relative to, (5.4)'s identification step
DURATIONS = {
    "zvp": 0.03,
    "mrzv": 0.2,
}  # s: the P loop settles in ~4 ms (ζ₁ω₁ = 275/s), MRZV's integral slower
FIG_SETPOINTS = (0.25e-6, 0.5e-6, 0.75e-6, 1e-6, 1.2e-6, 1.5e-6)  # m, Figure 7.20's curve
START = (0.3, 6.0)  # (alpha, log10 beta in 1/m): where the fit starts


def params(alpha: float, beta: float) -> dict[str, float | bool]:
    """The piezo plant's parameters with Bouc-Wen ``alpha`` and ``beta = gamma`` (1/m) on."""
    return {"hysteresis": True, "bw_alpha": alpha, "bw_beta": beta, "bw_gamma": beta}


def steady(
    controller: tuple[str, str, dict[str, float]], setpoint: float, plant: dict[str, float | bool]
) -> float:
    """Steady-state position (m, mean of the record's last 10 %) of a noise-free step from rest at 0."""
    _, name, ctrl = controller
    spec = scenario(
        "piezo_cruciform",
        name,
        setpoint,
        DURATIONS[name],
        plant_params=plant,
        controller_params=ctrl,
        rate=PZ_RATE,
    )
    r = run(spec, points=2)
    if not r.stable or r.metrics is None:
        raise RuntimeError(f"{name} diverged at {setpoint} m with {plant}")
    return r.metrics.final_value


def thesis_ratio(label: str, setpoint_um: float) -> float:
    """``y/r`` of Table 7.7's mean steady state (error ``r - y`` in µm)."""
    return 1.0 - THESIS_77[setpoint_um, label][2] / setpoint_um


@dataclass(frozen=True)
class HysteresisFit:
    """The fitted Bouc-Wen parameters, the fit's residuals and its evaluations."""

    alpha: float
    beta: float
    """1/m, equal to gamma."""
    residuals: tuple[float, float]
    """Simulated minus thesis ``(y/r)/(y/r at 1 µm)`` at 0.5 and 1.2 µm."""
    evaluations: int


def fit(ctx: Context) -> HysteresisFit:
    """Fit alpha and beta = gamma to the 2-mode ZV's relative steady states (module docstring)."""
    sps = [sp for sp in PZ_SETPOINTS if sp != REFERENCE]
    target = np.array([thesis_ratio(ZV[0], sp * 1e6) / thesis_ratio(ZV[0], 1.0) for sp in sps])

    def residual(x: np.ndarray) -> np.ndarray:
        plant = params(float(x[0]), 10.0 ** float(x[1]))
        y = ctx.map(lambda sp: steady(ZV, sp, plant) / sp, [REFERENCE, *sps])
        return np.array(y[1:]) / y[0] - target

    sol = least_squares(residual, START, bounds=([0.0, 4.0], [0.95, 8.0]), diff_step=1e-3, xtol=1e-6)
    res = residual(sol.x)
    return HysteresisFit(
        float(sol.x[0]), float(10.0 ** sol.x[1]), (float(res[0]), float(res[1])), sol.nfev + 1
    )


@dataclass(frozen=True)
class Loop:
    """Figure 7.19: the quasi-static open-loop loop at a drive amplitude; width as a share of the span."""

    amplitude: float
    """m of static displacement the linear actuator would reach."""
    drive: np.ndarray
    position: np.ndarray
    width: float
    """Largest gap between the falling and the rising branch over the peak-to-peak position (1)."""


def open_loop(alpha: float, beta: float, amplitude: float, n: int = 400) -> Loop:
    """Drive the open-loop actuator quasi-statically 0 -> +U -> -U -> +U through the plant's own Bouc-Wen
    integrator; position = static gain x (drive - h). The loop is the last two legs."""
    plant = pz.PiezoCruciformParams(**params(alpha, beta))
    gain, p, x = pz.dc_gain(plant), pz.vector(plant), np.zeros(pz.N_STATES)
    u_max = amplitude / gain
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
    """Figure 7.20: steady states ``y/r`` per set point (m -> 1) of the open loop, 2-mode ZV and MRZV."""

    setpoints: tuple[float, ...]
    ratios: dict[str, list[float]]


def steady_states(ctx: Context, alpha: float, beta: float, setpoints: Sequence[float]) -> SteadyStates:
    """Each controller's steady state from rest at 0, and the open loop's first rise to the same drive."""
    plant = params(alpha, beta)
    jobs = [(c, sp) for c in (ZV, MRZV) for sp in setpoints]
    ys = ctx.map(lambda job: steady(job[0], job[1], plant) / job[1], jobs)
    ratios = {c[0]: ys[i * len(setpoints) : (i + 1) * len(setpoints)] for i, c in enumerate((ZV, MRZV))}
    ratios["open loop"] = [virgin(alpha, beta, sp) for sp in setpoints]
    return SteadyStates(tuple(setpoints), ratios)


def virgin(alpha: float, beta: float, amplitude: float) -> float:
    """``y/y_linear`` of the open loop at the end of its first rise to ``amplitude`` (1)."""
    plant = pz.PiezoCruciformParams(**params(alpha, beta))
    p, x = pz.vector(plant), np.zeros(pz.N_STATES)
    u = amplitude / pz.dc_gain(plant)
    pz.update_input(p, x, np.array([u]))
    return float((u - x[pz.H]) / u)


def relative(values: Sequence[float], setpoints: Sequence[float]) -> list[float]:
    """``values`` divided by the value at :data:`REFERENCE`."""
    return [v / values[list(setpoints).index(REFERENCE)] for v in values]


def thesis_relative(label: str) -> list[float]:
    """Table 7.7's ``y/r`` of ``label`` at each of its set points, relative to 1 µm."""
    return [thesis_ratio(label, sp * 1e6) / thesis_ratio(label, 1.0) for sp in PZ_SETPOINTS]


HEADING = "Figures 7.19 and 7.20: the piezo's hysteresis, fitted to Table 7.7's 2-mode ZV steady states"


def _figure(ctx: Context, loops: list[Loop], rel: dict[str, list[float]]) -> str:
    """Figure 7.19's loops beside Figure 7.20's relative steady states; the markdown that shows them."""
    fig, ax = figure(1, 2, height=3.8)
    for loop in loops:
        label = f"±{loop.amplitude * 1e6:g} µm: width {loop.width * 100:.1f} %"
        ax[0, 0].plot(loop.drive * 1e6, loop.position * 1e6, lw=0.9, label=label)
    ax[0, 0].set_title("Figure 7.19: open loop, quasi-static", fontsize=9)
    ax[0, 0].set_xlabel("input-referred drive (µm)")
    ax[0, 0].set_ylabel("position (µm)")
    for label, style in (("open loop", ":"), (ZV[0], "-"), (MRZV[0], "-")):
        ax[0, 1].plot(np.array(FIG_SETPOINTS) * 1e6, rel[label], style, marker="o", ms=3, lw=0.9, label=label)
    for label, marker in ((ZV[0], "x"), (MRZV[0], "+")):
        sps = np.array(PZ_SETPOINTS) * 1e6
        ax[0, 1].plot(sps, thesis_relative(label), marker, color="k", ms=7, label=f"{label}, thesis")
    ax[0, 1].set_title("Figure 7.20: steady state / set point, relative to 1 µm", fontsize=9)
    ax[0, 1].set_xlabel("set point (µm)")
    ax[0, 1].set_ylabel("(y/r) / (y/r at 1 µm)")
    for a in ax[0]:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=7)
    return ctx.save(fig, "fig_7_19_20", "Figures 7.19 and 7.20")


def section(ctx: Context) -> Section:
    """The fit, its judgement on Table 7.7's unfitted steady states, and Figures 7.19/7.20 from it."""
    f = fit(ctx)
    ss = steady_states(ctx, f.alpha, f.beta, FIG_SETPOINTS)
    loops = [open_loop(f.alpha, f.beta, a) for a in PZ_SETPOINTS]
    rel = {k: relative(v, FIG_SETPOINTS) for k, v in ss.ratios.items()}
    at = [FIG_SETPOINTS.index(sp) for sp in PZ_SETPOINTS]
    rows = []
    for label in (ZV[0], MRZV[0]):
        for sp, i, th_rel in zip(PZ_SETPOINTS, at, thesis_relative(label), strict=True):
            um = sp * 1e6
            ss_err, th_err = (1.0 - ss.ratios[label][i]) * um, THESIS_77[um, label][2]
            role = "reference" if sp == REFERENCE else "fitted" if label == ZV[0] else "predicted"
            rows.append([fmt(um, "g"), label, role, fmt(rel[label][i], ".4f"), fmt(th_rel, ".4f")])
            rows[-1] += [fmt(rel[label][i] - th_rel, "+.4f"), fmt(ss_err, ".4f"), fmt(th_err, ".4f")]
            rows[-1].append(fmt(ss_err - th_err, "+.4f"))
    spread = {k: float(np.ptp([v[i] for i in at])) for k, v in rel.items()}
    th_spread = {label: float(np.ptp(thesis_relative(label))) for label in (ZV[0], MRZV[0])}
    zv1, mr1 = (ss.ratios[c[0]][FIG_SETPOINTS.index(REFERENCE)] for c in (ZV, MRZV))
    ctx.finding(
        f"Figures 7.19/7.20: a Bouc-Wen hysteresis (alpha = {f.alpha:.3f}, beta = gamma = {f.beta:.3g} 1/m) "
        "fitted to the 2-mode ZV's set-point dependence in Table 7.7 leaves its absolute steady state at "
        f"{zv1:.4f} r at 1 µm against the experiment's {thesis_ratio(ZV[0], 1.0):.4f} r (without hysteresis "
        f"(5.4) gives {identified_dc_gain():.4f} r): the thesis's stage is neither (5.4) nor (5.4) with this "
        "hysteresis, and the thesis prints no loop to calibrate Figure 7.19 against."
    )
    widths = ", ".join(f"{loop.width * 100:.1f} % at ±{loop.amplitude * 1e6:g} µm" for loop in loops)
    fit_table = table(
        ["alpha", "beta = gamma (1/m)", "residuals at 0.5 / 1.2 µm", "evaluations"],
        [
            [
                fmt(f.alpha, ".4f"),
                fmt(f.beta, ".4g"),
                f"{f.residuals[0]:+.1e} / {f.residuals[1]:+.1e}",
                f.evaluations,
            ]
        ],
    )
    headers = ["set point (µm)", "control", "y/r is", "(y/r) rel. 1 µm", "thesis", "diff"]
    headers += ["ss error (µm)", "thesis", "diff"]
    body = (
        "The thesis prints no number for Figures 7.19 and 7.20 (no drive amplitude, frequency or loop "
        "width; no fitted hysteresis model). The fit uses what it prints about the effect: Table 7.7's "
        "2-mode ZV steady states, whose ratio y/r changes with the set point (Section 7.2.2 blames "
        "hysteresis). Fitted: Bouc-Wen alpha and beta = gamma so that the 2-mode ZV's y/r at 0.5 and 1.2 "
        f"µm, relative to 1 µm, equals the experiment's (noise-free steps from rest at 1 MHz, "
        f"{DURATIONS['zvp']:g} s records for the ZV, {DURATIONS['mrzv']:g} s for MRZV; rerun with "
        "`python -m reproduce.piezo_hysteresis`). "
        "Two numbers, two parameters: the fit judges nothing by itself. Predicted, not fitted: every "
        "absolute steady-state error and MRZV's relative steady states.\n\n"
        + fit_table
        + "\n\n"
        + table(headers, rows)
        + f"\n\nSpread of the relative steady state over 0.5-1.2 µm: open loop {spread['open loop']:.4f}, "
        f"2-mode ZV {spread[ZV[0]]:.4f} (thesis {th_spread[ZV[0]]:.4f}, fitted), MRZV "
        f"{spread[MRZV[0]]:.5f} (thesis {th_spread[MRZV[0]]:.4f}, predicted). The thesis's claim that MRZV "
        f"reduces the hysteresis's effect 'significantly' holds: MRZV's spread is "
        f"{spread[ZV[0]] / max(spread[MRZV[0]], 1e-12):.0f} times smaller than the ZV's in the model, "
        f"{th_spread[ZV[0]] / th_spread[MRZV[0]]:.0f} times in the experiment. MRZV's integral on the model "
        "error removes the hysteresis at steady state by design, so this prediction depends little on the "
        "fitted values. Not reproduced: the absolute steady states, which follow (5.4)'s DC gain (MRZV "
        f"tracks its reference model (5.4) to {mr1:.4f} r), and Figure 7.19's loop itself: drawn from the "
        "fitted model (quasi-static drive 0 -> +U -> -U -> +U, the last two legs), its width (largest gap "
        f"between the branches over the peak-to-peak position) is {widths}, with nothing in the thesis to "
        "compare.\n\n" + _figure(ctx, loops, rel)
    )
    return Section(HEADING, body)


def main(argv: Sequence[str] | None = None) -> int:
    """Rerun the fit and print it as JSON."""
    parser = argparse.ArgumentParser(description="Fit the piezo's Bouc-Wen hysteresis to Table 7.7's ZV.")
    parser.parse_args(argv)
    print(json.dumps(asdict(fit(Context(out=Path("."), quick=False))), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
