"""A calibrated thesis solenoid stage: the friction of the identified model (4.24) fitted to Chapter 7.

The fit is a repeatable grid search (no randomness, no optimizer state): for each experiment family of
the thesis, the Coulomb friction F_c and the static friction F_s >= F_c (with the plant's Stribeck
velocity) that make the simulated table closest to the printed one, at the thesis's 500 Hz. The on-off
family (Table 7.2: on-off, ZVOO) and the balance family (Table 7.3: balance, ZVB, MRZVB) are fitted
separately, because the thesis identified different friction for them (1.3 and 0.72, Sections 7.1.1 and
7.1.3). Tables 7.4 and 7.5 (ZVB and VMRZVB, balance family) are not fitted: the balance family's fit
predicts them.

The cost is the sum over a table's controllers of squared residuals (simulated - printed) of the mean
overshoot, mean settling time and mean steady-state error over the three repeats (F_c and F_s both
scaled by ``REPEATS``), each divided by the spread of the thesis's own three runs of that metric (at
least ``FLOORS``): a residual of 1 is one experimental repeat spread. A repeat that never settles counts
its record length as its settling time. Command: ``python -m reproduce.calibrate [--quick]`` prints
the fit.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from reproduce.report import Run, run, scenario

RATE = 500.0  # Hz, the thesis's DAQ rate (Section 7.1)
X0, SETPOINT = -0.65e-3, 0.3e-3  # m (x' = 0.85 -> 1.8 mm)
FLOORS = {"overshoot": 1.0, "settling": 0.005, "steady": 0.005}  # %, s, mm: smallest residual scales
REPEATS = (0.9, 1.0, 1.1)  # factors on the friction of the three repeats
FITTED = {"7.2": "on-off", "7.3": "balance"}  # table fitted -> family it calibrates
PREDICTED = {"7.4": "balance", "7.5": "balance"}  # table predicted -> family whose fit it uses


@dataclass(frozen=True)
class Target:
    """One controller of a fitted table: how to run it, the printed means to match and their scales."""

    label: str
    controller: str
    params: dict[str, Any]
    band: float
    means: dict[str, float]  # overshoot %, settling s, steady mm (r - x'): the printed means
    scales: dict[str, float]  # the printed runs' population std, at least FLOORS


@dataclass(frozen=True)
class Friction:
    """A fitted friction: Coulomb and static (m/s^2), and the cost of the fit."""

    family: str
    coulomb: float
    static: float
    cost: float
    evaluations: int

    def plant_params(self, factor: float = 1.0) -> dict[str, float]:
        """The dual solenoid's friction parameters, both scaled by ``factor`` (a repeat's)."""
        return {"coulomb": round(self.coulomb * factor, 6), "static": round(self.static * factor, 6)}


def simulate(target: Target, coulomb: float, static: float, duration: float) -> Run:
    """One step of ``target``'s controller at 500 Hz with the given friction."""
    spec = scenario(
        "dual_solenoid",
        target.controller,
        SETPOINT,
        duration,
        plant_params={"coulomb": coulomb, "static": static},
        controller_params=target.params,
        initial=X0,
        rate=RATE,
        band=target.band,
    )
    return run(spec)


def means(runs: Sequence[Run]) -> dict[str, float] | None:
    """Mean overshoot (%), settling (s; the record length if a repeat never settles) and steady-state
    error (mm) of repeats; None if one diverged."""
    if any(r.metrics is None or not r.stable for r in runs):
        return None
    ms = [r.metrics for r in runs if r.metrics is not None]
    settle = [
        float(r.spec["duration"]) if m.settling_time is None else m.settling_time
        for r, m in zip(runs, ms, strict=True)
    ]
    return {
        "overshoot": float(np.mean([m.overshoot_percent for m in ms])),
        "settling": float(np.mean(settle)),
        "steady": float(np.mean([m.steady_state_error * 1e3 for m in ms])),
    }


def residuals(target: Target, simulated: dict[str, float] | None) -> dict[str, float]:
    """Residuals (simulated - printed) / scale of a controller's repeat means; a diverged one misses by
    100 scales on every metric."""
    if simulated is None:
        return dict.fromkeys(FLOORS, 100.0)
    return {k: (simulated[k] - target.means[k]) / target.scales[k] for k in FLOORS}


def cost(targets: Sequence[Target], simulated: Sequence[dict[str, float] | None]) -> float:
    """Sum of squared scaled residuals over the targets."""
    return float(
        sum(v * v for t, m in zip(targets, simulated, strict=True) for v in residuals(t, m).values())
    )


def grid(quick: bool) -> tuple[list[float], list[float]]:
    """The first stage's F_c values (m/s^2) and ratios F_s / F_c."""
    if quick:
        return [float(v) for v in np.geomspace(0.25, 1.6, 4)], [1.0, 2.0]
    return [float(v) for v in np.geomspace(0.2, 2.0, 7)], [1.0, 1.6, 2.5]


Mapper = Callable[[Callable[[Any], Any], Sequence[Any]], list[Any]]


def fit(family: str, targets: Sequence[Target], quick: bool = False, pmap: Mapper | None = None) -> Friction:
    """Fit (F_c, F_s) to ``targets``: a coarse grid, then a finer one around its best point."""
    duration = 0.6 if quick else 1.0
    mapper: Mapper = pmap or (lambda f, xs: [f(x) for x in xs])
    tried: dict[tuple[float, float], float] = {}

    def evaluate(points: list[tuple[float, float]]) -> None:
        todo = [p for p in points if p not in tried]
        jobs = [(p, t, f) for p in todo for t in targets for f in REPEATS]
        runs = mapper(
            lambda job: simulate(job[1], job[0][0] * job[2], job[0][0] * job[0][1] * job[2], duration), jobs
        )
        per = len(targets) * len(REPEATS)
        for i, p in enumerate(todo):
            chunk = runs[i * per : (i + 1) * per]
            n = len(REPEATS)
            tried[p] = cost(targets, [means(chunk[j * n : (j + 1) * n]) for j in range(len(targets))])

    fcs, ratios = grid(quick)
    evaluate([(round(fc, 4), ratio) for fc, ratio in itertools.product(fcs, ratios)])
    if not quick:
        fc0, r0 = min(tried, key=tried.__getitem__)
        finer = [round(fc0 * f, 4) for f in (0.88, 1.0, 1.13)]
        finer_r = sorted({max(1.0, round(r0 * f, 3)) for f in (0.8, 1.0, 1.25)})
        evaluate(list(itertools.product(finer, finer_r)))
    (fc, ratio), best = min(tried.items(), key=lambda kv: kv[1])
    return Friction(family, fc, round(fc * ratio, 6), best, len(tried))


def table_targets(tab: Any) -> list[Target]:
    """The targets of one of Chapter 7's printed solenoid tables (a ``SolenoidTable``)."""
    out = []
    for exp in tab.experiments:
        pr = exp.printed
        if tab.final_position:
            steady = [1.8 - x for x in pr.steady]
            mean_steady = 1.8 - pr.mean_steady
        else:
            steady, mean_steady = list(pr.steady), pr.mean_steady
        printed = {"overshoot": list(pr.overshoot), "settling": list(pr.settling), "steady": steady}
        out.append(
            Target(
                exp.label,
                exp.controller,
                exp.params[RATE],
                tab.band,
                {
                    "overshoot": float(np.mean(pr.overshoot)),
                    "settling": pr.mean_settling,
                    "steady": mean_steady,
                },
                {k: max(float(np.std(v)), FLOORS[k]) for k, v in printed.items()},
            )
        )
    return out


def targets_from(tables: Sequence[Any]) -> dict[str, list[Target]]:
    """The fitted tables' targets by family, from Chapter 7's printed tables (``SolenoidTable``)."""
    out: dict[str, list[Target]] = {}
    for tab in tables:
        if tab.number in FITTED:
            out.setdefault(FITTED[tab.number], []).extend(table_targets(tab))
    return out


def calibrate(
    tables: Sequence[Any],
    quick: bool = False,
    pmap: Callable[[Callable[[Any], Any], Sequence[Any]], list[Any]] | None = None,
) -> dict[str, Friction]:
    """The fitted friction of each family (``"on-off"``, ``"balance"``)."""
    return {family: fit(family, ts, quick, pmap) for family, ts in targets_from(tables).items()}


def family_of(table_number: str) -> str:
    """The experiment family whose fit a table uses."""
    return FITTED.get(table_number) or PREDICTED[table_number]
