"""Chapter 3: ZV shaping, MRC (3.42) and MRZV (3.75) on the friction oscillator (3.25)/(3.44).

Every run is a 1 mm step at 1 MHz: the chapter's results are continuous-time, and MRC with a large
``k_mp`` needs a fast loop (the zero-order hold removes about ``omega T / 2`` of damping, so at
10 kHz ``k_mp = 100`` is unstable). ``F_c`` and ``F_v`` are per unit mass (m/s^2, 1/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from reproduce.report import DASH, Context, Run, Section, figure, fmt, run, scenario, table
from simulation.analytic import error_bound, kmp_for_n, piecewise_response
from simulation.metrics import l2_norm
from simulation.plants.base import FloatArray
from simulation.scenario import prepare
from simulation.shapers import Impulses, residual_vibration, zv

PLANT = "friction_oscillator"
R = 1e-3  # m, the step of Figures 3.2-3.20
OMEGA, ZETA = 100.0, 0.03  # (3.21)
FC = 1.5  # m/s^2, Figures 3.3, 3.7, 3.16, 3.19
FV_320 = 20.0  # 1/s, Figure 3.20
RATE = 1e6  # Hz
THESIS_322 = {"A1": 0.5236, "A2": 0.4764, "t1": 0.0, "t2": 0.0314}
ANALYTIC_DT = 1e-5  # s, grid of the closed-form solution (3.48)-(3.51)


def zv_322() -> Impulses:
    """The ZV shaper (3.22) for the nominal mode (3.21)."""
    return zv(OMEGA, ZETA)


def _fo(
    controller: str, duration: float, *, coulomb: float = 0.0, viscous: float = 0.0, **params: float
) -> Run:
    spec = scenario(
        PLANT,
        controller,
        R,
        duration,
        plant_params={"coulomb": coulomb, "viscous": viscous},
        controller_params=params,
        rate=RATE,
    )
    return run(spec)


def _gain_label(k: float) -> str:
    n = _n_of(k)
    return f"{k:.4g}" + (f" ((3.63), n = {n})" if n else "")


def _n_of(k: float) -> int | None:
    """``n`` if ``k`` is the (3.63) gain ``(4 n^2 - 1)(1 - zeta^2)``, else None."""
    n = round(math.sqrt((k / (1 - ZETA**2) + 1) / 4))
    return n if n >= 1 and abs(kmp_for_n(n, ZETA) - k) < 1e-9 else None


def section_322(ctx: Context) -> Section:
    """(3.22): the ZV shaper for zeta = 0.03, omega = 100 rad/s."""
    s = zv_322()
    used = prepare(scenario(PLANT, "zv", R, 0.1, rate=RATE)).design.shaper
    same = bool(np.allclose(used.times, s.times) and np.allclose(used.amplitudes, s.amplitudes))
    values = {"A1": s.amplitudes[0], "A2": s.amplitudes[1], "t1": s.times[0], "t2": s.times[1]}
    units = {"A1": "", "A2": "", "t1": " (s)", "t2": " (s)"}
    rows = [
        [f"{k}{units[k]}", fmt(v, ".5f"), fmt(THESIS_322[k], ".4f"), fmt(v - THESIS_322[k], "+.5f")]
        for k, v in values.items()
    ]
    body = (
        "ZV shaper (3.17)-(3.20) with n = 1 for the nominal mode (3.21), `simulation.shapers.zv`:\n\n"
        + table(["quantity", "computed", "thesis (3.22)", "difference"], rows)
        + f"\n\nM_p = A2/A1 = {s.amplitudes[1] / s.amplitudes[0]:.5f}. The `zv` controller of the friction "
        f"oscillator uses {'exactly this shaper' if same else 'a different shaper (!)'}. The thesis rounds "
        "to 4 digits; the values agree to that precision."
    )
    return Section("(3.22): ZV shaper for zeta = 0.03, omega = 100 rad/s", body)


def section_3_2(ctx: Context) -> tuple[Section, dict[float, Run]]:
    """Figure 3.2: residual vibration of the ZV-shaped step vs viscous friction (F_c = 0)."""
    fvs = ctx.pick([0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0, 16.0, 18.0, 20.0], [0.0, 10.0, 20.0])
    runs = dict(zip(fvs, ctx.map(lambda fv: _fo("zv", ctx.pick(0.4, 0.3), viscous=fv), fvs), strict=True))
    s = zv_322()
    rows, sim, pred = [], [], []
    for fv, r in runs.items():
        zeta_eff = ZETA + fv / (2 * OMEGA)  # (3.28)
        envelope = R * residual_vibration(s, OMEGA, zeta_eff) / math.sqrt(1 - zeta_eff**2)
        residual = r.residual or 0.0
        sim.append(residual * 1e6)
        pred.append(envelope * 1e6)
        ratio = fmt(residual / envelope, ".3f") if envelope > 1e-12 else DASH
        rows.append(
            [
                fmt(fv, "g"),
                fmt(zeta_eff, ".3f"),
                fmt(residual * 1e6, ".3f"),
                fmt(envelope * 1e6, ".3f"),
                ratio,
            ]
        )
    fig, ax = figure()
    a = ax[0, 0]
    a.plot(fvs, sim, "o-", label="simulated max |y - r| after t2")
    a.plot(fvs, pred, "--", label="(3.12) envelope r V / sqrt(1 - zeta_eff^2)")
    a.set_xlabel("viscous friction F_v (1/s)")
    a.set_ylabel("residual vibration (µm)")
    a.set_title("Figure 3.2: residual vibration vs F_v (ZV (3.22), F_c = 0, r = 1 mm)", fontsize=10)
    a.legend()
    a.grid(True, alpha=0.3)
    body = (
        "Plant (3.25) with viscous friction F_v and F_c = 0, shaped by the ZV (3.22) designed for the "
        "nominal damping; by (3.28) the plant's damping is zeta + F_v/(2 omega). Residual vibration = "
        f"largest |y - r| after the second impulse (t2 = {s.times[1]:.4f} s). The thesis shows this only as "
        "a plot (no printed values), so the check is against the residual vibration formula (3.12) "
        "instead:\n\n"
        + table(["F_v (1/s)", "zeta_eff", "simulated (µm)", "(3.12) envelope (µm)", "sim / envelope"], rows)
        + "\n\n"
        + ctx.save(fig, "fig_3_2", "Figure 3.2")
        + "\n\nAs in the thesis, the residual vibration grows with F_v. At F_v = 0 the few nm left are the "
        "rounding of t2 to the 1 MHz sample grid."
    )
    return Section("Figure 3.2: residual vibration vs viscous friction F_v", body), runs


def section_3_3_3_4(ctx: Context) -> tuple[list[Section], Run]:
    """Figures 3.3 (ZV step with F_c = 1.5) and 3.4 (steady-state error vs F_c)."""
    fcs = ctx.pick([0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0], [0.0, 1.5, 5.0])
    duration = ctx.pick(1.0, 0.8)
    runs = dict(zip(fcs, ctx.map(lambda fc: _fo("zv", duration, coulomb=fc), fcs), strict=True))
    r33 = runs[FC]
    m33 = r33.metrics
    assert m33 is not None
    fig, ax = figure()
    a = ax[0, 0]
    a.plot(r33.t, r33.y * 1e3, label="plant output y")
    a.step(r33.t, r33.command * 1e3, where="post", ls="--", label="ZV-shaped command")
    a.axhline(R * 1e3, color="k", lw=0.8, label="set point r")
    a.set_xlabel("time (s)")
    a.set_ylabel("position (mm)")
    a.set_title("Figure 3.3: ZV step with Coulomb friction (F_c = 1.5 m/s², F_v = 0)", fontsize=10)
    a.legend(loc="lower right")
    a.grid(True, alpha=0.3)
    band = FC / OMEGA**2
    body33 = (
        "The ZV (3.22) step on the plant (3.25) with F_c = 1.5 m/s^2 stops short: steady-state error r - y = "
        f"{m33.steady_state_error * 1e6:.2f} µm ({m33.steady_state_error / R * 100:.2f} % of r), overshoot "
        f"{m33.overshoot_percent:.2f} %. At rest the plant sticks wherever |omega^2 (u - y)| <= F_c, i.e. "
        f"within F_c/omega^2 = {band * 1e6:.0f} µm of the command, so that is the largest error friction can "
        "leave. The thesis shows the curve only (no printed values).\n\n"
        + ctx.save(fig, "fig_3_3", "Figure 3.3")
    )
    rows, errs = [], []
    for fc, r in runs.items():
        assert r.metrics is not None
        errs.append(r.metrics.steady_state_error * 1e6)
        rows.append([fmt(fc, "g"), fmt(errs[-1], ".3f"), fmt(fc / OMEGA**2 * 1e6, ".1f")])
    fig, ax = figure()
    a = ax[0, 0]
    a.plot(fcs, errs, "o-", label="simulated r - y (ZV (3.22))")
    a.plot(fcs, [fc / OMEGA**2 * 1e6 for fc in fcs], "--", label="stick band F_c / omega²")
    a.set_xlabel("Coulomb friction F_c (m/s²)")
    a.set_ylabel("steady-state error (µm)")
    a.set_title("Figure 3.4: steady-state error vs F_c (ZV, r = 1 mm, F_v = 0)", fontsize=10)
    a.legend()
    a.grid(True, alpha=0.3)
    slope = np.polyfit(fcs, errs, 1)[0]
    body34 = (
        "Steady-state error of the ZV-shaped step vs F_c (F_v = 0). The thesis gives only the plot:\n\n"
        + table(["F_c (m/s^2)", "r - y simulated (µm)", "stick band F_c/omega^2 (µm)"], rows)
        + f"\n\nThe error grows linearly with F_c, about {slope:.2f} µm per m/s^2, well inside the stick "
        "band.\n\n" + ctx.save(fig, "fig_3_4", "Figure 3.4")
    )
    ctx.finding(
        "Chapter 3 quotes friction in N and N s/m (Figures 3.3, 3.4, 3.16, 3.19, 3.20), but (3.25) adds F_c "
        "and F_v to an acceleration (per unit mass): they are m/s^2 and 1/s here."
    )
    sections = [
        Section("Figure 3.3: ZV step with Coulomb friction F_c = 1.5", body33),
        Section("Figure 3.4: steady-state error vs Coulomb friction", body34),
    ]
    return sections, r33


@dataclass(frozen=True)
class MrcCase:
    """MRC (or open loop, ``k_mp = 0``) at F_c = 1.5: the simulation and the closed form (3.48)-(3.51)."""

    k_mp: float
    sim: Run
    t: FloatArray  # s, decimated grid of the closed form
    y_m: FloatArray  # m
    e: FloatArray  # m, y_m - y
    l2: float  # m s^0.5
    peak: float  # m

    @property
    def bound(self) -> float:
        """(3.70) ``max |e_y|`` bound, m."""
        return error_bound(FC, OMEGA, ZETA, self.k_mp)


def _mrc_case(k: float, duration: float) -> MrcCase:
    sim = _fo("open_loop", duration, coulomb=FC) if k == 0 else _fo("mrc", duration, coulomb=FC, k_mp=k)
    grid = np.arange(0.0, duration, ANALYTIC_DT)
    sol = piecewise_response(grid, R, OMEGA, ZETA, k, FC)
    step = max(1, grid.size // 4000)
    return MrcCase(
        k,
        sim,
        grid[::step],
        sol.y_m[::step],
        sol.e[::step],
        l2_norm(sol.e, ANALYTIC_DT),
        float(np.max(np.abs(sol.e))),
    )


def mrc_sweep(ctx: Context) -> dict[float, MrcCase]:
    """Open loop and MRC at F_c = 1.5 for the gains of Figures 3.16/3.17 and the (3.63) gains."""
    n_gains = [kmp_for_n(n, ZETA) for n in ctx.pick([1, 2, 3, 4, 5], [1, 5])]
    other = ctx.pick([0.5, 1.0, 2.0, 5.0, 10.0, 30.0, 100.0, 200.0, 500.0, 1000.0], [1.0, 100.0])
    gains = sorted({0.0, *n_gains, *other})
    duration = ctx.pick(2.0, 1.0)
    return dict(zip(gains, ctx.map(lambda k: _mrc_case(k, duration), gains), strict=True))


def section_3_16(ctx: Context, cases: dict[float, MrcCase]) -> Section:
    """Figure 3.16 (with Figure 3.7's error and the (3.70) envelope) and the Theorem 3.3 check."""
    n5 = kmp_for_n(5, ZETA)
    shown = [0.0, 1.0, n5, 100.0]
    fig, ax = figure(2, 4, width=14.0, height=6.0)
    for j, k in enumerate(shown):
        c = cases[k]
        top, bottom = ax[0, j], ax[1, j]
        top.plot(c.sim.t, c.sim.y * 1e3, label="plant y (simulated)")
        top.plot(c.t, c.y_m * 1e3, "--", label="reference model y_m (3.41)")
        top.set_title(
            "(a) open loop"
            if k == 0
            else f"({'bcd'[j - 1]}) MRC k_mp = {k:.4g}" + (" = (3.63) n=5" if k == n5 else "")
        )
        top.set_xlabel("time (s)")
        top.set_ylabel("position (mm)")
        top.legend(loc="lower right", fontsize=7)
        ym_sim = np.interp(c.sim.t, c.t, c.y_m) if c.sim.ym is None else c.sim.ym
        bottom.plot(c.sim.t, (ym_sim - c.sim.y) * 1e6, label="e = y_m - y simulated")
        bottom.plot(c.t, c.e * 1e6, ":", label="(3.48)-(3.51) closed form")
        if k > 0:
            valid = "valid: (3.63) gain" if _n_of(k) else "NOT a (3.63) gain"
            for sign in (1, -1):
                bottom.axhline(
                    sign * c.bound * 1e6,
                    color="r",
                    ls="--",
                    lw=0.9,
                    label=f"(3.70) bound ({valid})" if sign > 0 else None,
                )
        bottom.set_xlabel("time (s)")
        bottom.set_ylabel("error (µm)")
        bottom.legend(loc="upper right", fontsize=7)
        for a in (top, bottom):
            a.grid(True, alpha=0.3)
    fig.suptitle("Figure 3.16 (and 3.7): MRC step on the plant with friction (F_c = 1.5 m/s², r = 1 mm)")
    rows = []
    exceeded = []
    for k, c in cases.items():
        if k == 0:
            continue
        assert c.sim.model_max is not None
        ratio = c.sim.model_max / c.bound
        if ratio > 1 and not _n_of(k):
            exceeded.append(f"k_mp = {k:g}: {ratio:.2f}x")
        rows.append(
            [
                _gain_label(k),
                fmt(c.bound * 1e6, ".3f"),
                fmt(c.sim.model_max * 1e6, ".3f"),
                fmt(c.peak * 1e6, ".3f"),
                fmt(ratio, ".2f"),
                "yes" if ratio <= 1 else "no",
            ]
        )
    on_gains = [(cases[k].sim.model_max or math.nan) / cases[k].bound for k in cases if _n_of(k)]
    lo, hi = min(on_gains), max(on_gains)
    body = (
        "Open loop (u = r) and MRC (3.42) with k_mp = 1 and 100 as in the thesis, plus the (3.63) gain n = 5 "
        f"(k_mp = {n5:.4f}) next to 100. Bottom row: the model error e = y_m - y from the simulation, the "
        "closed-form piecewise solution (3.48)-(3.51) (`analytic.piecewise_response`, Figure 3.7) and the "
        "envelope +-(3.70) (`analytic.error_bound`). **The bound (3.70) is proved (Theorem 3.3) only for the "
        "gains (3.63), k_mp = (4 n^2 - 1)(1 - zeta^2)**; k_mp = 1 and 100 are not such gains, so on their "
        "panels the envelope is drawn for reference only.\n\n"
        + ctx.save(fig, "fig_3_16", "Figure 3.16")
        + "\n\nTheorem 3.3 check, max |e| over the run vs the bound (3.70):\n\n"
        + table(
            [
                "k_mp",
                "(3.70) bound (µm)",
                "max |e| sim (µm)",
                "max |e| (3.48)-(3.51) (µm)",
                "sim / bound",
                "within",
            ],
            rows,
        )
        + "\n\nOn the (3.63) gains the simulated error stays within the bound (ratio "
        f"{lo:.2f}{'' if round(lo, 2) == round(hi, 2) else f'-{hi:.2f}'}); off them it can exceed it "
        f"({', '.join(exceeded) or 'not in this sweep'}). Simulation and closed form agree closely."
    )
    if exceeded:
        ctx.finding(
            "Theorem 3.3's bound (3.70) holds in simulation only on the (3.63) gains: off them max |e| "
            f"exceeds it ({', '.join(exceeded)}), e.g. for the thesis's own Figure 3.16(b) gain k_mp = 1. "
            "The text also cites a 'Theorem 3.4' that does not exist (it means 3.3)."
        )
    return Section("Figure 3.16: MRC step with friction and the (3.70) error envelope", body)


def l2_closed_form(k_mp: float, duration: float) -> float:
    """l2 norm (m s^0.5) of the model error of MRC at ``k_mp`` over ``duration`` s, from the closed form
    (3.48)-(3.51) at F_c = 1.5 (Figure 3.17)."""
    grid = np.arange(0.0, duration, ANALYTIC_DT)
    return l2_norm(piecewise_response(grid, R, OMEGA, ZETA, k_mp, FC).e, ANALYTIC_DT)


def dense_gains(quick: bool) -> list[float]:
    """The k_mp grid of Figure 3.17's dense curve: geometric over 0.5-1000, and fine steps where the
    coarse sweep skips the rises (5-9 and 18-30)."""
    coarse = np.geomspace(0.5, 1000.0, 7 if quick else 31)
    fine = np.linspace(5.0, 9.0, 17)
    fine2 = np.empty(0) if quick else np.linspace(18.0, 30.0, 13)
    return sorted({round(float(k), 4) for k in np.concatenate([coarse, fine, fine2])})


def rises(ks: list[float], values: list[float]) -> list[tuple[float, float, float, float]]:
    """The stretches of ``ks`` (increasing) over which ``values`` increase: (k_from, value_from, k_to,
    value_to) for each run of consecutive increases."""
    out: list[tuple[float, float, float, float]] = []
    i = 0
    while i < len(ks) - 1:
        if values[i + 1] > values[i]:
            j = i + 1
            while j < len(ks) - 1 and values[j + 1] > values[j]:
                j += 1
            out.append((ks[i], values[i], ks[j], values[j]))
            i = j
        else:
            i += 1
    return out


def section_3_17(ctx: Context, cases: dict[float, MrcCase]) -> Section:
    """Figure 3.17: l2 norm of the model error vs k_mp, the sweep's gains simulated and a dense closed-form
    curve."""
    ks = [k for k in cases if k > 0]
    sim = [cases[k].sim.model_l2 or 0.0 for k in ks]
    closed = [cases[k].l2 for k in ks]
    duration = float(cases[ks[0]].sim.spec["duration"])
    dense = dense_gains(ctx.quick)
    dense_l2 = ctx.map(lambda k: l2_closed_form(k, duration), dense)
    fig, ax = figure()
    a = ax[0, 0]
    a.loglog(dense, [v * 1e6 for v in dense_l2], "-", lw=0.9, color="0.5", label="(3.48)-(3.51), dense")
    a.loglog(ks, [v * 1e6 for v in sim], "o", label="simulated")
    a.loglog(ks, [v * 1e6 for v in closed], "x", label="(3.48)-(3.51) closed form")
    a.set_xlabel("model reference gain k_mp (1)")
    a.set_ylabel("||e_y||_2 (µm s^0.5)")
    a.set_title(f"Figure 3.17: l2 norm of the model error vs k_mp (F_c = 1.5, {duration:.1f} s)", fontsize=10)
    a.legend()
    a.grid(True, which="both", alpha=0.3)
    up = rises(dense, dense_l2)
    rows = [
        [_gain_label(k), fmt(s * 1e6, ".4f"), fmt(c * 1e6, ".4f"), fmt((s - c) / c * 100, "+.2f")]
        for k, s, c in zip(ks, sim, closed, strict=True)
    ]
    times = f"{len(up)} time{'s' if len(up) > 1 else ''}"
    stretches = "; ".join(
        f"from {v0 * 1e6:.1f} at k_mp = {k0:.4g} to {v1 * 1e6:.1f} at {k1:.4g}" for k0, v0, k1, v1 in up
    )
    verdict = (
        "decreases monotonically over this grid, as the thesis states"
        if not up
        else "does **not** decrease monotonically, as the thesis states it does: it falls on the whole "
        f"(from {dense_l2[0] * 1e6:.1f} at k_mp = {dense[0]:g} to {dense_l2[-1] * 1e6:.2f} at {dense[-1]:g}) "
        f"but rises {times}: {stretches} µm s^0.5: a cyclic dependence on k_mp, which the thesis's plot "
        "samples too few gains to show"
    )
    body = (
        "l2 norm of e = y_m - y over the run (`metrics.l2_norm`), simulated at the sweep's gains and from "
        f"the closed form on a dense grid of {len(dense)} gains (`chapter3.l2_closed_form`; the two agree at "
        "the sweep's gains, table below). The thesis gives only the plot:\n\n"
        + table(["k_mp", "simulated (µm s^0.5)", "closed form (µm s^0.5)", "difference (%)"], rows)
        + f"\n\nOn the dense grid the norm {verdict}.\n\n"
        + ctx.save(fig, "fig_3_17", "Figure 3.17")
    )
    if up:
        ctx.finding(
            "Figure 3.17's claim that the l2 error decreases monotonically with k_mp is false in the model: "
            f"on a dense grid of gains it rises {times} ({stretches} µm s^0.5)."
        )
    return Section("Figure 3.17: l2 norm of the model error vs k_mp", body)


def section_3_19_3_20(ctx: Context, zv_fc: Run, zv_fv: Run) -> list[Section]:
    """Figures 3.19 (MRZV steady-state error, F_c = 1.5) and 3.20 (MRZV residual vibration, F_v = 20)."""
    ks = ctx.pick([0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0], [1.0, 10.0, 100.0])
    d19, d20 = ctx.pick(1.0, 0.8), ctx.pick(0.5, 0.3)
    r19 = ctx.map(lambda k: _fo("mrzv", d19, coulomb=FC, k_mp=k), ks)
    r20 = ctx.map(lambda k: _fo("mrzv", d20, viscous=FV_320, k_mp=k), ks)
    assert zv_fc.metrics is not None
    zv_err, zv_res = abs(zv_fc.metrics.steady_state_error), zv_fv.residual or 0.0
    errs = [abs(r.metrics.steady_state_error) if r.metrics else math.nan for r in r19]
    res = [r.residual if r.residual is not None else math.nan for r in r20]
    stick = [FC / (OMEGA**2 * (1 + k)) for k in ks]
    fig, ax = figure()
    a = ax[0, 0]
    a.loglog(ks, [max(e, 1e-12) * 1e6 for e in errs], "o-", label="MRZV simulated |r - y|")
    a.loglog(ks, [s * 1e6 for s in stick], "--", label="stick band F_c / (omega² (1 + k_mp))")
    a.axhline(zv_err * 1e6, color="gray", ls=":", label="ZV only (Figure 3.3)")
    a.set_xlabel("model reference gain k_mp (1)")
    a.set_ylabel("steady-state error (µm)")
    a.set_title("Figure 3.19: MRZV steady-state error vs k_mp (F_c = 1.5, F_v = 0)", fontsize=10)
    a.legend()
    a.grid(True, which="both", alpha=0.3)
    fig19 = ctx.save(fig, "fig_3_19", "Figure 3.19")
    fig, ax = figure()
    a = ax[0, 0]
    a.loglog(ks, [max(v, 1e-12) * 1e6 for v in res], "o-", label="MRZV simulated")
    a.axhline(zv_res * 1e6, color="gray", ls=":", label="ZV only (Figure 3.2, F_v = 20)")
    a.set_xlabel("model reference gain k_mp (1)")
    a.set_ylabel("residual vibration max |y - r| after t2 (µm)")
    a.set_title("Figure 3.20: MRZV residual vibration vs k_mp (F_v = 20, F_c = 0)", fontsize=10)
    a.legend()
    a.grid(True, which="both", alpha=0.3)
    fig20 = ctx.save(fig, "fig_3_20", "Figure 3.20")
    rows19 = [
        [fmt(k, "g"), fmt(e * 1e6, ".4g"), fmt(s * 1e6, ".4g"), fmt(zv_err / e if e > 0 else math.inf, ".3g")]
        for k, e, s in zip(ks, errs, stick, strict=True)
    ]
    rows20 = [
        [fmt(k, "g"), fmt(v * 1e6, ".4g"), fmt(zv_res / v if v > 0 else math.inf, ".3g")]
        for k, v in zip(ks, res, strict=True)
    ]
    inside = all(e <= s for e, s in zip(errs, stick, strict=True))
    rises19 = [f"{k:g}" for k, ea, eb in zip(ks[1:], errs, errs[1:], strict=False) if eb > ea]
    rises20 = [f"{k:g}" for k, ra, rb in zip(ks[1:], res, res[1:], strict=False) if rb > ra]
    body19 = (
        "MRZV (3.75): ZV (3.22) on the reference model, MRC on the plant with F_c = 1.5 m/s^2. At rest with "
        "y_m = r the plant sticks within F_c/(omega^2 (1 + k_mp)) of r ((3.43)), so the error bound falls as "
        f"1/(1 + k_mp). ZV alone leaves {zv_err * 1e6:.2f} µm. The thesis gives only the plot:\n\n"
        + table(["k_mp", "|r - y| (µm)", "stick band (µm)", "ZV-only / MRZV"], rows19)
        + f"\n\nEvery error is {'inside' if inside else 'NOT always inside'} the stick band. The trend "
        "follows 1/(1 + k_mp) but is not monotonic"
        + (f" (it rises at k_mp = {', '.join(rises19)})" if rises19 else "")
        + ": where in the band the plant comes to rest depends on its stick-slip history.\n\n"
        + fig19
    )
    body20 = (
        f"MRZV with F_v = 20 1/s and F_c = 0 (the ZV alone leaves {zv_res * 1e6:.2f} µm of residual "
        "vibration, Figure 3.2). The MRC makes the plant follow the nominal reference model, for which the "
        "shaper is exact, so the residual falls with k_mp. The thesis gives only the plot:\n\n"
        + table(["k_mp", "residual (µm)", "ZV-only / MRZV"], rows20)
        + (
            f"\n\nThe decrease is not monotonic (it rises at k_mp = {', '.join(rises20)}): the cyclic "
            "dependence on k_mp that the thesis's Chapter 8 mentions."
            if rises20
            else ""
        )
        + "\n\n"
        + fig20
    )
    return [
        Section("Figure 3.19: MRZV steady-state error vs k_mp", body19),
        Section("Figure 3.20: MRZV residual vibration vs k_mp", body20),
    ]


def sections(ctx: Context) -> list[Section]:
    """Chapter 3's sections."""
    out = [
        Section(
            "Chapter 3: ZV shaping and model reference control",
            "Friction oscillator (3.25) with omega = 100 rad/s, zeta = 0.03, r = 1 mm, simulated at 1 MHz "
            "(continuous-time results; see the module notes on sampling).",
            level=2,
        ),
        section_322(ctx),
    ]
    s32, fv_runs = section_3_2(ctx)
    s33, zv_fc = section_3_3_3_4(ctx)
    cases = mrc_sweep(ctx)
    out += [s32, *s33, section_3_16(ctx, cases), section_3_17(ctx, cases)]
    out += section_3_19_3_20(ctx, zv_fc, fv_runs[FV_320])
    return out
