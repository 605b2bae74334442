"""A calibrated piezo PI loop: the scale of the thesis's PI gains, fitted to Table 7.6 and judged on
Table 7.7's PI runs.

On the identified model (5.4) the experiment's best PI (K_p = 0.3, K_i = 1000) is unstable, and every
simulated RMSE of Table 5.2 is 3-5 times below the measured Table 7.6. Both follow if the printed gains
act on the stage about 14 times more weakly than the model's units say: the measured rows are nearly flat
in K_p, and their RMSE falls with K_i as an integrator-dominated loop's does (RMSE^2 T ~ tau / 2 with
tau ~ 1 / (g K_i)). The one parameter fitted is that factor ``g`` on both gains (a unit of the DAQ's
PI, or a drive gain of the real stage): a grid search minimising the squared log ratio of simulated to
measured RMSE over Table 7.6's cells of K_p 0.1-0.5 and K_i 125-1000 (:data:`FIT_KPS`, :data:`FIT_KIS`).
Table 7.7's PI runs (0.5, 1, 1.2 µm) and the rest of Table 7.6 are the prediction. The shaped
controllers (ZV, MRZV) are not rescaled: (5.4) is the loop measured under their own P gain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from reproduce.chapter5 import KIS, KPS, STEP, THESIS_76
from reproduce.report import Context, Section, fmt, run, scenario, table

RATE = 1e5  # Hz: the modes (<= 1.7 kHz) are resolved, the grid stays cheap
PI_77 = (0.3, 1000.0)  # (K_p, K_i) of Table 7.7's PI
FIT_KPS, FIT_KIS = (0.1, 0.3, 0.5), (125.0, 333.0, 1000.0)
"""The cells of Table 7.6 fitted: its moderate gains, where the measured rows are flat in K_p as an
integrator-dominated loop's are; the others are compared, not fitted."""
WINDOW = 0.2  # s, the RMSE window of (5.7)


def gains(quick: bool) -> list[float]:
    """The factors ``g`` tried, log-spaced."""
    return [float(g) for g in np.geomspace(0.03, 0.3, 11 if quick else 41)]


def rmse(kp: float, ki: float, g: float, setpoint: float = STEP) -> tuple[float | None, float | None]:
    """RMSE over 0.2 s (µm) and settling time into ±5 % (s) of PI ``(g kp, g ki)`` on (5.4); None for a
    diverged loop (or one that never settles, for the settling time)."""
    spec = scenario(
        "piezo_cruciform",
        "pi",
        setpoint,
        WINDOW,
        controller_params={"kp": g * kp, "ki": g * ki},
        rate=RATE,
        band=0.05,
    )
    r = run(spec)
    if not r.stable or r.metrics is None:
        return None, None
    return r.metrics.rmse * 1e6, r.metrics.settling_time


@dataclass(frozen=True)
class PiFit:
    """The fitted factor, its cost, and each Table 7.6 cell at it (µm; None: diverged)."""

    g: float
    cost: float
    cells: dict[tuple[float, float], float | None]
    nominal: dict[tuple[float, float], float | None]

    @property
    def verdicts_agree(self) -> int:
        """Cells whose stable/unstable verdict matches Table 7.6's."""
        return sum(
            (self.cells[kp, ki] is None) == (THESIS_76[ki][j] is None)
            for ki in KIS
            for j, kp in enumerate(KPS)
        )


def cost(cells: dict[tuple[float, float], float | None]) -> float:
    """Sum over the fitted cells of the squared log ratio simulated / measured RMSE; a diverged loop
    counts 1 (it cannot match a measured RMSE)."""
    total = 0.0
    for ki in FIT_KIS:
        for kp in FIT_KPS:
            simulated, measured = cells[kp, ki], THESIS_76[ki][KPS.index(kp)]
            assert measured is not None
            total += 1.0 if simulated is None else math.log(simulated / measured) ** 2
    return total


def grid_cells(g: float) -> dict[tuple[float, float], float | None]:
    """Table 7.6's grid simulated at factor ``g``."""
    return {(kp, ki): rmse(kp, ki, g)[0] for ki in KIS for kp in KPS}


def fit(ctx: Context) -> PiFit:
    """The factor of least :func:`cost` on the grid of :func:`gains`; the unscaled grid beside it."""
    tried = gains(ctx.quick)
    grids = ctx.map(grid_cells, [*tried, 1.0])
    costs = [cost(cells) for cells in grids[:-1]]
    best = int(np.argmin(costs))
    return PiFit(tried[best], costs[best], grids[best], grids[-1])


def section(ctx: Context, pi: PiFit) -> Section:
    """The fit on Table 7.6 and its cells at the fitted factor."""
    rows = []
    for ki in KIS:
        rows.append(
            [
                f"{ki:g}",
                *(
                    f"{fmt(pi.cells[kp, ki], '.4f') if pi.cells[kp, ki] is not None else 'Unstable'} "
                    f"({fmt(measured, '.4f') if measured is not None else 'Unstable'})"
                    for kp, measured in zip(KPS, THESIS_76[ki], strict=True)
                ),
            ]
        )
    nominal_agree = sum(
        (pi.nominal[kp, ki] is None) == (THESIS_76[ki][j] is None) for ki in KIS for j, kp in enumerate(KPS)
    )
    ctx.finding(
        "Table 7.6 vs (5.4): the measured PI grid follows from (5.4) if its printed gains act "
        f"{1 / pi.g:.1f} times more weakly than the model's units say (g = {pi.g:.4f}, fitted on 9 cells of "
        "Table 7.6): then K_i = 1000 "
        f"is stable, as measured, and {pi.verdicts_agree} of 20 stability verdicts agree (unscaled: "
        f"{nominal_agree}). The thesis gives no unit for its PI gains."
    )
    body = (
        "**Fitted on Table 7.6's moderate gains** (K_p 0.1-0.5, K_i 125-1000: 9 cells; one parameter, the "
        f"factor g on both PI gains, a grid search over {len(gains(ctx.quick))} log-spaced values in [0.03, "
        "0.3]; cost: squared log ratio of simulated to measured RMSE, 1 for a diverged loop; 1 µm "
        f"steps at {RATE / 1e3:g} kHz, RMSE (5.7) over {WINDOW:g} s). Fitted **g = {pi.g:.4f}** "
        f"(the gains act {1 / pi.g:.1f} times more weakly), cost {pi.cost:.3f}, {pi.verdicts_agree} of 20 "
        "stability verdicts as measured. Simulated RMSE in µm at g, measured (Table 7.6) in brackets (the "
        "cells outside the fitted 9 are predictions); "
        "rows K_i (1/s), columns K_p = "
        + ", ".join(f"{kp:g}" for kp in KPS)
        + ":\n\n"
        + table(["K_i", *(f"K_p = {kp:g}" for kp in KPS)], rows)
        + "\n\nWhat one factor cannot explain: the measured K_i = 3000 row is worse than K_i = 1000 (an "
        "oscillating loop), and K_p = -0.5 and K_p = 5 are much worse than the other columns; in the model "
        "at g the loop is integrator-dominated there too. A delay or a bandwidth of the amplifier (Table "
        "6.1) would be the next parameter; the thesis does not give one.\n\n"
        "Table 7.7's PI runs (next section) use the experiment's K_p = 0.3, K_i = 1000 at this g: they "
        "are its prediction, not fitted.\n"
    )
    return Section("Calibrated piezo PI: the gains' scale fitted on Table 7.6", body)
