"""Figures 3.8-3.15 and Theorem 3.2 in simulation: the phase plane of the model error of MRC (3.42) on
the plant with Coulomb friction, with the undamped reference model of Theorem 3.2 and the damped one of
Theorem 3.3.

With ``zeta_m = 0`` the error obeys (3.55); in the plane (e_y_bar, e_v), ``e_y_bar = omega_m sqrt(1 + k_mp)
e_y`` (3.57), it runs on the circles (3.56)/(3.58) of radius and centre offset ``c = F_c / (omega_m
sqrt(1 + k_mp))``, switching between them when the plant's velocity ``e_v + v_m`` changes sign. From zero
it stays on the circle through the origin, so ``|e_y_bar| <= 2 c``, that is ``|e_y| <= F_c / (2 n^2
omega_m^2)`` on the gains (3.52) ``k_mp = 4 n^2 - 1``; the thesis's (3.60)/(3.61) bound it by twice and four
times that.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from reproduce.chapter3 import FC, OMEGA, PLANT, RATE, ZETA, R
from reproduce.report import Context, Section, figure, fmt, run, scenario, table
from simulation.analytic import kmp_for_n
from simulation.plants.base import FloatArray

PERIODS = 2.0
"""Periods of the undamped reference model simulated (2 pi / omega_m each)."""
THEOREM_N = (1, 2, 3, 5, 10)
OFF_GAIN = 24.0
"""A gain between (3.52)'s n = 2 and n = 3 (n = 2.5): it breaks the frequency constraint."""


@dataclass(frozen=True)
class ErrorOrbit:
    """The simulated model error e_y = y - y_m (m), its rate e_v (m/s) and the model's velocity v_m (m/s)."""

    k_mp: float
    zeta: float
    t: FloatArray
    e: FloatArray
    e_v: FloatArray
    v_m: FloatArray

    @property
    def n(self) -> float:
        """The frequency ratio of (3.63), ``sqrt((1 + k_mp - zeta^2) / (1 - zeta^2)) / 2``."""
        return math.sqrt((1 + self.k_mp - self.zeta**2) / (1 - self.zeta**2)) / 2

    @property
    def centre(self) -> float:
        """``c = F_c / (omega_m sqrt(1 + k_mp))`` (m/s): the circles' radius and centre offset, (3.56)."""
        return FC / (OMEGA * math.sqrt(1 + self.k_mp))

    @property
    def e_bar(self) -> FloatArray:
        """(3.57): ``omega_m sqrt(1 + k_mp) e_y`` (m/s)."""
        return OMEGA * math.sqrt(1 + self.k_mp) * self.e

    @property
    def peak(self) -> float:
        """``max |e_y|`` over the run (m)."""
        return float(np.max(np.abs(self.e)))


def orbit(k: float, zeta: float = 0.0) -> ErrorOrbit:
    """MRC at gain ``k`` on the plant with F_c = 1.5 and damping ``zeta`` (the reference model's too)."""
    duration = PERIODS * 2 * math.pi / OMEGA
    spec = scenario(
        PLANT,
        "mrc",
        R,
        duration,
        plant_params={"coulomb": FC, "zeta": zeta},
        controller_params={"k_mp": k},
        rate=RATE,
    )
    r = run(spec, points=10**7)
    assert r.ym is not None
    return ErrorOrbit(k, zeta, r.t, r.y - r.ym, np.gradient(r.y - r.ym, r.t), np.gradient(r.ym, r.t))


def tight_bound(n: float) -> float:
    """``max |e_y|`` (m) on the circle through the origin of (3.59): ``F_c / (2 n^2 omega_m^2)``."""
    return FC / (2 * n * n * OMEGA**2)


def thesis_bound(n: float) -> float:
    """(3.61): ``2 F_c / (omega_m^2 n^2)`` (m)."""
    return 2 * FC / (OMEGA**2 * n * n)


def section(ctx: Context) -> Section:
    """Theorem 3.2's bound against the simulation, and the phase planes of Figures 3.8-3.15."""
    ns = ctx.pick(THEOREM_N, (1, 2, 5))
    orbits = ctx.map(orbit, [*(kmp_for_n(n, 0.0) for n in ns), OFF_GAIN])
    damped = orbit(kmp_for_n(2, ZETA), ZETA)
    rows = [
        [
            fmt(o.n, ".3g"),
            fmt(o.k_mp, ".4g"),
            "yes" if o.k_mp != OFF_GAIN else "no",
            fmt(o.peak * 1e6, ".4f"),
            fmt(tight_bound(o.n) * 1e6, ".4f"),
            fmt(o.peak / tight_bound(o.n), ".4f"),
            fmt(thesis_bound(o.n) * 1e6, ".4f"),
        ]
        for o in orbits
    ]
    fig, ax = figure(1, 3, width=11.0, height=3.8)
    two = orbits[ns.index(2)]
    off = orbits[-1]
    theta = np.linspace(0, 2 * np.pi, 400)
    c = two.centre
    for sign, label in ((-1, "(3.56), v > 0 (Fig. 3.8)"), (1, "(3.58), v < 0 (Fig. 3.9)")):
        ax[0, 0].plot(sign * c + c * np.cos(theta), c * np.sin(theta), "--", lw=0.8, label=label)
    ax[0, 0].plot(two.e_bar, two.e_v, lw=1.0, color="k", label="simulated, n = 2 (Fig. 3.11)")
    ax[0, 0].plot(off.e_bar, off.e_v, lw=0.7, color="0.6", label=f"simulated, n = {off.n:g}")
    ax[0, 0].set_xlabel("e_y_bar = omega_m sqrt(1 + k_mp) e_y (m/s)")
    ax[0, 0].set_ylabel("e_v (m/s)")
    ax[0, 0].set_title("Theorem 3.2 (zeta_m = 0), k_mp = 4 n^2 - 1", fontsize=9)
    ax[0, 0].set_aspect("equal", adjustable="datalim")
    ax[0, 1].plot(two.t * 1e3, two.e_v * 1e3, label="e_v, n = 2 (mm/s)")
    ax[0, 1].plot(two.t * 1e3, two.v_m * 1e3 / 20, label="v_m / 20 (mm/s)")
    ax[0, 1].set_xlabel("time (ms)")
    ax[0, 1].set_ylabel("velocity (mm/s)")
    ax[0, 1].set_title("Figure 3.10: e_v against v_m", fontsize=9)
    ax[0, 2].plot(damped.e_bar, damped.e_v, lw=0.9, color="k")
    ax[0, 2].set_xlabel("e_y_bar (m/s)")
    ax[0, 2].set_ylabel("e_v (m/s)")
    ax[0, 2].set_title(f"Figs. 3.12-3.15: zeta = {ZETA}, (3.63) n = 2", fontsize=9)
    for a in ax[0]:
        a.grid(True, alpha=0.3)
    ax[0, 0].legend(fontsize=7)
    ax[0, 1].legend(fontsize=7)
    integer = orbits[:-1]
    worst = max(abs(o.peak / tight_bound(o.n) - 1) for o in integer)
    ctx.finding(
        "Theorem 3.2, (3.60)/(3.61): on (3.52)'s gains the error stays on (3.59)'s circle through the "
        "origin, so |e_y| <= F_c / (2 n^2 omega_m^2); the simulation reaches that bound within "
        f"{worst * 100:.1f} % for n = {', '.join(f'{o.n:g}' for o in integer)}. The thesis's (3.60) bounds "
        "|e_y_bar| by twice the circle's diameter and (3.61) |e_y| by four times that maximum: true, but "
        "loose."
    )
    body = (
        f"MRC (3.42) on the plant of (3.21) with F_c = {FC} m/s^2, r = {R * 1e3:g} mm, at {RATE / 1e6:g} "
        f"MHz, over {PERIODS:g} periods of the reference model. **Theorem 3.2** (zeta = zeta_m = 0) on the "
        "gains (3.52) k_mp = 4 n^2 - 1, and one n that breaks its frequency constraint. The phase curve of "
        "(3.55) runs on the circles (3.56)/(3.58) and, from zero, stays on the one through the origin "
        "(Figure 3.11), so max |e_y| = F_c / (2 n^2 omega_m^2):\n\n"
        + table(
            [
                "n",
                "k_mp",
                "(3.52) holds",
                "max |e_y| simulated (µm)",
                "F_c / (2 n^2 omega_m^2) (µm)",
                "ratio",
                "(3.61) 2 F_c / (omega_m^2 n^2) (µm)",
            ],
            rows,
        )
        + f"\n\nOff (3.52) (n = {off.n:g}) the plant's velocity changes sign while the error is away from "
        "the origin, and the error moves to larger circles: the frequency constraint is what keeps it small. "
        "With damping (Theorem 3.3, (3.65), Figures 3.12-3.15) the same switching spirals inwards; its bound "
        "(3.70) is checked in the Figure 3.16 section.\n\n" + ctx.save(fig, "fig_3_8_15", "Figures 3.8-3.15")
    )
    return Section("Figures 3.8-3.15 and Theorem 3.2: the model error's phase plane", body)
