"""Chapter 4: the dual solenoid's balance loop (4.39), its transfer function (4.41), the numerical
linearization of (4.20), and the shapers of Tables 4.1-4.3.

Positions are the library's centred ``x`` (m) in the code and the thesis's ``x' = x + 1.5 mm`` (7.1)
in the tables. The on-off steps of Table 4.1 use ``F_c = 1.3 m/s^2``, the friction the thesis
identified from its on-off experiments (Section 7.1.1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from reproduce.report import DASH, Context, Run, Section, delta, figure, fmt, run, scenario, table
from simulation.analysis import linearize, shaped_settling_time
from simulation.compiled import discretize
from simulation.controllers.base import LinearModel, dominant_pair
from simulation.controllers.solenoid import balance_model
from simulation.plants.dual_solenoid import DualSolenoidParams
from simulation.shapers import Impulses, from_step, zv

PLANT = "dual_solenoid"
BAL, K, K_MO = 4.0, 7500.0, 0.8615  # (7.3)
X_OFFSET = 1.5e-3  # m, x' = x + 1.5 mm (7.1)
X0_PRIME = 0.85e-3  # m, initial position of Chapter 7 and Table 4.1
SETPOINTS_PRIME = (1.5e-3, 1.65e-3, 1.8e-3)  # m, Table 4.1
OVERSHOOT_443 = 0.4079  # (4.43), the on-off overshoot the thesis measured from Figure 4.4
T2_OFFSET = 0.008  # s, (4.47)
ONOFF_RATE = 500.0  # Hz, Section 4.4.1
ONOFF_FC = 1.3  # m/s^2, Section 7.1.1
K_TABLE_43 = (5000.0, 6000.0, 7000.0, 7500.0, 8000.0, 9000.0, 10000.0)
THESIS_41 = {1.5: (1.3117, 0.1883, 0.038), 1.65: (1.4182, 0.2318, 0.046), 1.8: (1.5248, 0.2752, 0.052)}
THESIS_443 = (0.7103, 0.2897, 0.052)  # A1, A2, t2 (4.43)/(4.44)
THESIS_EIG = (-886.63, complex(-3.43, 100.41), complex(-3.43, -100.41))  # printed after (4.39)
# (4.41) as printed: 11.33/(s + 886.63) + (-11.33 s + 99.66)/((s + 3.43)^2 + 100.41^2)
THESIS_441 = {"r": 11.33, "p": 886.63, "b1": -11.33, "b0": 99.66, "sigma": 3.43, "omega_d": 100.41}
THESIS_42 = {"t1 (s)": 0.0, "t2 (s)": 0.0313, "A1": 0.5268, "A2": 0.4732}
THESIS_43 = {6000.0: 0.0337, 7500.0: 0.0298, 9000.0: 0.0276}  # settling (2 %) of the reference model, s
NOT_PRINTED = "not in Table 4.3"
ComplexArray = NDArray[np.complex128]


def reference_model(k: float = K, k_mo: float = K_MO) -> LinearModel:
    """The balance-controlled third-order model (4.39) with the parameters (4.24), Bal = 4 V."""
    return balance_model(DualSolenoidParams(), BAL, k, k_mo)


def eigenvalues(k: float = K) -> ComplexArray:
    """Eigenvalues of (4.39) (1/s), fastest real pole first, then the complex pair."""
    poles = np.linalg.eigvals(reference_model(k).a).astype(np.complex128)
    return poles[np.argsort(poles.real)]


def partial_fractions(k: float = K) -> tuple[ComplexArray, ComplexArray, NDArray[np.float64]]:
    """(4.41): residues, poles and direct term of ``C (sI - A)^-1 B`` of (4.39)-(4.40) "
    "(scipy.signal.residue)."""
    num, den = polynomial(k)
    res, poles, direct = signal.residue(num, den)
    return res.astype(np.complex128), poles.astype(np.complex128), np.asarray(direct, dtype=np.float64)


def polynomial(k: float = K) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Numerator and denominator of the transfer function of (4.39)-(4.40), round-off terms removed."""
    m = reference_model(k)
    num, den = signal.ss2tf(m.a, m.b[:, None], m.c[None, :], np.zeros((1, 1)))
    n = np.where(np.abs(num[0]) < 1e-9 * np.max(np.abs(num[0])), 0.0, num[0])
    return np.trim_zeros(n, "f"), np.asarray(den, dtype=np.float64)


def dc_gain_441(b0: float = THESIS_441["b0"]) -> float:
    """G(0) of (4.41) as printed, with the constant ``b0`` of the pair's numerator: the balance loop's DC
    gain is 1 (K_MO = 0.8615), which needs b0 = 9966.2, not the printed 99.66."""
    t = THESIS_441
    return t["r"] / t["p"] + b0 / (t["sigma"] ** 2 + t["omega_d"] ** 2)


def table_4_2(k: float = K) -> Impulses:
    """Table 4.2: the ZV shaper of the dominant mode of (4.39)."""
    return zv(*dominant_pair(reference_model(k)))


@dataclass(frozen=True)
class OnOffStep:
    """A simulated on-off step from x' = 0.85 mm: its peak time (s) and overshoot (fraction)."""

    setpoint_prime: float
    rate: float
    coulomb: float
    peak_time: float
    overshoot: float
    run: Run


def on_off_step(setpoint_prime: float, rate: float = ONOFF_RATE, coulomb: float = ONOFF_FC) -> OnOffStep:
    """Simulate the on-off step (4.25)/(4.26) with the parameters (7.2) and measure t_p and overshoot."""
    spec = scenario(
        PLANT,
        "on_off",
        setpoint_prime - X_OFFSET,
        0.5,
        plant_params={"coulomb": coulomb},
        initial=X0_PRIME - X_OFFSET,
        rate=rate,
        band=0.1,
    )
    r = run(spec)
    assert r.metrics is not None and r.metrics.peak_time is not None, "the on-off step must overshoot"
    return OnOffStep(setpoint_prime, rate, coulomb, r.metrics.peak_time, r.metrics.overshoot_percent / 100, r)


@dataclass(frozen=True)
class ZvooRow:
    """One row of Table 4.1 (x' coordinates, m and s) and the step it was designed from."""

    setpoint_prime: float
    a1_prime: float
    a2_prime: float
    t2: float
    step: OnOffStep


def zvoo_row(step: OnOffStep) -> ZvooRow:
    """(4.43)-(4.47): A1 from the overshoot 0.4079, A1' = A1 (r - x0) + x0, A2' = r - A1', t2 = t_p - "
    "0.008."""
    a1 = float(from_step(OVERSHOOT_443, step.peak_time).amplitudes[0])
    a1_prime = a1 * (step.setpoint_prime - X0_PRIME) + X0_PRIME
    return ZvooRow(
        step.setpoint_prime, a1_prime, step.setpoint_prime - a1_prime, step.peak_time - T2_OFFSET, step
    )


def table_4_1(ctx: Context, rate: float = ONOFF_RATE, coulomb: float = ONOFF_FC) -> list[ZvooRow]:
    """Table 4.1 from simulated on-off steps at ``rate`` (Hz) with friction ``coulomb`` (m/s^2)."""
    return [zvoo_row(s) for s in ctx.map(lambda sp: on_off_step(sp, rate, coulomb), SETPOINTS_PRIME)]


def zvoo_params(row: ZvooRow) -> dict[str, float]:
    """The library's ``zvoo`` parameters that realise a Table 4.1 row."""
    return {"overshoot": OVERSHOOT_443, "peak_time": row.step.peak_time, "t2_offset": T2_OFFSET}


def _complex(z: complex, digits: int = 4) -> str:
    sign = "+" if z.imag >= 0 else "-"
    return (
        f"{z.real:.{digits}f} {sign} {abs(z.imag):.{digits}f}j" if abs(z.imag) > 0 else f"{z.real:.{digits}f}"
    )


def section_eigenvalues(ctx: Context) -> Section:
    """Eigenvalues of (4.39) for Bal = 4, K = 7500, K_MO = 0.8615."""
    rows = []
    for p, th in zip(eigenvalues(), sorted(THESIS_EIG, key=lambda z: (z.real, -z.imag)), strict=True):
        wn = abs(p)
        p_ = p if p.imag == 0 or (p.imag > 0) == (th.imag > 0) else p.conjugate()
        rows.append([_complex(p_), fmt(wn, ".2f"), fmt(-p.real / wn, ".4f"), _complex(th, 2)])
    m = reference_model()
    body = (
        "A of (4.39) with the identified parameters (4.24) (d = 3.85 mm, R = 100 ohm, beta_0 = 4.4e-4, m = "
        "0.015 kg, F_v = 18.5) and Bal = 4 V, K = 7500, K_MO = 0.8615 "
        "(`controllers.solenoid.balance_model`):\n\n"
        + table(["eigenvalue (1/s)", "|p| (rad/s)", "damping ratio", "thesis"], rows)
        + "\n\nOne fast real pole and a lightly damped pair: underdamped, as the thesis says. The DC gain -C "
        f"A^-1 B is {m.dc_gain:.5f}: K_MO = 0.8615 is the modify gain that makes it 1."
    )
    return Section("Eigenvalues of (4.39) for Bal = 4, K = 7500, K_MO = 0.8615", body)


def section_transfer_function(ctx: Context) -> Section:
    """(4.41): the transfer function in partial fractions."""
    num, den = polynomial()
    res, poles, direct = partial_fractions()
    terms = [[_complex(p), _complex(r)] for r, p in zip(res, poles, strict=True)]
    th = THESIS_441
    b0 = next(-2 * (r * np.conj(p)).real for r, p in zip(res, poles, strict=True) if p.imag > 0)
    pair = [(r, p) for r, p in zip(res, poles, strict=True) if p.imag > 0]
    real = [(r, p) for r, p in zip(res, poles, strict=True) if p.imag == 0]
    text = " + ".join(f"{r.real:.4f}/(s + {-p.real:.4f})" for r, p in real)
    for r, p in pair:
        b1, b0 = 2 * r.real, -2 * (r * np.conj(p)).real
        text += f" + ({b1:.4f} s + {b0:.2f})/(s^2 + {-2 * p.real:.4f} s + {abs(p) ** 2:.2f})"
    body = (
        "G(s) = C (sI - A)^-1 B of (4.39)-(4.40), `scipy.signal.ss2tf` then `scipy.signal.residue`:\n\nN(s) "
        f"= {' '.join(f'{c:.6g}' for c in num)} (coefficients, highest power first), D(s) = "
        f"{' '.join(f'{c:.6g}' for c in den)}.\n\n"
        + table(["pole p_i (1/s)", "residue r_i"], terms)
        + f"\n\nG(s) = sum r_i/(s - p_i), direct term {direct.tolist() or 0}; with the complex pair "
        f"combined:\n\n`G(s) = {text}`\n\nG(0) = {num[-1] / den[-1]:.5f}.\n\nThesis (4.41): `G(s) = "
        f"{th['r']}/(s + {th['p']}) + ({th['b1']} s + {th['b0']})/((s + {th['sigma']})^2 + "
        f"{th['omega_d']}^2)`. Residue, poles and the s coefficient agree to its rounding; the constant "
        f"{th['b0']} does not: computed {b0:.1f}. **Misprint**: with {th['b0']} the printed G(0) is "
        f"{dc_gain_441():.4f}, while the loop's DC gain is 1 (K_MO = 0.8615 is chosen for it, and (4.39) "
        f"gives {num[-1] / den[-1]:.5f}); with 9966.2 the printed form gives G(0) = "
        f"{dc_gain_441(9966.2):.4f}. 99.66 is 9966.2 with the decimal point moved two places."
    )
    return Section("Transfer function (4.41) in partial fractions", body)


def partial_fractions_constant(k: float = K) -> float:
    """The constant b0 of the complex pair's numerator (b1 s + b0) in (4.41), computed from (4.39)."""
    res, poles, _ = partial_fractions(k)
    return float(next(-2 * (r * np.conj(p)).real for r, p in zip(res, poles, strict=True) if p.imag > 0))


def section_linearization(ctx: Context) -> Section:
    """The numerical linearization of the nonlinear model (4.20) with balance control vs (4.39)."""
    request = {
        "plant": {"model": PLANT},
        "controller": {"name": "balance", "params": {"bal": BAL, "k": K, "k_mo": K_MO}},
    }
    lin = {rate: linearize({**request, "sample_rate": rate}) for rate in (ONOFF_RATE, 10_000.0)}
    poles = [complex(re, im) for re, im in lin[10_000.0]["poles"]]
    ref = eigenvalues()
    rows, used = [], set()
    for p in ref:
        j = min((i for i in range(len(poles)) if i not in used), key=lambda i: abs(poles[i] - p))
        used.add(j)
        rows.append([_complex(p), _complex(poles[j]), fmt(abs(poles[j] - p), ".2e")])
    extra = [poles[i] for i in range(len(poles)) if i not in used]
    common = -DualSolenoidParams().resistance * DualSolenoidParams().d / DualSolenoidParams().beta0
    rows += [[DASH, _complex(p), f"common-mode current, -R d/beta_0 = {common:.1f}"] for p in extra]
    z500, z10k = (lin[r]["max_discrete_pole_magnitude"] for r in (ONOFF_RATE, 10_000.0))
    wn, zeta = dominant_pair(reference_model())
    body = (
        "`simulation.analysis.linearize` differentiates the nonlinear model (4.20) numerically about x = 0 "
        "with the balance law (4.27)/(4.28) closed (Coulomb friction ignored, (4.22)):\n\n"
        + table(["(4.39) eigenvalue", "linearized (4.20) pole", "|difference|"], rows)
        + "\n\nThe fourth-order linearization keeps i1 and i2; (4.39) keeps only x3 = i2 - i1, so the extra "
        "pole is the common mode i1 + i2, which the differential input cannot reach. DC gain: linearized "
        f"{lin[10_000.0]['dc_gain']:.6f}, (4.39) {reference_model().dc_gain:.6f}. The equilibrium current is "
        "Bal/R (as (4.29) and the entries of (4.39) imply; (4.32)'s u = Bal sqrt(2) is not used by "
        f"(4.39)).\n\nSampled with zero-order hold: largest |z| = {z10k:.5f} at 10 kHz (stable) but "
        f"{z500:.5f} at 500 Hz: **the linear balance loop is unstable at the thesis's 500 Hz** (the hold "
        f"removes about omega T / 2 = {wn / ONOFF_RATE / 2:.3f} of damping from a zeta = {zeta:.4f} mode). "
        "In the 500 Hz runs of Chapter 7 Coulomb friction stops the slowly growing oscillation."
    )
    ctx.finding(
        f"(4.41) prints the constant of the complex pair's numerator as {THESIS_441['b0']}; (4.39) gives "
        f"{partial_fractions_constant():.1f}, and the printed form's DC gain is {dc_gain_441():.4f} instead "
        "of the loop's 1: a misprint of 9966.2."
    )
    ctx.finding(
        f"The balance loop (4.39) sampled at the thesis's 500 Hz is linearly unstable (|z|max = {z500:.4f}; "
        f"{z10k:.5f} at 10 kHz): the 500 Hz simulations settle only because Coulomb friction sticks the "
        "plunger."
    )
    ctx.finding(
        "(4.29)-(4.32) are inconsistent: (4.30) sets i2 = u1/R and (4.32) sets u1 = u2 = Bal sqrt(2), but "
        "(4.27)/(4.28) give u = Bal at rest and the entries of (4.39) use i = Bal/R; the text also inserts "
        "(4.36)/(4.37) 'into (4.25)' (the on-off law) instead of (4.23)."
    )
    return Section("Linearization of the nonlinear model (4.20) vs (4.39)", body)


def section_table_4_1(ctx: Context) -> tuple[Section, dict[float, ZvooRow]]:
    """Table 4.1 (ZVOO shaper per set point) from simulated on-off steps at 500 Hz; also the 1.8 mm
    designs per sample rate (500 Hz and 10 kHz, F_c = 1.3) that Chapter 7's ZVOO runs use."""
    main = table_4_1(ctx)
    alt = {(r, fc): table_4_1(ctx, r, fc) for r, fc in ((ONOFF_RATE, 0.72), (10_000.0, ONOFF_FC))}
    a1, a2 = from_step(OVERSHOOT_443, 0.06).amplitudes
    rows = []
    for row in main:
        th = THESIS_41[round(row.setpoint_prime * 1e3, 2)]
        rows.append(
            [
                fmt(row.setpoint_prime * 1e3, ".2f"),
                fmt(row.a1_prime * 1e3, ".4f"),
                fmt(th[0], ".4f"),
                delta(row.a1_prime * 1e3, th[0]),
                fmt(row.a2_prime * 1e3, ".4f"),
                fmt(th[1], ".4f"),
                delta(row.a2_prime * 1e3, th[1]),
                fmt(row.step.peak_time, ".3f"),
                fmt(row.step.overshoot * 100, ".1f"),
                fmt(row.t2, ".3f"),
                fmt(th[2], ".3f"),
                delta(row.t2, th[2], "+.3f"),
            ]
        )
    sens = []
    for (rate, fc), rs in {(ONOFF_RATE, ONOFF_FC): main, **alt}.items():
        for row in rs:
            sens.append(
                [
                    f"{rate:g}",
                    f"{fc:g}",
                    fmt(row.setpoint_prime * 1e3, ".2f"),
                    fmt(row.step.peak_time, ".4f"),
                    fmt(row.step.overshoot * 100, ".1f"),
                    fmt(row.t2, ".4f"),
                ]
            )
    fig, ax = figure(1, 2, width=12.0, height=4.2)
    for row in main:
        r = row.step.run
        line = ax[0, 0].plot(r.t, (r.y + X_OFFSET) * 1e3, label=f"r = {row.setpoint_prime * 1e3:.2f} mm")[0]
        ax[0, 0].axvline(row.step.peak_time, color=line.get_color(), ls=":", lw=0.8)
        ax[0, 0].axvline(row.t2, color=line.get_color(), ls="--", lw=0.8)
    ax[0, 0].set_title("Figures 4.4/4.7: on-off steps, t_p (dotted), t2 = t_p - 0.008 (dashed)", fontsize=10)
    zvoo_runs = ctx.map(lambda row: _zvoo_run(row), main)
    for row, r in zip(main, zvoo_runs, strict=True):
        line = ax[0, 1].plot(r.t, (r.y + X_OFFSET) * 1e3, label=f"r = {row.setpoint_prime * 1e3:.2f} mm")[0]
        ax[0, 1].step(
            r.t, (r.command + X_OFFSET) * 1e3, where="post", ls="--", lw=0.8, color=line.get_color()
        )
    ax[0, 1].set_title("Figures 4.8/4.9: ZVOO with the Table 4.1 shapers (dashed: command)", fontsize=10)
    for a in ax[0]:
        a.set_xlim(0, 0.2)
        a.set_xlabel("time (s)")
        a.set_ylabel("position x' (mm)")
        a.legend(fontsize=8)
        a.grid(True, alpha=0.3)
    fig.suptitle(f"On-off and ZVOO at {ONOFF_RATE:g} Hz, F_c = {ONOFF_FC} m/s², from x' = 0.85 mm")
    levels = [float(r.command[np.searchsorted(r.t, 1e-3)] + X_OFFSET) * 1e3 for r in zvoo_runs]
    body = (
        f"A1 = 1/(1 + 0.4079) = {a1:.4f}, A2 = {a2:.4f} ((4.43): thesis {THESIS_443[0]}, {THESIS_443[1]}); "
        "A1' = A1 (r - x0) + x0 (4.45), A2' = r - A1' (4.46), t2 = t_p - 0.008 s (4.47) with t_p measured "
        f"from simulated on-off steps (4.25)/(4.26) (a = 0.02 mm, K_e = 0.5, u0 = 6 V) at {ONOFF_RATE:g} Hz "
        f"from x' = 0.85 mm, F_c = {ONOFF_FC} m/s^2 (Section 7.1.1). Positions in x' (mm):\n\n"
        + table(
            [
                "set point (mm)",
                "A1' (mm)",
                "thesis",
                "diff",
                "A2' (mm)",
                "thesis",
                "diff",
                "t_p measured (s)",
                "overshoot measured (%)",
                "t2 (s)",
                "thesis",
                "diff",
            ],
            rows,
        )
        + f"\n\nThe simulated ZVOO command holds {', '.join(f'{v:.4f}' for v in levels)} mm before t2 (= "
        "A1'). A1' and A2' follow from (4.45)/(4.46) alone and match the thesis. The measured peak times and "
        "overshoots depend on the friction and the sample rate:\n\n"
        + table(["rate (Hz)", "F_c (m/s^2)", "set point (mm)", "t_p (s)", "overshoot (%)", "t2 (s)"], sens)
        + "\n\n"
        + ctx.save(fig, "fig_4_4", "Figures 4.4, 4.7, 4.8")
    )
    r18 = main[-1]
    ctx.finding(
        f"Table 4.1: the simulated on-off peak times give t2 = {', '.join(f'{r.t2:.3f}' for r in main)} s vs "
        "the thesis's 0.038/0.046/0.052 s (its own (4.44) t2 = 0.052 s implies t_p = 0.060 s for 1.8 mm; "
        f"simulated {r18.step.peak_time:.3f} s). The measured overshoot at 1.8 mm is "
        f"{r18.step.overshoot * 100:.1f} % (F_c = {ONOFF_FC}) vs the thesis's 40.79 %; with F_c = 0.72 it is "
        f"{alt[(ONOFF_RATE, 0.72)][-1].step.overshoot * 100:.1f} %. Section 4.4.1 also calls (4.27)/(4.28) "
        "(balance) the on-off controller, and Section 7.1.2 cites Table 4.7 (it means 4.1); its experiments "
        "retuned t2 to 0.034/0.048/0.058 s (Table 7.1)."
    )
    designs = {ONOFF_RATE: r18, 10_000.0: alt[(10_000.0, ONOFF_FC)][-1]}
    return Section("Table 4.1: ZVOO shaper parameters per set point", body), designs


def _zvoo_run(row: ZvooRow) -> Run:
    spec = scenario(
        PLANT,
        "zvoo",
        row.setpoint_prime - X_OFFSET,
        0.5,
        plant_params={"coulomb": ONOFF_FC},
        controller_params=zvoo_params(row),
        initial=X0_PRIME - X_OFFSET,
        rate=ONOFF_RATE,
        band=0.1,
    )
    return run(spec)


def section_table_4_2(ctx: Context) -> Section:
    """Table 4.2: ZV shaper of the dominant mode of (4.39)."""
    s = table_4_2()
    wn, zeta = dominant_pair(reference_model())
    used = run(scenario(PLANT, "zvb", 0.3e-3, 0.05, initial=-0.65e-3, rate=10_000.0))
    computed = {"t1 (s)": s.times[0], "t2 (s)": s.times[1], "A1": s.amplitudes[0], "A2": s.amplitudes[1]}
    rows = [
        [k, fmt(v, ".5f" if k.startswith("t") else ".4f"), fmt(THESIS_42[k], ".4f"), delta(v, THESIS_42[k])]
        for k, v in computed.items()
    ]
    body = (
        f"Dominant mode of (4.39) at K = 7500: omega_n = {wn:.3f} rad/s, zeta = {zeta:.5f}; ZV "
        "(3.17)-(3.20):\n\n"
        + table(["quantity", "computed", "thesis", "diff"], rows)
        + "\n\nThe library's `zvb`/`mrzvb` controllers use this shaper (the `zvb` run's shaper lasts "
        f"{used.shaper_duration:.5f} s)."
    )
    return Section("Table 4.2: ZV shaper of the dominant mode of (4.39)", body)


def _shaped_step(model: LinearModel, shaper: Impulses, t_end: float, dt: float) -> NDArray[np.float64]:
    ad, bd = discretize(model, dt)
    n = round(t_end / dt)
    r = np.zeros(n)
    for ti, ai in zip(shaper.times, shaper.amplitudes, strict=True):
        r[round(ti / dt) :] += ai
    x, y = np.zeros(model.a.shape[0]), np.empty(n)
    for i in range(n):
        y[i] = model.c @ x
        x = ad @ x + bd * r[i]
    return y


def undamped_gain() -> float:
    """The balance gain K (V/m) above which the dominant mode of (4.39) has negative damping (bisection)."""
    lo, hi = K, 50_000.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if dominant_pair(reference_model(mid))[1] > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def table_4_3(k: float) -> tuple[Impulses, float | None]:
    """Table 4.3: the ZV shaper of (4.39)'s dominant mode at balance gain ``k`` and the 2 % settling
    time (s) of the shaped step, relative to its final value."""
    m = reference_model(k)
    s = zv(*dominant_pair(m))
    return s, shaped_settling_time(m, s, 0.02)


def section_table_4_3(ctx: Context) -> Section:
    """Table 4.3: settling time (2 %) of the ZV-shaped reference model (4.39) for several K."""
    rows = []
    fig, ax = figure()
    dt = 1e-5
    t = np.arange(round(0.1 / dt)) * dt
    for k in K_TABLE_43:
        m = reference_model(k)
        wn, zeta = dominant_pair(m)
        s, settle = table_4_3(k)
        unit = reference_model(k, K_MO / m.dc_gain)
        rows.append(
            [
                f"{k:g}",
                fmt(wn, ".2f"),
                fmt(zeta, ".4f"),
                fmt(s.times[1], ".4f"),
                fmt(s.amplitudes[0], ".4f"),
                fmt(settle, ".4f"),
                fmt(m.dc_gain, ".4f"),
                fmt(K_MO / m.dc_gain, ".4f"),
                fmt(THESIS_43[k], ".4f") if k in THESIS_43 else NOT_PRINTED,
                delta(settle, THESIS_43.get(k)),
            ]
        )
        ax[0, 0].plot(t, _shaped_step(unit, s, 0.1, dt), label=f"K = {k:g}")
    a = ax[0, 0]
    a.axhspan(0.98, 1.02, color="gray", alpha=0.2, label="±2 % band")
    a.set_xlabel("time (s)")
    a.set_ylabel("normalised position (1)")
    a.set_title("Table 4.3: ZV-shaped unit steps of the reference model (4.39)")
    a.legend(fontsize=8, ncol=2)
    a.grid(True, alpha=0.3)
    body = (
        "For each balance gain K: the dominant mode of (4.39) (Bal = 4, K_MO = 0.8615), its ZV shaper and "
        "the 2 % settling time of the ZV-shaped step relative to its final value "
        "(`analysis.shaped_settling_time`; independent of K_MO, which only scales the step). This is the "
        "basis of VMRZVB: a faster reference model settles sooner.\n\n"
        + table(
            [
                "K (V/m)",
                "omega_n (rad/s)",
                "zeta",
                "ZV t2 (s)",
                "ZV A1",
                "settling (2 %) (s)",
                "DC gain at K_MO = 0.8615",
                "K_MO for unit DC gain",
                "thesis settling",
                "diff",
            ],
            rows,
        )
        + f"\n\nThe damping falls as K grows (zeta -> 0 at K = {undamped_gain():.0f}), so the ZV shaper "
        "becomes more "
        "sensitive.\n\n" + ctx.save(fig, "fig_4_table_4_3", "Table 4.3 responses")
    )
    return Section("Table 4.3: settling time of the ZV-shaped reference model vs K", body)


def sections(ctx: Context) -> tuple[list[Section], dict[float, ZvooRow]]:
    """Chapter 4's sections, and the 1.8 mm ZVOO designs by sample rate (Hz) for Chapter 7."""
    s41, rows = section_table_4_1(ctx)
    out = [
        Section(
            "Chapter 4: dual solenoid micro-positioner",
            "Nonlinear model (4.20) with the identified parameters (4.24); balance control (4.27)/(4.28).",
            level=2,
        ),
        section_eigenvalues(ctx),
        section_transfer_function(ctx),
        section_linearization(ctx),
        s41,
        section_table_4_2(ctx),
        section_table_4_3(ctx),
    ]
    return out, rows
