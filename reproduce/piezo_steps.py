"""Figures 7.11-7.13 in simulation: the piezo's 1 µm step under PI with the experiment's K_i = 1000, the
single-mode ZV shaper (Table 5.3) and the 2-mode ZV shaper (Table 5.4), on the identified model (5.4).

The thesis's claim (Section 7.2): the single-mode shaper leaves "significant residual vibration induced
by the second vibration mode", which the 2-mode shaper removes. Measured here as the peak-to-peak of the
position after the shaper's last impulse, and the frequency of its largest spectral line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reproduce.report import UNSTABLE_SAMPLED, Context, Run, Section, figure, fmt, run, scenario, table
from simulation.analysis import Mode, closed_loop, modes
from simulation.scenario import prepare

SETPOINT = 1e-6  # m
RATE = 1e6  # Hz, Table 7.7's runs
WINDOW = 0.02  # s after the shaper's last impulse: the residual vibration's record
CASES = (
    ("Figure 7.11", "PI, K_i = 1000", "pi", {"kp": 0.3, "ki": 1000.0}),
    ("Figure 7.12", "single-mode ZV", "zv1", {"kp": 0.3}),
    ("Figure 7.13", "2-mode ZV", "zvp", {"kp": 0.3}),
)


@dataclass(frozen=True)
class ShapedStep:
    """One case: the run, its closed-loop modes on (5.4), and its residual vibration (m, Hz)."""

    figure: str
    label: str
    run: Run
    modes: list[Mode]
    residual_pp: float | None
    residual_hz: float | None


def shaped_step(figure_no: str, label: str, controller: str, params: dict[str, float]) -> ShapedStep:
    """Simulate one case noise-free and measure the vibration left after its shaper."""
    spec = scenario(
        "piezo_cruciform", controller, SETPOINT, 0.03, controller_params=params, rate=RATE, band=0.05
    )
    prepared = prepare(spec)
    loop = modes(closed_loop(prepared.plant, prepared.design, RATE).continuous)
    r = run(spec, points=10**6)
    after = (r.t >= r.shaper_duration) & (r.t < r.shaper_duration + WINDOW)
    pp = hz = None
    if r.stable and np.count_nonzero(after) > 2:
        seg = r.y[after] - np.mean(r.y[after])
        spectrum = np.abs(np.fft.rfft(seg * np.hanning(seg.size)))
        pp = float(np.ptp(seg))
        hz = float(np.fft.rfftfreq(seg.size, 1.0 / r.sample_rate)[1 + int(np.argmax(spectrum[1:]))])
    return ShapedStep(figure_no, label, r, loop, pp, hz)


def section(ctx: Context) -> Section:
    """Figures 7.11-7.13, and the finding about Figure 7.11's PI."""
    steps = ctx.map(lambda case: shaped_step(*case), CASES)
    fig, ax = figure(1, 2, height=3.8)
    rows = []
    for s in steps:
        m = s.run.metrics if s.run.stable else None
        rows.append(
            [
                s.figure,
                s.label,
                "; ".join(f"{mode.omega_n / (2 * np.pi):.1f} Hz ζ {mode.zeta:.4f}" for mode in s.modes),
                fmt(m.overshoot_percent, ".2f") if m else UNSTABLE_SAMPLED,
                fmt(m.settling_time * 1e3 if m and m.settling_time else None, ".3f")
                if m
                else UNSTABLE_SAMPLED,
                fmt(s.residual_pp * 1e9 if s.residual_pp is not None else None, ".2f"),
                fmt(s.residual_hz, ".0f"),
            ]
        )
        ax[0, 1 if s.run.shaper_duration > 0 else 0].plot(s.run.t * 1e3, s.run.y * 1e6, label=s.label, lw=0.9)
    pi, zv1, zvp = steps
    ax[0, 0].set_title("PI (K_p = 0.3, K_i = 1000) on (5.4): diverges", fontsize=9)
    ax[0, 0].set_ylim(-2, 4)
    ax[0, 1].set_title("single-mode and 2-mode ZV on (5.4)", fontsize=9)
    ax[0, 1].set_xlim(0, 10)
    for a in ax[0]:
        a.set_xlabel("time (ms)")
        a.set_ylabel("position (µm)")
        a.grid(True, alpha=0.3)
    ax[0, 1].legend(fontsize=8)
    second = max(zv1.modes, key=lambda mode: mode.omega_n).omega_n / (2 * np.pi)
    ratio = zv1.residual_pp / zvp.residual_pp if zv1.residual_pp and zvp.residual_pp else None
    rising = min(pi.modes, key=lambda mode: mode.zeta)
    ctx.finding(
        "Figure 7.11: the experiment's PI (K_p = 0.3, K_i = 1000) is unstable on the identified model (5.4): "
        f"its {rising.omega_n / (2 * np.pi):.0f} Hz closed-loop mode has ζ = {rising.zeta:.4f}, and the "
        "simulated step diverges, where the thesis shows a settled step."
    )
    body = (
        f"1 µm steps at {RATE / 1e6:g} MHz on the identified model (5.4), noise-free, {WINDOW * 1e3:g} ms of "
        "residual vibration after the shaper's last impulse (its peak-to-peak, and its largest spectral line "
        f"in {1 / WINDOW:g} Hz bins). Modes: the linear closed loop's, continuous time.\n\n"
        + table(
            [
                "figure",
                "control",
                "closed-loop modes",
                "overshoot (%)",
                "settling ±5 % (ms)",
                "residual p-p (nm)",
                "residual line (Hz)",
            ],
            rows,
        )
        + "\n\nThe thesis's claim holds in the model: the single-mode shaper leaves "
        f"{fmt(zv1.residual_pp * 1e9 if zv1.residual_pp else None, '.1f')} nm peak-to-peak at "
        f"{fmt(zv1.residual_hz, '.0f')} Hz, the loop's second mode ({second:.1f} Hz); the 2-mode shaper "
        f"leaves {fmt(ratio, '.0f')} times less. Figure 7.11's PI is not reproduced: it diverges on "
        "(5.4) (see the findings).\n\n" + ctx.save(fig, "fig_7_11_13", "Figures 7.11-7.13")
    )
    return Section("Figures 7.11-7.13: PI at K_i = 1000, single-mode and 2-mode ZV on the piezo", body)
