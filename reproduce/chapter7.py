"""Chapter 7 in simulation: the dual solenoid experiments (Tables 7.2-7.5) and the piezo experiments
(Table 7.7), three repeats each, in the thesis's table layout with its printed experimental numbers.

Solenoid: x' = 0.85 -> 1.8 mm (x = -0.65 -> 0.3 mm) at the thesis's 500 Hz and at 10 kHz, with the
Coulomb friction the thesis identified for each experiment (1.3 m/s^2 on-off, 0.72 balance); the three
repeats vary it by -10 %, 0 and +10 %. Piezo:
0.5, 1 and 1.2 µm steps at 1 MHz with a 0.5 nm rms sensor; the repeats vary the noise seed and turn
the Bouc-Wen hysteresis on in the third; the PI runs at the gains' scale fitted on Table 7.6
(:mod:`reproduce.piezo_calibration`). Statistics are the mean and population std (7.4).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from reproduce import piezo_calibration, piezo_steps
from reproduce.calibration import (
    FITTED,
    PREDICTED,
    REPEATS,
    Friction,
    calibrate,
    family_of,
    means,
    residuals,
    table_targets,
)
from reproduce.chapter4 import (
    OVERSHOOT_443,
    X_OFFSET,
    ZvooRow,
    reference_model,
    undamped_gain,
    zvoo_params,
)
from reproduce.chapter5 import THESIS_76, identified_dc_gain
from reproduce.piezo_calibration import PI_77
from reproduce.rankings import MetricRanking, Score, markdown, summary
from reproduce.report import (
    DASH,
    UNSTABLE_SAMPLED,
    Context,
    Run,
    Section,
    delta,
    figure,
    fmt,
    run,
    scenario,
    table,
)
from simulation.analysis import closed_loop, modes
from simulation.controllers.base import dominant_pair
from simulation.metrics import StepMetrics, mean_std, summarize
from simulation.scenario import prepare
from simulation.shapers import residual_vibration, zv

SOL_X0, SOL_SP = -0.65e-3, 0.3e-3  # m (x' = 0.85 mm -> 1.8 mm)
SOL_RATES = (500.0, 10_000.0)  # Hz
# Coulomb friction per experiment (m/s^2), as the thesis identified it: 1.3 from its on-off runs (Section
# 7.1.1, Figure 7.1: Table 7.2) and 0.72 from its balance runs (Section 7.1.3, Figure 7.3: Tables 7.3-7.5).
# The three repeats vary it by -10 %, 0 and +10 % around the experiment's value.
SOL_FC = {"7.2": 1.3, "7.3": 0.72, "7.4": 0.72, "7.5": 0.72}
SOL_REPEATS = REPEATS


def repeat_friction(table_number: str) -> list[float]:
    """The Coulomb friction (m/s^2) of each repeat of a Chapter 7 solenoid table."""
    return [round(SOL_FC[table_number] * f, 6) for f in SOL_REPEATS]


# VMRZVB's reading (Sections 4.6, 7.1.6): "k_m" runs the loop and the reference model at K; "k" keeps the
# loop at 7500 and takes only the reference model and shaper from K. See docs/models.md.
VMRZVB_READING = "k_m"
VMRZVB_READINGS = {
    "k_m": "loop and reference model both at K",
    "k": "loop at K = 7500, reference model and shaper at K",
}
PZ_SETPOINTS = (0.5e-6, 1e-6, 1.2e-6)  # m
PZ_NOISE = 0.5e-9  # m rms
PZ_REPEATS = ((1, False), (2, False), (3, True))  # (noise seed, hysteresis)
PZ_RATE = 1e6  # Hz


@dataclass(frozen=True)
class Printed:
    """A controller's block of a printed Chapter 7 solenoid table: per-run values and summaries."""

    overshoot: tuple[float, float, float]
    settling: tuple[float, float, float]
    steady: tuple[float, float, float]  # mm: error r - x', or the final x' in Table 7.2
    mean_settling: float
    mean_steady: float
    dev_steady: float


@dataclass(frozen=True)
class Experiment:
    """One controller of a table: its label, library controller and parameters (per rate)."""

    label: str
    controller: str
    params: dict[float, dict[str, Any]]
    printed: Printed


@dataclass(frozen=True)
class SolenoidTable:
    """A Chapter 7 solenoid table: number, title, settling band and whether it prints final positions."""

    number: str
    title: str
    band: float
    final_position: bool
    experiments: list[Experiment] = field(default_factory=list)


def _same(params: dict[str, Any]) -> dict[float, dict[str, Any]]:
    return dict.fromkeys(SOL_RATES, params)


def solenoid_tables(zvoo: dict[float, ZvooRow]) -> list[SolenoidTable]:
    """Tables 7.2-7.5 with the thesis's printed values; ZVOO uses the Table 4.1 design of each rate."""
    zv = {rate: zvoo_params(row) for rate, row in zvoo.items()}
    return [
        SolenoidTable(
            "7.2",
            "On-off control and ZVOO",
            0.10,
            True,
            [
                Experiment(
                    "On-off",
                    "on_off",
                    _same({}),
                    Printed(
                        (54.21, 55.79, 46.00),
                        (0.164, 0.165, 0.124),
                        (1.783, 1.823, 1.780),
                        0.151,
                        1.795,
                        0.020,
                    ),
                ),
                Experiment(
                    "ZVOO",
                    "zvoo",
                    zv,
                    Printed(
                        (8.63, 8.00, 2.32), (0.047, 0.049, 0.048), (1.800, 1.790, 1.785), 0.048, 1.792, 0.010
                    ),
                ),
            ],
        ),
        SolenoidTable(
            "7.3",
            "Balance control, ZVB and MRZVB, K = 7500",
            0.02,
            False,
            [
                Experiment(
                    "Balance",
                    "balance",
                    _same({}),
                    Printed(
                        (99.71, 89.99, 89.85),
                        (0.536, 0.492, 0.492),
                        (-0.084, -0.149, -0.153),
                        0.5067,
                        -0.1287,
                        0.0316,
                    ),
                ),
                Experiment(
                    "ZVB",
                    "zvb",
                    _same({}),
                    Printed(
                        (0.53, 0.55, 0.54),
                        (0.052, 0.034, 0.032),
                        (0.008, 0.038, 0.023),
                        0.0393,
                        0.0230,
                        0.0122,
                    ),
                ),
                Experiment(
                    "MRZVB",
                    "mrzvb",
                    _same({"k_mp": 0.2}),
                    Printed(
                        (4.67, 6.33, 6.36),
                        (0.032, 0.032, 0.030),
                        (0.008, 0.018, 0.023),
                        0.0313,
                        0.0163,
                        0.0062,
                    ),
                ),
            ],
        ),
        SolenoidTable(
            "7.4",
            "ZVB and VMRZVB with the slow reference model, K = 6000",
            0.02,
            False,
            [
                Experiment(
                    "ZVB (K = 6000)",
                    "zvb",
                    _same({"k": 6000.0}),
                    Printed(
                        (0.51, 0.0, 0.0),
                        (0.066, 0.066, 0.064),
                        (-0.036, -0.069, -0.031),
                        0.0653,
                        -0.045,
                        0.0169,
                    ),
                ),
                Experiment(
                    "VMRZVB (K = 6000)",
                    "vmrzvb",
                    _same({"k_m": 6000.0, "k_mp": 0.2, "loop_gain": VMRZVB_READING}),
                    Printed(
                        (5.29, 5.79, 3.27),
                        (0.036, 0.036, 0.036),
                        (0.023, 0.018, 0.033),
                        0.0360,
                        0.0247,
                        0.0062,
                    ),
                ),
            ],
        ),
        SolenoidTable(
            "7.5",
            "ZVB and VMRZVB with the fast reference model, K = 9000",
            0.02,
            False,
            [
                Experiment(
                    "ZVB (K = 9000)",
                    "zvb",
                    _same({"k": 9000.0}),
                    Printed(
                        (0.50, 0.50, 0.54),
                        (0.036, 0.036, 0.032),
                        (-0.046, -0.051, 0.028),
                        0.0347,
                        -0.023,
                        0.0361,
                    ),
                ),
                Experiment(
                    "VMRZVB (K = 9000)",
                    "vmrzvb",
                    _same({"k_m": 9000.0, "k_mp": 0.2, "loop_gain": VMRZVB_READING}),
                    Printed(
                        (3.25, 0.54, 3.80),
                        (0.030, 0.032, 0.030),
                        (0.028, 0.023, 0.028),
                        0.0307,
                        0.0263,
                        0.0024,
                    ),
                ),
            ],
        ),
    ]


@dataclass(frozen=True)
class SolenoidResult:
    """The three repeats of one controller at one rate."""

    experiment: Experiment
    rate: float
    runs: list[Run]

    @property
    def metrics(self) -> list[StepMetrics]:
        """Metrics of each repeat (all runs are finite)."""
        out = [r.metrics for r in self.runs]
        assert all(m is not None for m in out)
        return [m for m in out if m is not None]


def _specs(
    ctx: Context,
    tab: SolenoidTable,
    exp: Experiment,
    rate: float,
    params: dict[str, Any],
    plants: Sequence[dict[str, float]] | None = None,
) -> list[dict[str, Any]]:
    """The scenarios of one controller's repeats at one rate, with controller parameters ``params`` and
    the repeats' plant parameters ``plants`` (default: the experiment's Coulomb friction +-10 %)."""
    return [
        scenario(
            "dual_solenoid",
            exp.controller,
            SOL_SP,
            ctx.pick(1.0, 0.6),
            plant_params=plant,
            controller_params=params,
            initial=SOL_X0,
            rate=rate,
            band=tab.band,
        )
        for plant in plants or [{"coulomb": fc} for fc in repeat_friction(tab.number)]
    ]


def run_solenoid(
    ctx: Context,
    tables: Sequence[SolenoidTable],
    fitted: dict[str, Friction] | None = None,
    rates: Sequence[float] = SOL_RATES,
) -> dict[tuple[str, str, float], SolenoidResult]:
    """Every repeat of every table at ``rates``, keyed by (table number, label, rate); with ``fitted``,
    each table's repeats use its family's calibrated friction (scaled by ``REPEATS``)."""

    def plants(number: str) -> list[dict[str, float]] | None:
        if fitted is None:
            return None
        return [fitted[family_of(number)].plant_params(f) for f in REPEATS]

    jobs = [
        ((tab.number, exp.label, rate), spec)
        for tab in tables
        for exp in tab.experiments
        for rate in rates
        for spec in _specs(ctx, tab, exp, rate, exp.params[rate], plants(tab.number))
    ]
    runs = ctx.map(lambda job: run(job[1]), jobs)
    out: dict[tuple[str, str, float], SolenoidResult] = {}
    exps = {(t.number, e.label): e for t in tables for e in t.experiments}
    for (key, _), r in zip(jobs, runs, strict=True):
        if key not in out:
            out[key] = SolenoidResult(exps[key[0], key[1]], key[2], [])
        out[key].runs.append(r)
    return out


def _steady(m: StepMetrics, final_position: bool) -> float:
    """The steady-state column in mm: the final x' (Table 7.2) or the error r - x'."""
    return (m.final_value + X_OFFSET) * 1e3 if final_position else m.steady_state_error * 1e3


def _metrics(runs: Sequence[Run]) -> list[StepMetrics]:
    return [r.metrics for r in runs if r.metrics is not None]


def _rank(values: Mapping[str, float | None]) -> str:
    """Labels in increasing order of their value; those without one (never settled) listed apart."""
    known: dict[str, float] = {k: v for k, v in values.items() if v is not None}
    order = sorted(known, key=known.__getitem__)
    missing = [k for k in values if k not in known]
    text = " < ".join(order)
    return f"{text} (not settled: {', '.join(missing)})".strip() if missing else text


def _score(values: Sequence[float | None]) -> Score:
    """Mean and population std of repeats; inf if one of them has no value (never settled, diverged)."""
    if any(v is None for v in values):
        return Score(math.inf)
    mean, std = mean_std([float(v) for v in values if v is not None])
    return Score(mean, std)


def solenoid_rankings(
    tab: SolenoidTable, rate: float, results: dict[tuple[str, str, float], SolenoidResult]
) -> list[MetricRanking]:
    """Every metric of a solenoid table at one rate: the thesis's scores (from its printed runs) and the
    simulation's (from its repeats); a diverged repeat scores inf."""
    metrics = (
        "overshoot (%)",
        "mean settling (s)",
        "|mean steady-state error| (mm)",
        "std steady state (mm)",
    )
    thesis: dict[str, dict[str, Score]] = {m: {} for m in metrics}
    sim: dict[str, dict[str, Score]] = {m: {} for m in metrics}
    for exp in tab.experiments:
        pr, runs = exp.printed, results[tab.number, exp.label, rate].runs
        errors = [1.8 - x for x in pr.steady] if tab.final_position else list(pr.steady)
        err_std = mean_std(errors)[1]
        printed_err = 1.8 - pr.mean_steady if tab.final_position else pr.mean_steady
        thesis[metrics[0]][exp.label] = _score(pr.overshoot)
        thesis[metrics[1]][exp.label] = Score(pr.mean_settling, mean_std(pr.settling)[1])
        thesis[metrics[2]][exp.label] = Score(abs(printed_err), err_std)
        thesis[metrics[3]][exp.label] = Score(pr.dev_steady)
        ms = [r.metrics if r.stable else None for r in runs]
        ok = [m for m in ms if m is not None]
        if len(ok) < len(ms):
            for m in metrics:
                sim[m][exp.label] = Score(math.inf)
            continue
        sim[metrics[0]][exp.label] = _score([m.overshoot_percent for m in ok])
        sim[metrics[1]][exp.label] = _score([m.settling_time for m in ok])
        e = _score([m.steady_state_error * 1e3 for m in ok])
        sim[metrics[2]][exp.label] = Score(abs(e.mean), e.spread)
        sim[metrics[3]][exp.label] = Score(e.spread)
    return [MetricRanking(tab.number, f"{rate:g} Hz", m, thesis[m], sim[m]) for m in metrics]


def section_solenoid(
    ctx: Context,
    tab: SolenoidTable,
    results: dict[tuple[str, str, float], SolenoidResult],
    rankings: list[MetricRanking],
) -> Section:
    """One of Tables 7.2-7.5: per-repeat table, summary table and rankings per sample rate, and a figure;
    the rankings are also appended to ``rankings``."""
    steady_name = "steady state x' (mm)" if tab.final_position else "steady-state error (mm)"
    parts = [
        f"Settling band ±{tab.band * 100:.0f} %. Repeats: F_c = "
        f"{', '.join(f'{fc:g}' for fc in repeat_friction(tab.number))} m/s^2 in the simulation (the "
        f"thesis's {SOL_FC[tab.number]:g} for this experiment, -10 %, 0, +10 %); the thesis's three runs "
        "are unlabelled experiments (shown in row order). "
        "Steady-state error is r - x' (the thesis's sign convention is not stated)."
    ]
    fig, ax = figure(len(tab.experiments), len(SOL_RATES), width=12.0, height=2.8 * len(tab.experiments))
    cycling: list[str] = []
    for rate_i, rate in enumerate(SOL_RATES):
        per_run, summary = [], []
        for exp_i, exp in enumerate(tab.experiments):
            res = results[tab.number, exp.label, rate]
            ms, pr = res.metrics, exp.printed
            for i, (fc, m, r) in enumerate(zip(repeat_friction(tab.number), ms, res.runs, strict=True)):
                settle = "not settled" if m.settling_time is None else fmt(m.settling_time, ".4f")
                duration = float(r.spec["duration"])
                if m.settling_time is None or m.settling_time > 0.5 * duration:
                    cycling.append(f"{exp.label} at {rate:g} Hz with F_c = {fc:g}")
                ok = r.stable
                per_run.append(
                    [
                        exp.label if i == 0 else "",
                        f"{fc:g}",
                        fmt(m.overshoot_percent, ".2f") if ok else UNSTABLE_SAMPLED,
                        fmt(pr.overshoot[i], ".2f"),
                        settle if ok else UNSTABLE_SAMPLED,
                        fmt(pr.settling[i], ".3f"),
                        fmt(_steady(m, tab.final_position), ".4f") if ok else UNSTABLE_SAMPLED,
                        fmt(pr.steady[i], ".3f"),
                        "" if ok else "diverged",
                    ]
                )
                a = ax[exp_i, rate_i]
                a.plot(r.t, (r.y + X_OFFSET) * 1e3, label=f"F_c = {fc:g} m/s²")
            a = ax[exp_i, rate_i]
            a.axhline((SOL_SP + X_OFFSET) * 1e3, color="k", lw=0.8)
            a.axhspan(
                (SOL_SP + X_OFFSET - tab.band * (SOL_SP - SOL_X0)) * 1e3,
                (SOL_SP + X_OFFSET + tab.band * (SOL_SP - SOL_X0)) * 1e3,
                color="gray",
                alpha=0.2,
            )
            a.set_xlim(0, 0.3)
            a.set_title(f"{exp.label}, {rate:g} Hz", fontsize=9)
            a.set_xlabel("time (s)")
            a.set_ylabel("x' (mm)")
            a.legend(fontsize=7)
            a.grid(True, alpha=0.3)
            row = summarize(exp.label, ms)
            mean_ss = (row.steady_state_error_mean + 0.0) * 1e3
            if tab.final_position:
                mean_ss = (SOL_SP + X_OFFSET) * 1e3 - mean_ss
            dev_ss = row.steady_state_error_std * 1e3
            diverged = not all(r.stable for r in res.runs)
            summary.append(
                [
                    exp.label,
                    UNSTABLE_SAMPLED if diverged else fmt(row.settling_time_mean, ".4f"),
                    fmt(pr.mean_settling, ".4f"),
                    DASH if diverged else delta(row.settling_time_mean, pr.mean_settling),
                    UNSTABLE_SAMPLED if diverged else fmt(mean_ss, ".4f"),
                    fmt(pr.mean_steady, ".4f"),
                    DASH if diverged else delta(mean_ss, pr.mean_steady),
                    UNSTABLE_SAMPLED if diverged else fmt(dev_ss, ".4f"),
                    fmt(pr.dev_steady, ".4f"),
                    DASH if diverged else delta(dev_ss, pr.dev_steady),
                    UNSTABLE_SAMPLED if diverged else fmt(row.overshoot_mean, ".2f"),
                ]
            )
        ranked = solenoid_rankings(tab, rate, results)
        rankings.extend(ranked)
        ranks = (
            f"**{rate:g} Hz**, controller orderings, best first (`<`: differ by more than the repeats' "
            "spread, `≈`: a tie):\n\n" + markdown(ranked)
        )
        parts.append(
            f"**{rate:g} Hz**, per repeat (simulated | thesis):\n\n"
            + table(
                [
                    "controller",
                    "F_c (m/s^2)",
                    "overshoot (%)",
                    "thesis",
                    f"settling ±{tab.band * 100:.0f} % (s)",
                    "thesis",
                    steady_name,
                    "thesis",
                    "note",
                ],
                per_run,
            )
            + f"\n\n**{rate:g} Hz**, summary (mean and population std (7.4)):\n\n"
            + table(
                [
                    "controller",
                    "mean settling (s)",
                    "thesis",
                    "diff",
                    f"mean {steady_name}",
                    "thesis",
                    "diff",
                    "std steady state (mm)",
                    "thesis",
                    "diff",
                    "mean overshoot (%)",
                ],
                summary,
            )
            + f"\n\n{ranks}"
        )
    if cycling:
        ctx.finding(
            f"Table {tab.number}: {', '.join(cycling)} keeps oscillating (no settling within the first half "
            "of the record): with little friction the sampled loop limit-cycles, where the thesis's runs "
            "settled."
        )
    parts.append(_check_printed(ctx, tab))
    fig.suptitle(f"Table {tab.number} runs (simulated): x' = 0.85 -> 1.8 mm")
    parts.append(ctx.save(fig, f"fig_7_table_{tab.number.replace('.', '_')}", f"Table {tab.number} runs"))
    return Section(f"Table {tab.number}: {tab.title} (simulated vs experiment)", "\n\n".join(parts))


def _check_printed(ctx: Context, tab: SolenoidTable) -> str:
    """Recompute the thesis's printed means and deviations from its own per-run values."""
    rows = []
    for exp in tab.experiments:
        pr = exp.printed
        ts, _ = mean_std(pr.settling)
        ss, dev = mean_std(pr.steady)
        bad = (
            abs(ts - pr.mean_settling) > 6e-4
            or abs(ss - pr.mean_steady) > 6e-4
            or abs(dev - pr.dev_steady) > 6e-4
        )
        rows.append(
            [
                exp.label,
                fmt(ts, ".4f"),
                fmt(pr.mean_settling, ".4f"),
                fmt(ss, ".4f"),
                fmt(pr.mean_steady, ".4f"),
                fmt(dev, ".4f"),
                fmt(pr.dev_steady, ".4f"),
                "no" if bad else "yes",
            ]
        )
        if bad:
            ctx.finding(
                f"Table {tab.number}, {exp.label}: the printed summary does not follow from the printed runs "
                f"(mean settling {ts:.4f} vs {pr.mean_settling}, mean {ss:.4f} vs {pr.mean_steady}, "
                f"population std {dev:.4f} vs {pr.dev_steady})."
            )
    return "Check of the thesis's own summaries (recomputed from its printed runs):\n\n" + table(
        [
            "controller",
            "mean settling",
            "printed",
            "mean steady",
            "printed",
            "std steady",
            "printed",
            "consistent",
        ],
        rows,
    )


THESIS_77: dict[tuple[float, str], tuple[float, float, float, float, float]] = {
    # (set point µm, controller): mean RMSE (µm), mean settling ±5 % (s), mean ss error (µm), dev ss, dev RMSE
    (0.5, "PI"): (0.0821, 0.0355, 0.0002, 0.0007, 0.0004),
    (0.5, "2-mode ZV"): (0.0384, 0.0015, 0.0232, 0.0002, 0.0066),
    (0.5, "MRZV"): (0.0273, 0.0013, 0.0002, 0.0004, 0.0003),
    (1.0, "PI"): (0.1645, 0.0416, 0.0005, 0.0019, 0.0037),
    (1.0, "2-mode ZV"): (0.0577, 0.0025, -0.0165, 0.0005, 0.0027),
    (1.0, "MRZV"): (0.0485, 0.0020, -0.0002, 0.0008, 0.0003),
    (1.2, "PI"): (0.2010, 0.0495, -0.0021, 0.0080, 0.0036),
    (1.2, "2-mode ZV"): (0.1125, 0.0188, -0.0473, 0.0071, 0.0392),
    (1.2, "MRZV"): (0.0751, 0.0318, 0.0044, 0.0024, 0.0062),
}
PZ_CONTROLLERS: tuple[tuple[str, str, dict[str, float]], ...] = (
    ("PI", "pi", {"kp": PI_77[0], "ki": PI_77[1]}),  # the printed gains: run at the fitted scale g
    ("2-mode ZV", "zvp", {"kp": 0.3}),
    ("MRZV", "mrzv", {"kp": 0.3, "k_mp": 0.3, "k_mi": 333.0}),
)


def pz_controllers(pi_scale: float) -> list[tuple[str, str, dict[str, float]]]:
    """Table 7.7's controllers as run: the PI's printed gains times ``pi_scale``
    (:mod:`reproduce.piezo_calibration`), the others as printed."""
    return [
        (label, name, {k: v * pi_scale for k, v in params.items()} if name == "pi" else params)
        for label, name, params in PZ_CONTROLLERS
    ]


def run_piezo(ctx: Context, pi_scale: float) -> dict[tuple[float, str], list[Run]]:
    """Three repeats of each piezo controller and set point, keyed by (set point µm, label)."""
    duration = ctx.pick(0.6, 0.25)
    jobs = []
    for sp in PZ_SETPOINTS:
        for label, name, params in pz_controllers(pi_scale):
            for seed, hysteresis in PZ_REPEATS:
                spec = scenario(
                    "piezo_cruciform",
                    name,
                    sp,
                    duration,
                    plant_params={"hysteresis": hysteresis},
                    controller_params=params,
                    rate=PZ_RATE,
                    band=0.05,
                    sensor={"noise_std": PZ_NOISE, "seed": seed},
                )
                jobs.append(((round(sp * 1e6, 2), label), spec))

    def one(job: tuple[tuple[float, str], dict[str, Any]]) -> Run:
        return run(job[1], measured=True, rmse_window=0.2, plot_until=0.06 if job[0][1] == "PI" else 0.006)

    runs = ctx.map(one, jobs)
    out: dict[tuple[float, str], list[Run]] = {}
    for (key, _), r in zip(jobs, runs, strict=True):
        out.setdefault(key, []).append(r)
    return out


@dataclass(frozen=True)
class PiezoLoop:
    """Linear facts of a piezo controller on (5.4): rightmost continuous pole (1/s), least-damped mode."""

    label: str
    max_real: float
    omega: float
    zeta: float


def piezo_loop(label: str, controller: str, params: dict[str, float]) -> PiezoLoop:
    """Continuous closed-loop poles and modes (`analysis.closed_loop`) of a piezo controller."""
    prepared = prepare(scenario("piezo_cruciform", controller, 1e-6, 0.01, controller_params=params))
    model = closed_loop(prepared.plant, prepared.design, PZ_RATE).continuous
    least = min(modes(model), key=lambda m: m.zeta)
    return PiezoLoop(label, float(np.max(np.linalg.eigvals(model.a).real)), least.omega_n, least.zeta)


def _piezo_loops(pi_scale: float) -> str:
    loops = [
        piezo_loop(f"{label} (gains at {pi_scale:.4f})" if name == "pi" else label, name, params)
        for label, name, params in pz_controllers(pi_scale)
    ]
    loops += [
        piezo_loop("PI, Ki = 1000 at the printed scale", "pi", {"kp": PI_77[0], "ki": PI_77[1]}),
        piezo_loop("MRZV, K_mi = 1000 ((5.12))", "mrzv", {"kp": 0.3, "k_mp": 0.3, "k_mi": 1000.0}),
    ]
    rows = [
        [
            lp.label,
            fmt(lp.max_real, ".2f"),
            "yes" if lp.max_real < 0 else "no",
            fmt(lp.omega, ".1f"),
            fmt(lp.zeta, ".5f"),
            fmt(1 / (lp.zeta * lp.omega), ".3f") if lp.zeta > 0 else DASH,
        ]
        for lp in loops
    ]
    return "Linear closed loops on (5.4) (`analysis.closed_loop`, continuous time):\n\n" + table(
        [
            "controller",
            "rightmost pole (1/s)",
            "stable",
            "least-damped mode (rad/s)",
            "zeta",
            "1/(zeta omega) (s)",
        ],
        rows,
    )


PZ_METRICS = (
    "mean RMSE (µm)",
    "mean settling ±5 % (s)",
    "|mean steady-state error| (µm)",
    "std steady-state error (µm)",
    "std RMSE (µm)",
)


def piezo_rankings(results: dict[tuple[float, str], list[Run]]) -> list[MetricRanking]:
    """Every metric of Table 7.7 per set point: the thesis's printed means with their printed deviations
    as the spread (none for settling and the deviations themselves), and the simulation's repeats."""
    out = []
    for sp in sorted({k[0] for k in results}):
        thesis: dict[str, dict[str, Score]] = {m: {} for m in PZ_METRICS}
        sim: dict[str, dict[str, Score]] = {m: {} for m in PZ_METRICS}
        for label, _, _ in PZ_CONTROLLERS:
            rmse, settle, ss, dev_ss, dev_rmse = THESIS_77[sp, label]
            for m, score in zip(
                PZ_METRICS,
                (
                    Score(rmse, dev_rmse),
                    Score(settle),
                    Score(abs(ss), dev_ss),
                    Score(dev_ss),
                    Score(dev_rmse),
                ),
                strict=True,
            ):
                thesis[m][label] = score
            runs = results[sp, label]
            ms = [r.metrics for r in runs if r.stable and r.metrics is not None]
            if len(ms) < len(runs):
                for m in PZ_METRICS:
                    sim[m][label] = Score(math.inf)
                continue
            r_ = _score([m.rmse * 1e6 for m in ms])
            e = _score([m.steady_state_error * 1e6 for m in ms])
            values = (r_, _score([m.settling_time for m in ms]), Score(abs(e.mean), e.spread))
            for m, score in zip(PZ_METRICS, (*values, Score(e.spread), Score(r_.spread)), strict=True):
                sim[m][label] = score
        out += [MetricRanking("7.7", f"{sp:g} µm", m, thesis[m], sim[m]) for m in PZ_METRICS]
    return out


def section_table_7_7(ctx: Context, rankings: list[MetricRanking], pi_scale: float) -> Section:
    """Table 7.7: PI (its gains at ``pi_scale``), 2-mode ZV and MRZV on the piezo, simulated vs experiment;
    its rankings are also appended to ``rankings``."""
    results = run_piezo(ctx, pi_scale)
    ranked = piezo_rankings(results)
    rankings.extend(ranked)
    loops = _piezo_loops(pi_scale)
    dc54 = identified_dc_gain()
    rows_a, rows_b = [], []
    rmse_rank: dict[float, tuple[str, str, str]] = {}
    for (sp, label), runs in results.items():
        row = summarize(label, _metrics(runs))
        th = THESIS_77[sp, label]
        rmse, rmse_dev = row.rmse_mean * 1e6, row.rmse_std * 1e6
        transient = mean_std([r.rmse_final or math.nan for r in runs])[0] * 1e6
        ss, ss_dev = row.steady_state_error_mean * 1e6, row.steady_state_error_std * 1e6
        rows_a.append(
            [
                f"{sp:g}",
                label,
                fmt(rmse, ".4f"),
                fmt(th[0], ".4f"),
                delta(rmse, th[0]),
                fmt(rmse_dev, ".4f"),
                fmt(th[4], ".4f"),
                delta(rmse_dev, th[4]),
                fmt(transient, ".4f"),
            ]
        )
        rows_b.append(
            [
                f"{sp:g}",
                label,
                fmt(row.settling_time_mean, ".4f"),
                fmt(th[1], ".4f"),
                delta(row.settling_time_mean, th[1]),
                fmt(ss, ".4f"),
                fmt(th[2], ".4f"),
                delta(ss, th[2]),
                fmt(ss_dev, ".4f"),
                fmt(th[3], ".4f"),
                delta(ss_dev, th[3]),
            ]
        )
        if not all(r.stable for r in runs):  # a diverged run: no metric of it is printed
            for cells, computed in ((rows_a[-1], (2, 4, 5, 7, 8)), (rows_b[-1], (2, 4, 5, 7, 8, 10))):
                for j in computed:
                    cells[j] = UNSTABLE_SAMPLED if j in (2, 5, 8) else DASH
    for sp in sorted({k[0] for k in results}):
        sim = {c[0]: summarize(c[0], _metrics(results[sp, c[0]])).rmse_mean for c in PZ_CONTROLLERS}
        thesis = {c[0]: THESIS_77[sp, c[0]][0] for c in PZ_CONTROLLERS}
        about = {
            c[0]: mean_std([r.rmse_final or math.nan for r in results[sp, c[0]]])[0] for c in PZ_CONTROLLERS
        }
        rmse_rank[sp] = (_rank(sim), _rank(thesis), _rank(about))
    rank_text = "\n".join(
        f"- {sp:g} µm, ranking by mean RMSE: simulation {s}; thesis {t} -> "
        f"{'reproduced' if s == t else 'NOT reproduced'} (by RMSE about the final value: {f})"
        for sp, (s, t, f) in sorted(rmse_rank.items())
    )
    fig, ax = figure(len(PZ_CONTROLLERS), len(PZ_SETPOINTS), width=13.0, height=8.0)
    for j, sp in enumerate(PZ_SETPOINTS):
        for i, (label, _, _) in enumerate(PZ_CONTROLLERS):
            a = ax[i, j]
            for r, (seed, hyst) in zip(results[round(sp * 1e6, 2), label], PZ_REPEATS, strict=True):
                a.plot(r.t * 1e3, r.y * 1e6, lw=0.9, label=f"seed {seed}{', hysteresis' if hyst else ''}")
            a.axhline(sp * 1e6, color="k", lw=0.8)
            a.set_xlim(0, 60 if label == "PI" else 6)
            a.set_title(f"{label}, {sp * 1e6:g} µm", fontsize=9)
            a.set_xlabel("time (ms)")
            a.set_ylabel("position (µm)")
            a.legend(fontsize=6)
            a.grid(True, alpha=0.3)
    fig.suptitle("Table 7.7 runs (simulated, true position; sensor noise 0.5 nm rms)")
    ctx.finding(
        f"Table 7.7: the simulated PI (Kp = 0.3, Ki = 1000 at the fitted scale {pi_scale:.4f}) settles (5 %) "
        f"in {pi1_settle(results):.3f} s vs the experiment's 0.036-0.050 s. The thesis's own PI row at 1 µm "
        "(mean RMSE "
        f"{THESIS_77[1.0, 'PI'][0]}) differs from the same gains' Table 7.6 cell ({THESIS_76[1000.0][2]}), "
        "and Table 7.6's 0.1645 is the Kp = 0.1 cell."
    )
    zv1 = summarize("2-mode ZV", _metrics(results[1.0, "2-mode ZV"]))
    gain = [THESIS_77[sp, "PI"][0] / THESIS_77[sp, "MRZV"][0] for sp in (0.5, 1.0, 1.2)]
    same_about = sum(thesis_order == about for _, thesis_order, about in rmse_rank.values())
    pi1 = summarize("PI", _metrics(results[1.0, "PI"]))
    body = (
        f"PI with the experiment's Kp = 0.3, Ki = 1000 acting at the scale g = {pi_scale:.4f} fitted on "
        "Table 7.6 (previous section; at the printed scale it is unstable on (5.4)), the 2-mode ZV (Table "
        "5.4) on the P loop, and MRZV (5.12) with K_mp = 0.3, K_mi = 333 (the "
        "thesis's K_mi = 1000 is unstable on (5.4) too), at 1 MHz. Repeats: sensor noise 0.5 nm rms with "
        "seeds 1, 2, 3; the third repeat also turns on the Bouc-Wen hysteresis (alpha = 0.15, beta = gamma = "
        "7.5e5 1/m). Metrics on the sensed position: RMSE (5.7) over the first 0.2 s, settling in a ±5 % "
        f"band, steady-state error r - y; record length {ctx.pick(0.6, 0.25)} s. The last RMSE column is "
        f"taken about the run's own final value, which removes the {dc54:.3f} DC-gain offset of (5.4) (see "
        "below) and compares the transients alone.\n\nRMSE (µm):\n\n"
        + table(
            [
                "set point (µm)",
                "control",
                "mean RMSE",
                "thesis",
                "diff",
                "std RMSE",
                "thesis",
                "diff",
                "mean RMSE about the final value",
            ],
            rows_a,
        )
        + "\n\nSettling and steady state:\n\n"
        + table(
            [
                "set point (µm)",
                "control",
                "mean settling ±5 % (s)",
                "thesis",
                "diff",
                "mean ss error (µm)",
                "thesis",
                "diff",
                "std ss error (µm)",
                "thesis",
                "diff",
            ],
            rows_b,
        )
        + "\n\n"
        + rank_text
        + "\n\nController orderings with a margin, best first (`<`: differ by more than the spread, `≈`: a "
        "tie; the thesis's spread is its printed deviation, where it prints one):\n\n"
        + markdown(ranked)
        + "\n\n"
        + loops
        + "\n\n"
        + ctx.save(fig, "fig_7_table_7_7", "Table 7.7 runs")
    )
    ctx.finding(
        f"Table 7.7: the identified piezo model (5.4) has DC gain {dc54:.3f} in its P loop, so the 2-mode ZV "
        f"settles {-zv1.steady_state_error_mean / 1e-6 * 100:.1f} % high (steady-state error "
        f"{zv1.steady_state_error_mean * 1e6:.4f} µm at 1 µm vs the experiment's -0.0165 µm), and MRZV, "
        f"whose reference model is (5.4) itself, follows it to the same {dc54:.3f} r: without hysteresis the "
        "plant equals the model, the model-reference terms stay zero and MRZV is identical to the 2-mode ZV. "
        "The experiment's MRZV advantage (RMSE 0.0485 vs 0.0577 µm at 1 µm) is therefore not reproduced "
        f"(the calibrated PI's {pi1.rmse_mean * 1e6:.4f} µm is the worst, as measured). "
        "Taken about each run's final value instead, the RMSE ranks the controllers as the experiment does "
        f"at {same_about} of {len(rmse_rank)} set points (MRZV is then marginally ahead only through the "
        "hysteresis repeat). The thesis's 'four fold reduction of RMSE vs PI' is "
        f"{min(gain):.1f}-{max(gain):.1f}x in its own Table 7.7."
    )
    return Section("Table 7.7: PI, 2-mode ZV and MRZV on the piezo (simulated vs experiment)", body)


def sections(ctx: Context, zvoo: dict[float, ZvooRow]) -> list[Section]:
    """Chapter 7's sections; ``zvoo`` holds the Table 4.1 design (1.8 mm) per sample rate."""
    tables = solenoid_tables(zvoo)
    results = run_solenoid(ctx, tables)
    t2 = ", ".join(f"{rate:g} Hz: t2 = {row.t2:.4f} s" for rate, row in zvoo.items())
    intro = (
        "Simulated versions of the thesis's experiments. Solenoid: x' = 0.85 -> 1.8 mm (x = -0.65 -> 0.3 mm) "
        "at 500 Hz (the thesis's DAQ rate) and at 10 kHz. Friction per experiment, as the thesis identified "
        f"it: F_c = {SOL_FC['7.2']:g} m/s^2 for the on-off runs (Table 7.2, Section 7.1.1) and "
        f"{SOL_FC['7.3']:g} for the balance runs (Tables 7.3-7.5, Section 7.1.3); the three repeats of each "
        "table vary it by -10 %, 0 and +10 % (the thesis's repeats are unlabelled experiments). "
        f"ZVOO uses the (4.43) amplitudes (overshoot {OVERSHOOT_443}) and t2 = t_p - 0.008 s from the "
        f"simulated on-off step at each rate ({t2}); the thesis's experiments retuned t2 to 0.058 s (Table "
        "7.1). MRZVB and VMRZVB use k_mp = 0.2 (Section 7.1.5). **VMRZVB reading: "
        f'{VMRZVB_READINGS[VMRZVB_READING]}** (`loop_gain = "{VMRZVB_READING}"`); the section \'VMRZVB: the '
        "two readings' below compares it with the other."
    )
    out = [Section("Chapter 7: the experiments, in simulation", intro, level=2)]
    rankings: list[MetricRanking] = []
    out += [section_solenoid(ctx, tab, results, rankings) for tab in tables]
    out.append(section_vmrzvb_readings(ctx, tables, results))
    pi_fit = piezo_calibration.fit(ctx)
    out.append(piezo_calibration.section(ctx, pi_fit))
    out.append(section_table_7_7(ctx, rankings, pi_fit.g))
    out.append(piezo_steps.section(ctx))
    fitted = calibrate(tables, ctx.quick, ctx.map)
    calibrated_results = run_solenoid(ctx, tables, fitted, rates=(CAL_RATE,))
    calibrated = [r for tab in tables for r in solenoid_rankings(tab, CAL_RATE, calibrated_results)]
    out.append(section_calibration(ctx, tables, fitted, calibrated_results, calibrated))
    out.append(section_rankings(ctx, rankings, calibrated))
    _solenoid_findings(ctx, results)
    return out


KMP_PROBE = (0.2, 0.5, 1.0, 2.0, 5.0)
CAL_RATE = 500.0  # Hz, the rate the solenoid's friction is fitted and its calibrated tables run at
CALIBRATION = "uncalibrated, all tables"  # the identified models, every table a prediction


def ordering_summary(
    rankings: Sequence[MetricRanking], calibrated: Sequence[MetricRanking] | None = None
) -> str:
    """The report's one ordering summary line: on the calibrated solenoid, fitted and predicted tables
    apart; and uncalibrated, at the thesis's rates (solenoid 500 Hz, piezo) and with the solenoid at
    10 kHz."""
    thesis_rates = [r for r in rankings if r.case != "10000 Hz"]
    fast = [r for r in rankings if r.case != "500 Hz"]
    cal = ""
    if calibrated:
        fit = [r for r in calibrated if r.table in FITTED]
        pred = [r for r in calibrated if r.table in PREDICTED]
        cal = (
            f"**Ordering summary (calibrated solenoid, 500 Hz):** fitted Tables "
            f"{', '.join(sorted(FITTED))}: {summary(fit, 'fitted')}; predicted Tables "
            f"{', '.join(sorted(PREDICTED))}: {summary(pred, 'predicted')}. "
        )
    return cal + (
        f"**Ordering summary ({CALIBRATION}):** "
        f"{summary(thesis_rates, 'Tables 7.2-7.7 at the thesis rates')} (solenoid 500 Hz, piezo 10 kHz "
        "DSP simulated at 1 MHz); "
        f"{summary(fast, 'with the solenoid at 10 kHz')}."
    )


def section_calibration(
    ctx: Context,
    tables: Sequence[SolenoidTable],
    fitted: dict[str, Friction],
    results: dict[tuple[str, str, float], SolenoidResult],
    calibrated: Sequence[MetricRanking],
) -> Section:
    """The calibrated solenoid: the fitted friction, residuals of the fitted and the predicted tables."""
    identified = {"on-off": SOL_FC["7.2"], "balance": SOL_FC["7.3"]}
    fit_rows = [
        [
            family,
            ", ".join(n for n, f in {**FITTED, **PREDICTED}.items() if f == family and n in FITTED),
            ", ".join(n for n, f in PREDICTED.items() if f == family) or DASH,
            fmt(fr.coulomb, ".4g"),
            fmt(fr.static, ".4g"),
            f"{identified[family]:g}",
            fmt(fr.cost, ".2f"),
            str(fr.evaluations),
        ]
        for family, fr in fitted.items()
    ]
    rows: list[list[str]] = []
    squares: dict[str, list[float]] = {"fit": [], "prediction": []}
    for tab in tables:
        role = "fit" if tab.number in FITTED else "prediction"
        for target in table_targets(tab):
            simulated = means(results[tab.number, target.label, CAL_RATE].runs)
            res = residuals(target, simulated)
            squares[role] += [v * v for v in res.values()]
            for metric, name, spec in (
                ("overshoot", "mean overshoot (%)", ".2f"),
                ("settling", "mean settling (s)", ".4f"),
                ("steady", "mean steady-state error r - x' (mm)", ".4f"),
            ):
                rows.append(
                    [
                        tab.number,
                        role,
                        target.label,
                        name,
                        fmt(target.means[metric], spec),
                        UNSTABLE_SAMPLED if simulated is None else fmt(simulated[metric], spec),
                        fmt(target.scales[metric], spec),
                        fmt(res[metric], "+.2f"),
                    ]
                )
    rms = {k: math.sqrt(sum(v) / len(v)) if v else math.nan for k, v in squares.items()}
    fit_r = [r for r in calibrated if r.table in FITTED]
    pred_r = [r for r in calibrated if r.table in PREDICTED]
    body = (
        "The identified model (4.24) with its friction fitted to the thesis's experiments "
        "(`reproduce.calibration`, rerun with `python -m reproduce.calibrate [--quick]`): a deterministic "
        "two-stage grid over the Coulomb friction F_c and the static friction F_s >= F_c (Stribeck "
        "velocity 1 mm/s), at 500 Hz, separately for the two experiment families whose friction the thesis "
        "identified apart (on-off 1.3, balance 0.72, Sections 7.1.1/7.1.3). The cost is the sum of squared "
        "residuals of each controller's mean overshoot, settling time and steady-state error over three "
        "repeats (friction x0.9, x1, x1.1), each in units of the spread of the thesis's own three runs (at "
        "least 1 %, 5 ms, 5 µm). Tables 7.2 and 7.3 are fitted; **Tables 7.4 and 7.5 are predictions** of "
        "the balance family's fit, not used by it.\n\n"
        + table(
            [
                "family",
                "fitted on",
                "predicts",
                "F_c (m/s^2)",
                "F_s (m/s^2)",
                "thesis's identified F_c",
                "cost",
                "grid points",
            ],
            fit_rows,
        )
        + f"\n\nResiduals at 500 Hz (simulated mean - thesis mean, in units of the thesis's spread): RMS "
        f"{rms['fit']:.2f} on the fitted tables, {rms['prediction']:.2f} on the predicted ones.\n\n"
        + table(
            [
                "table",
                "role",
                "controller",
                "metric",
                "thesis mean",
                "calibrated simulation",
                "thesis spread",
                "residual (spreads)",
            ],
            rows,
        )
        + f"\n\nOrderings on the calibrated stage: {summary(fit_r, 'fitted')}; "
        f"{summary(pred_r, 'predicted')}.\n\n" + markdown(calibrated)
    )
    return Section("Calibrated solenoid stage: fit on Tables 7.2/7.3, prediction of Tables 7.4/7.5", body)


def section_rankings(
    ctx: Context, rankings: Sequence[MetricRanking], calibrated: Sequence[MetricRanking]
) -> Section:
    """All the Chapter 7 orderings, and the summary line."""
    line = ordering_summary(rankings, calibrated)
    ctx.finding(line.replace("**", ""))
    body = (
        f"{line}\n\nFor every metric of Tables 7.2-7.7 and every pair of controllers in a table, the "
        "thesis's relation (better, worse, or a tie) against the simulation's. Every metric is lower-is-"
        "better. Two controllers tie when their means differ by no more than the larger of their repeats' "
        "spreads (population std (7.4) over the three runs; the thesis's printed deviations for Table 7.7; "
        "none where a table prints one number, such as a deviation). A pair is reproduced when both give "
        "the same relation, a tie only by a tie. A repeat that never settled or diverged counts as worse "
        "than any value. The uncalibrated tables below are predictions of the identified models; the "
        "calibrated solenoid's orderings are in the section 'Calibrated solenoid stage'.\n\n"
        + markdown(rankings)
    )
    return Section("Controller rankings with a margin (Tables 7.2-7.7)", body)


@dataclass(frozen=True)
class ReadingRow:
    """VMRZVB at one K and rate under one reading: means over the repeats (None: a repeat never settled)."""

    table: str
    k: float
    rate: float
    reading: str
    overshoot: float
    settling: float | None
    steady: float  # mm, r - x'
    zvb_settling: float | None  # the same table's ZVB (K) at the same rate


def vmrzvb_readings(
    ctx: Context, tables: Sequence[SolenoidTable], results: dict[tuple[str, str, float], SolenoidResult]
) -> list[ReadingRow]:
    """VMRZVB of Tables 7.4/7.5 under both readings; the report's own reading is taken from ``results``,
    the other is simulated here with the same repeats."""
    other = next(r for r in VMRZVB_READINGS if r != VMRZVB_READING)
    cases = [
        (tab, exp, rate)
        for tab in tables
        for exp in tab.experiments
        if exp.controller == "vmrzvb"
        for rate in SOL_RATES
    ]
    jobs = [
        (i, spec)
        for i, (tab, exp, rate) in enumerate(cases)
        for spec in _specs(ctx, tab, exp, rate, {**exp.params[rate], "loop_gain": other})
    ]
    runs = ctx.map(lambda job: run(job[1]), jobs)
    by_case: dict[int, list[Run]] = {}
    for (i, _), r in zip(jobs, runs, strict=True):
        by_case.setdefault(i, []).append(r)
    rows = []
    for i, (tab, exp, rate) in enumerate(cases):
        zvb = next(e for e in tab.experiments if e.controller == "zvb")
        zvb_ts = summarize(zvb.label, results[tab.number, zvb.label, rate].metrics).settling_time_mean
        for reading, rs in ((VMRZVB_READING, results[tab.number, exp.label, rate].runs), (other, by_case[i])):
            row = summarize(exp.label, _metrics(rs))
            rows.append(
                ReadingRow(
                    tab.number,
                    float(exp.params[rate]["k_m"]),
                    rate,
                    reading,
                    row.overshoot_mean,
                    row.settling_time_mean,
                    row.steady_state_error_mean * 1e3,
                    zvb_ts,
                )
            )
    return rows


def section_vmrzvb_readings(
    ctx: Context, tables: Sequence[SolenoidTable], results: dict[tuple[str, str, float], SolenoidResult]
) -> Section:
    """Which VMRZVB the thesis means: the two readings side by side against Tables 7.4/7.5."""
    rows = vmrzvb_readings(ctx, tables, results)
    printed = {
        tab.number: exp.printed for tab in tables for exp in tab.experiments if exp.controller == "vmrzvb"
    }
    lines = []
    for r in rows:
        pr = printed[r.table]
        sooner = None if r.settling is None or r.zvb_settling is None else r.settling < r.zvb_settling
        lines.append(
            [
                f"{r.k:g}",
                f"{r.rate:g}",
                f"{VMRZVB_READINGS[r.reading]}{' (used)' if r.reading == VMRZVB_READING else ''}",
                fmt(r.overshoot, ".2f"),
                f"{min(pr.overshoot):.2f}-{max(pr.overshoot):.2f}",
                fmt(r.settling, ".4f"),
                fmt(pr.mean_settling, ".4f"),
                fmt(r.zvb_settling, ".4f"),
                DASH if sooner is None else ("yes" if sooner else "no"),
                fmt(r.steady, ".4f"),
                fmt(pr.mean_steady, ".4f"),
            ]
        )
    body = (
        "Sections 4.6 and 7.1.6 obtain the reference model's speed 'by varying K', and Tables 7.4/7.5 pair "
        "VMRZVB with 'ZVB (K = 6000)' and 'ZVB (K = 9000)', whose loops run at that K. Two readings of "
        "`vmrzvb` (`loop_gain`): **k_m**, the loop and the reference model both at K (the loop's K_MO stays "
        "0.8615, the model's gives unit DC gain); **k**, the loop stays at K = 7500 and only the reference "
        "model and its shaper come from K. Means over the repeats of each table:\n\n"
        + table(
            [
                "K",
                "rate (Hz)",
                "reading",
                "mean overshoot (%)",
                "thesis runs",
                "mean settling ±2 % (s)",
                "thesis",
                "ZVB (K) settling (s)",
                "VMRZVB sooner than ZVB (thesis: yes)",
                "mean ss error (mm)",
                "thesis",
            ],
            lines,
        )
        + f"\n\nThe report uses the reading **{VMRZVB_READING}** ({VMRZVB_READINGS[VMRZVB_READING]}): the "
        "reading that reproduces the thesis's results (why: docs/models.md, 'VMRZVB')."
    )
    return Section("VMRZVB: the two readings of Sections 4.6 and 7.1.6 against Tables 7.4/7.5", body)


def _vmrzvb_stable(k_mp: float, k_m: float = 9000.0) -> bool:
    """Whether the continuous linearized VMRZVB loop (`analysis.closed_loop`) is stable."""
    spec = scenario("dual_solenoid", "vmrzvb", SOL_SP, 0.01, controller_params={"k_m": k_m, "k_mp": k_mp})
    prepared = prepare(spec)
    a = closed_loop(prepared.plant, prepared.design, 10_000.0).continuous.a
    return bool(np.all(np.linalg.eigvals(a).real < 0))


def pi1_settle(results: dict[tuple[float, str], list[Run]]) -> float:
    """Mean settling time (s) of the simulated PI runs at 1 µm (nan if one never settles)."""
    mean = summarize("PI", _metrics(results[1.0, "PI"])).settling_time_mean
    return math.nan if mean is None else mean


def _solenoid_findings(ctx: Context, results: dict[tuple[str, str, float], SolenoidResult]) -> None:
    def mean(key: tuple[str, str, float], attr: str) -> float:
        values = [getattr(m, attr) for m in results[key].metrics]
        return math.nan if any(v is None for v in values) else float(sum(values) / len(values))

    on_off, zvoo = (results["7.2", label, 500.0].experiment.printed for label in ("On-off", "ZVOO"))
    ratio_os = mean_std(on_off.overshoot)[0] / mean_std(zvoo.overshoot)[0]
    ratio_ts = on_off.mean_settling / zvoo.mean_settling
    ctx.finding(
        "Section 7.1.2 claims a 'ten fold reduction of overshoot and a three fold reduction of settling "
        f"time' for ZVOO; its Table 7.2 gives {ratio_os:.1f}x and {ratio_ts:.1f}x. Its '10 microns standard "
        f"deviation' matches the printed {zvoo.dev_steady:.3f} mm but not the runs' own population std "
        f"({mean_std(zvoo.steady)[1]:.4f} mm)."
    )
    v9 = mean(("7.5", "VMRZVB (K = 9000)", 500.0), "overshoot_percent")
    z9 = mean(("7.5", "ZVB (K = 9000)", 500.0), "overshoot_percent")
    b = mean(("7.3", "Balance", 500.0), "overshoot_percent")
    bs = [mean(("7.3", "Balance", rate), "settling_time") for rate in SOL_RATES]
    (w75, z75), (w90, z90) = (dominant_pair(reference_model(k)) for k in (7500.0, 9000.0))
    resid = residual_vibration(zv(w90, z90), w75, z75)
    first_unstable = next((f"{k:g}" for k in KMP_PROBE if not _vmrzvb_stable(k)), "none")
    ctx.finding(
        "Tables 7.4/7.5, VMRZVB: under the reading that keeps the loop at K = 7500 and takes only the "
        "reference model and shaper from K (k_m = 9000), k_mp = 0.2 is too weak to make the K = 7500 loop "
        f"({w75:.1f} rad/s, zeta {z75:.4f}) follow the K = 9000 model ({w90:.1f} rad/s), and the model's "
        f"shaper leaves {resid * 100:.0f} % residual vibration (3.12) on the plant's own mode; raising k_mp "
        "does not help: that loop is unstable in continuous time from k_mp = "
        f"{first_unstable} on (of {', '.join(f'{k:g}' for k in KMP_PROBE)}), as the effective position gain "
        f"K (1 + K_MO k_mp) passes K = {undamped_gain():.0f}, where (4.39) loses its damping. The report "
        f"therefore runs loop and model both at K (at 500 Hz, K = 9000: {v9:.1f} % overshoot; ZVB {z9:.1f} "
        "%; thesis VMRZVB 0.5-3.8 %)."
    )
    ctx.finding(
        f"Table 7.3: the simulated balance overshoot at 500 Hz is {b:.1f} % (thesis 89.9-99.7 %); the linear "
        "model predicts exp(-pi zeta/sqrt(1 - zeta^2)) = "
        f"{math.exp(-math.pi * z75 / math.sqrt(1 - z75**2)) * 100:.0f} % for zeta = {z75:.4f}, and Coulomb "
        f"friction takes some of it away. It settles (2 %) in {bs[0]:.3f} s at 500 Hz and {bs[1]:.3f} s at "
        "10 kHz vs the experiment's 0.507 s, and its steady-state errors scatter around 0 instead of the "
        "experiment's consistent -0.08 to -0.15 mm: the friction sticks the simulated plunger early, "
        "wherever the decaying oscillation is."
    )
