"""Chapter 5: the piezo nano-positioner: the PI grid of Table 5.2 (beside the experimental Table 7.6)
and the ZV shapers of Tables 5.3/5.4, (5.12) and (5.13).

The plant is the open-loop actuator whose loop ``u = r - 0.3 y`` is the identified model (5.4);
simulations run at 1 MHz (the P loop is unstable at 10 kHz, |z| = 1.015).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from reproduce.report import UNSTABLE_SAMPLED, Context, Run, Section, delta, figure, fmt, run, scenario, table
from simulation.analysis import closed_loop, modes
from simulation.controllers.base import LinearModel
from simulation.controllers.piezo import MODE_1, MODE_3
from simulation.plants.piezo_cruciform import PiezoCruciformParams, closed_loop_matrices
from simulation.scenario import prepare
from simulation.shapers import Impulses, convolve, digitize, zv

PLANT = "piezo_cruciform"
RATE = 1e6  # Hz
STEP = 1e-6  # m, Table 5.2
KPS = (-0.5, 0.1, 0.3, 0.5, 5.0)
KIS = (125.0, 333.0, 1000.0, 3000.0)
THESIS_76: dict[float, tuple[float | None, ...]] = {  # experimental RMSE (µm), None = 'Unstable'; Kp columns
    125.0: (None, 0.4453, 0.3912, 0.4224, 0.9839),
    333.0: (1.0072, 0.2695, 0.2415, 0.2551, None),
    1000.0: (0.6744, 0.1645, 0.1570, 0.1573, None),
    3000.0: (0.4668, 0.4046, 0.3957, 0.4210, None),
}
THESIS_52: dict[float, tuple[float | None, ...]] = {  # simulated RMSE (µm), None = 'Unstable'; Kp columns
    125.0: (None, 0.3666, 0.3284, 0.3092, 0.3802),
    333.0: (None, 0.2753, 0.2557, 0.2561, 0.4022),
    1000.0: (None, None, None, None, 0.5036),
    3000.0: (None, None, None, None, None),
}
THESIS_53 = {"t12": 9.17e-4, "A11": 0.5627, "A12": 0.4373, "t22": 3.05e-4, "A21": 0.5036, "A22": 0.4961}
THESIS_54 = ((0.0, 0.2834), (3.05e-4, 0.2792), (9.17e-4, 0.2202), (12.22e-4, 0.2169))
THESIS_513 = ((0, 0.2836), (3, 0.5627), (9, 0.7831), (12, 1.0))  # (sample at 10 kHz, level / r)
THESIS_512_B = (0.1918, -0.1172, -0.1217, 0.1825)  # r~(n-1..n-4)
THESIS_512_A = (2.855, -3.81, 2.782, -0.9368)  # y_m(n-1..n-4)


def single_mode_shapers() -> tuple[Impulses, Impulses]:
    """Table 5.3: ZV shapers of the first and third harmonic modes of Table 5.1."""
    return zv(MODE_1.omega_n, MODE_1.zeta), zv(MODE_3.omega_n, MODE_3.zeta)


def two_mode_shaper() -> Impulses:
    """Table 5.4: the two single-mode shapers convolved."""
    return convolve(*single_mode_shapers())


def identified_modes() -> list[tuple[float, float]]:
    """(omega_n, zeta) of the two modes of the identified matrix (5.4) itself, first mode first."""
    a, b, c = closed_loop_matrices(PiezoCruciformParams())
    found = modes(LinearModel(a, b[:, 0], c[0]))
    return sorted((m.omega_n, m.zeta) for m in found)


def identified_dc_gain() -> float:
    """DC gain of the identified P loop (5.4)/(5.5): D_1 + D_2."""
    a, b, c = closed_loop_matrices(PiezoCruciformParams())
    return LinearModel(a, b[:, 0], c[0]).dc_gain


@dataclass(frozen=True)
class PiCell:
    """One cell of Table 5.2: linear verdicts and the simulated 1 µm step (RMSE over 0.2 s)."""

    kp: float
    ki: float
    stable: bool  # continuous-time closed-loop poles (`analysis.closed_loop`, as `linearize` reports them)
    sampled_stable: bool  # zero-order-hold loop at 1 MHz
    max_real: float  # 1/s, rightmost continuous pole
    max_z: float  # largest |z| of the sampled loop
    sim: Run

    @property
    def sampled_diverges(self) -> bool:
        """Continuous loop stable, but the sampled loop (or the simulated run) diverges."""
        return self.stable and not (self.sim.stable and self.sampled_stable)

    @property
    def rmse(self) -> float | None:
        """Simulated RMSE (5.7) in µm; None where the continuous or the sampled loop is unstable."""
        if not self.stable or self.sampled_diverges or self.sim.metrics is None:
            return None
        return self.sim.metrics.rmse * 1e6

    @property
    def label(self) -> str:
        """The cell as Table 5.2 prints it: RMSE in µm, 'Unstable', or 'unstable (sampled)' (never a
        number for a diverged run)."""
        if not self.stable:
            return "Unstable"
        if self.sampled_diverges:
            return f"{UNSTABLE_SAMPLED} ‡"
        return fmt(self.rmse, ".4f")


def pi_cell(kp: float, ki: float) -> PiCell:
    """Linearize and simulate PI (5.6) with gains ``kp``, ``ki`` on a 1 µm step."""
    spec = scenario(PLANT, "pi", STEP, 0.2, controller_params={"kp": kp, "ki": ki}, rate=RATE)
    prepared = prepare(spec)
    loop = closed_loop(prepared.plant, prepared.design, RATE)
    poles, zpoles = np.linalg.eigvals(loop.continuous.a), np.linalg.eigvals(loop.a_d)
    stable, sampled = bool(np.all(poles.real < 0)), bool(np.all(np.abs(zpoles) < 1))
    return PiCell(
        kp, ki, stable, sampled, float(np.max(poles.real)), float(np.max(np.abs(zpoles))), run(spec)
    )


def table_5_2(ctx: Context) -> dict[tuple[float, float], PiCell]:
    """The full Table 5.2 grid, keyed by (Kp, Ki)."""
    keys = [(kp, ki) for ki in KIS for kp in KPS]
    return dict(zip(keys, ctx.map(lambda key: pi_cell(*key), keys), strict=True))


def section_table_5_2(ctx: Context) -> Section:
    """Table 5.2 (simulated PI RMSE grid) beside the experimental Table 7.6."""
    cells = table_5_2(ctx)
    sim_rows, exp_rows, diff_rows, th52_rows, diff52_rows = [], [], [], [], []
    for ki in KIS:
        sim_rows.append([f"{ki:g}", *(cells[kp, ki].label for kp in KPS)])
        th52_rows.append([f"{ki:g}", *(fmt(v, ".4f") if v else "Unstable" for v in THESIS_52[ki])])
        diff52_rows.append(
            [
                f"{ki:g}",
                *(
                    delta(cells[kp, ki].rmse, v)
                    if v is not None and cells[kp, ki].rmse is not None
                    else f"verdicts {'agree' if (v is None) == (cells[kp, ki].rmse is None) else 'differ'}"
                    for kp, v in zip(KPS, THESIS_52[ki], strict=True)
                ),
            ]
        )
        exp_rows.append([f"{ki:g}", *(fmt(v, ".4f") if v else "Unstable" for v in THESIS_76[ki])])
        diffs = []
        for kp, exp in zip(KPS, THESIS_76[ki], strict=True):
            c = cells[kp, ki]
            ok = c.rmse is not None and c.sim.stable
            if ok and exp is not None:
                diffs.append(delta(c.rmse, exp))
            else:
                diffs.append(f"verdicts {'agree' if (exp is None) == (not ok) else 'differ'}")
        diff_rows.append([f"{ki:g}", *diffs])
    best = min(
        (c for c in cells.values() if c.sim.stable), key=lambda c: math.inf if c.rmse is None else c.rmse
    )
    odd = [c for c in cells.values() if c.sampled_diverges]
    notes = "".join(
        f" ‡ Kp = {c.kp:g}, Ki = {c.ki:g}: continuous poles stable (rightmost {c.max_real:.1f} 1/s) but the "
        f"1 MHz sampled loop is not (largest |z| {c.max_z:.7f}), so the simulated response diverges: no "
        "RMSE is given for it."
        for c in odd
    )
    headers = ["Ki \\ Kp", *(f"{kp:g}" for kp in KPS)]
    fig, ax = figure(width=8.5)
    a = ax[0, 0]
    for j, kp in enumerate(KPS):
        ys = [
            math.nan if cells[kp, ki].rmse is None or not cells[kp, ki].sim.stable else cells[kp, ki].rmse
            for ki in KIS
        ]
        line = a.semilogx(KIS, ys, "o-", label=f"Kp = {kp:g} simulated")[0]
        measured = [v if v is not None else math.nan for v in (THESIS_76[ki][j] for ki in KIS)]
        a.semilogx(KIS, measured, "x--", color=line.get_color(), label=f"Kp = {kp:g} thesis (exp.)")
    a.set_xlabel("integral gain Ki (1/s)")
    a.set_ylabel("RMSE over 0.2 s (µm)")
    a.set_xticks(KIS, [f"{ki:g}" for ki in KIS])
    a.set_title("Table 5.2 / Figure 7.10: PI RMSE vs Ki, 1 µm step")
    a.legend(fontsize=7, ncol=2)
    a.grid(True, which="both", alpha=0.3)
    body = (
        "PI (5.6) u = Kp (r - y) + Ki int(r - y) on the plant whose P loop is (5.4). 'Unstable' where the "
        "continuous closed-loop poles (`analysis.closed_loop`, the model behind `linearize`) are not all in "
        "the left half plane; otherwise the RMSE (5.7) in µm of a simulated 1 µm step over 0.2 s at 1 "
        "MHz.\n\nSimulated (this library):\n\n"
        + table(headers, sim_rows)
        + f"\n\n{notes.strip()}\n\nSimulated Table 5.2 (thesis):\n\n"
        + table(headers, th52_rows)
        + "\n\nDifference this library - thesis Table 5.2 (µm):\n\n"
        + table(headers, diff52_rows)
        + "\n\nExperimental Table 7.6 (thesis):\n\n"
        + table(headers, exp_rows)
        + "\n\nDifference simulated - experimental (µm):\n\n"
        + table(headers, diff_rows)
        + f"\n\nSimulated optimum: Kp = {best.kp:g}, Ki = {best.ki:g} (RMSE {fmt(best.rmse, '.4f')} µm); Kp "
        f"= 0.3, Ki = 333 gives {cells[0.3, 333.0].label} µm. The thesis states the simulated optimum is Kp "
        "= 0.3, Ki = 333 and the experimental one Kp = 0.3, Ki = 1000 (Table 7.6's minimum 0.1570).\n\n"
        + ctx.save(fig, "fig_5_table_5_2", "Table 5.2")
    )
    unstable_1000 = [f"Kp = {kp:g}" for kp in KPS if not cells[kp, 1000.0].stable]
    ratios = [
        exp / sim
        for ki in KIS
        for kp, exp in zip(KPS, THESIS_76[ki], strict=True)
        if exp is not None and (sim := cells[kp, ki].rmse) is not None and cells[kp, ki].sim.stable
    ]
    ctx.finding(
        "Table 5.2 vs 7.6: on the identified model (5.4), Ki = 1000 is unstable for "
        f"{', '.join(unstable_1000)} (and Ki = 3000 for every Kp) even in continuous time, yet the "
        "experiment ran them with the best RMSEs (0.157 µm); Kp = -0.5 is unstable at every Ki in simulation "
        f"but ran at Ki >= 333 in the experiment. Simulated optimum Kp = {best.kp:g}, Ki = {best.ki:g} "
        f"({fmt(best.rmse, '.4f')} µm) vs the thesis's stated simulated optimum Kp = 0.3, Ki = 333 "
        f"({cells[0.3, 333.0].label} µm here). The experimental RMSEs are "
        f"{min(ratios):.1f}-{max(ratios):.1f}x the simulated ones where both are stable."
    )
    return Section("Table 5.2 (simulated PI RMSE) beside Table 7.6 (experimental)", body)


def _zoh_512() -> tuple[np.ndarray, np.ndarray]:
    """(5.12)'s coefficients from our ZOH discretization of (5.4) at 10 kHz: (b1..b4, -a1..-a4)."""
    a, b, c = closed_loop_matrices(PiezoCruciformParams())
    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, np.zeros((1, 1))), 1e-4, method="zoh")
    num, den = signal.ss2tf(ad, bd, cd, dd)
    return np.asarray(num[0][1:]), -np.asarray(den[1:])


def section_tables_5_3_5_4(ctx: Context) -> Section:
    """Tables 5.3 (single-mode ZV) and 5.4 (2-mode ZV), with (5.13) and (5.12) checks."""
    s1, s3 = single_mode_shapers()
    (w1, z1), (w3, z3) = identified_modes()
    a1, a3 = zv(w1, z1), zv(w3, z3)
    comp = {"t12": s1.times[1], "A11": s1.amplitudes[0], "A12": s1.amplitudes[1]}
    comp |= {"t22": s3.times[1], "A21": s3.amplitudes[0], "A22": s3.amplitudes[1]}
    alt = {"t12": a1.times[1], "A11": a1.amplitudes[0], "A12": a1.amplitudes[1]}
    alt |= {"t22": a3.times[1], "A21": a3.amplitudes[0], "A22": a3.amplitudes[1]}
    spec = {k: (".4e" if k.startswith("t") else ".4f") for k in comp}
    rows53 = [
        [
            k + (" (s)" if k.startswith("t") else ""),
            fmt(comp[k], spec[k]),
            fmt(THESIS_53[k], spec[k]),
            delta(comp[k], THESIS_53[k], "+.2e" if k.startswith("t") else "+.4f"),
            fmt(alt[k], spec[k]),
            delta(alt[k], THESIS_53[k], "+.2e" if k.startswith("t") else "+.4f"),
        ]
        for k in comp
    ]
    two, two_alt = two_mode_shaper(), convolve(a1, a3)
    rows54 = [
        [
            f"{i + 1}",
            fmt(t * 1e4, ".3f"),
            fmt(th_t * 1e4, ".2f"),
            fmt(c, ".4f"),
            fmt(th_c, ".4f"),
            delta(c, th_c),
            fmt(ta * 1e4, ".3f"),
            fmt(ca, ".4f"),
        ]
        for i, (t, c, ta, ca, (th_t, th_c)) in enumerate(
            zip(two.times, two.amplitudes, two_alt.times, two_alt.amplitudes, THESIS_54, strict=True)
        )
    ]
    delays, amps = digitize(two, 1e4)
    levels = np.cumsum(amps)
    rows513 = [
        [str(int(d)), fmt(lv, ".4f"), f"{th_n}", fmt(th_l, ".4f"), delta(float(lv), th_l)]
        for d, lv, (th_n, th_l) in zip(delays, levels, THESIS_513, strict=True)
    ]
    b_zoh, a_zoh = _zoh_512()
    rows512 = [
        [
            f"r~(n-{i + 1})",
            fmt(b_zoh[i], ".4f"),
            fmt(THESIS_512_B[i], ".4f"),
            delta(float(b_zoh[i]), THESIS_512_B[i]),
        ]
        for i in range(4)
    ] + [
        [
            f"y_m(n-{i + 1})",
            fmt(a_zoh[i], ".4f"),
            fmt(THESIS_512_A[i], ".4f"),
            delta(float(a_zoh[i]), THESIS_512_A[i]),
        ]
        for i in range(4)
    ]
    dc = float(np.sum(b_zoh) / (1 - np.sum(a_zoh)))
    a54, b54, c54 = closed_loop_matrices(PiezoCruciformParams())
    dc54 = LinearModel(a54, b54[:, 0], c54[0]).dc_gain
    d1, d2 = b54[2, 0] / -a54[2, 0], b54[3, 0] / -a54[3, 1]
    dc_thesis = sum(THESIS_512_B) / (1 - sum(THESIS_512_A))
    zvp = run(scenario(PLANT, "zvp", STEP, 0.004, rate=RATE))
    p = run(scenario(PLANT, "p", STEP, 0.004, rate=RATE))
    fig, ax = figure(1, 2, width=12.0, height=4.2)
    t_c = np.linspace(0, 1.6e-3, 1601)
    stair = np.array([two.amplitudes[two.times <= t + 1e-12].sum() for t in t_c])
    ax[0, 0].step(t_c * 1e3, stair, where="post", label="2-mode ZV (Table 5.4), continuous")
    ax[0, 0].step(delays / 10.0, levels, "o--", where="post", label="digitized at 10 kHz, (5.13)")
    ax[0, 0].plot([n / 10.0 for n, _ in THESIS_513], [lv for _, lv in THESIS_513], "x", label="thesis (5.13)")
    ax[0, 0].set_xlabel("time (ms)")
    ax[0, 0].set_ylabel("command / r (1)")
    ax[0, 0].set_title("Figure 5.3: 2-mode ZV staircase command")
    ax[0, 1].plot(p.t * 1e3, p.y * 1e6, label="P loop (5.4), unshaped")
    ax[0, 1].plot(zvp.t * 1e3, zvp.y * 1e6, label="P loop + 2-mode ZV (zvp)")
    ax[0, 1].axhline(1.0, color="k", lw=0.8, label="set point 1 µm")
    ax[0, 1].set_xlabel("time (ms)")
    ax[0, 1].set_ylabel("position (µm)")
    ax[0, 1].set_title("1 µm step at 1 MHz: (5.4) has DC gain 1.234")
    for a in ax[0]:
        a.legend(fontsize=8)
        a.grid(True, alpha=0.3)
    body = (
        "Single-mode ZV (5.9)/(5.10) for each mode of Table 5.1 (omega_1 = 3436.9, zeta_1 = 0.08; omega_2 = "
        "10264, zeta_2 = 0.0046), and, for comparison, for the modes of the matrix (5.4) itself (omega_1 = "
        f"{w1:.1f}, zeta_1 = {z1:.5f}; omega_2 = {w3:.1f}, zeta_2 = {z3:.5f}).\n\nTable 5.3:\n\n"
        + table(["quantity", "from Table 5.1", "thesis", "diff", "from (5.4)", "diff"], rows53)
        + "\n\nTable 5.4 (the two convolved; times in 1e-4 s):\n\n"
        + table(
            [
                "i",
                "t_i Table 5.1",
                "thesis t_i",
                "C_i Table 5.1",
                "thesis C_i",
                "diff",
                "t_i (5.4)",
                "C_i (5.4)",
            ],
            rows54,
        )
        + "\n\n(5.13): the shaper digitized at 10 kHz (`shapers.digitize`), cumulative levels:\n\n"
        + table(["sample", "level / r", "thesis sample", "thesis level", "diff"], rows513)
        + "\n\n(5.12): the reference-model recursion from our zero-order-hold discretization of (5.4) at 10 "
        "kHz (`scipy.signal.cont2discrete`):\n\n"
        + table(["coefficient of", "ZOH of (5.4)", "thesis (5.12)", "diff"], rows512)
        + f"\n\nDC gain of the recursion: ZOH {dc:.4f}, thesis coefficients {dc_thesis:.4f}: both are the DC "
        f"gain {dc54:.4f} of (5.4) = D_1 + D_2 with D_i = b_i/omega_i^2 of the matrix.\n\n"
        + ctx.save(fig, "fig_5_3", "Figure 5.3")
    )
    ctx.finding(
        f"Table 5.1 contradicts (5.4): (5.4) gives omega_1 = {w1:.1f} (Table: 3436.9), omega_2 = {w3:.1f} "
        f"(10264), zeta_2 = {z3:.4f} (0.0046) and drive gains D_1 = {d1:.3f}, D_2 = {d2:.3f} (Table: 4.3332, "
        "1.3); Table 5.1 also labels zeta_2 as zeta_1. Table 5.3's t22 = 3.05e-4 s and Table 5.4's t_4 = "
        f"12.22e-4 s match (5.4)'s omega_2 ({a3.times[1]:.4e} s), not Table 5.1's ({s3.times[1]:.4e} s); A21 "
        f"= 0.5036 is Table 5.1's design ({s3.amplitudes[0]:.4f}; (5.4): {a3.amplitudes[0]:.4f}) but A22 = "
        f"0.4961 is (5.4)'s ({a3.amplitudes[1]:.4f}; Table 5.1: {s3.amplitudes[1]:.4f}), so A21 + A22 = "
        f"0.9997. (5.13)'s first level 0.2836 is the (5.4) design ({two_alt.amplitudes[0]:.4f}), not Table "
        "5.4's 0.2834, and its ranges '[0, 9)', '[0, 12)' should start at 3 and 9. Section 5.2.3 cites Table "
        "5.3 for the 2-mode shaper (it is Table 5.4)."
    )
    ctx.finding(
        "(5.12)'s reference-model recursion is close to the ZOH discretization of (5.4) at 10 kHz (largest "
        "coefficient difference "
        f"{max(np.max(np.abs(b_zoh - THESIS_512_B)), np.max(np.abs(a_zoh - THESIS_512_A))):.4f}) and has DC "
        f"gain {dc_thesis:.3f}: with the integral of y_m - y, MRZV must settle at {dc_thesis:.3f} r, which "
        "contradicts Table 7.7's MRZV steady-state errors of about 0."
    )
    return Section("Tables 5.3 and 5.4: single-mode and 2-mode ZV shapers", body)


def sections(ctx: Context) -> list[Section]:
    """Chapter 5's sections."""
    return [
        Section(
            "Chapter 5: cruciform piezoelectric nano-positioner",
            "Plant: the open-loop actuator whose loop u = r - 0.3 y is (5.4); simulated at 1 MHz.",
            level=2,
        ),
        section_table_5_2(ctx),
        section_tables_5_3_5_4(ctx),
    ]
