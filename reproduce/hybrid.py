"""The thesis's future work, measured (Section 6.1, Chapter 8; issue 13 items 1 and 7): the two-axis hybrid
stage under dual-stage control, beside the solenoid alone and the piezo alone, and a Monte Carlo of the
coarse stage's friction."""

from __future__ import annotations

import numpy as np

from reproduce.report import Context, Section, figure, fmt, table
from simulation.controllers import CONTROLLERS, build_dual_stage
from simulation.controllers.dual_stage import BASE_RATE, FOTONIC_RESOLUTION, fine_pi
from simulation.hybrid_moves import CASES, MoveResult, alone, friction_monte_carlo, move, run, tally
from simulation.plants import build_plant
from simulation.plants import hybrid_xy as hx
from simulation.plants import piezo_cruciform as pz
from simulation.trajectories import RasterSpec, raster

HEADING = "Section 6.1 / Chapter 8: the hybrid XY stage under dual-stage control"
MOVES = {"1 mm step on x": (1e-3, 0.0), "(1 mm, 0.5 mm) diagonal": (1e-3, 0.5e-3)}
DESIGNS = ("mrzvb_pi", "split")
DURATION = 0.2  # s of stage time per move
GOAL = 0.1  # s: issue 13's settling goal into +-10 nm
RASTER = 20e-6  # m: the raster's square field (issue 13, item 7)
LINE_RATE = 10.0  # lines/s
LINES = 20  # lines over the field


def _error(value: float) -> str:
    """An error in nm below 1 um, else in um."""
    return f"{fmt(value * 1e9, '.3g')} nm" if abs(value) < 1e-6 else f"{fmt(value * 1e6, '.3g')} µm"


def _settle(value: float | None) -> str:
    return "never" if value is None else f"{value * 1e3:.1f}"


def section(ctx: Context) -> Section:
    """The moves' table and figure, and the friction Monte Carlo's counts."""
    params = hx.HybridXYParams()
    plant = build_plant("hybrid_xy", params)
    stroke = hx.fine_range(params)[0]
    runs: dict[tuple[str, str], MoveResult] = {}
    rows = []
    for name in DESIGNS:
        design = build_dual_stage(plant, name, CONTROLLERS["hybrid_xy"][name].params())
        variants = [(name, design)]
        if name == DESIGNS[0]:
            variants += [("solenoid alone (MRZVB + retries)", alone(design, "coarse"))]
            variants += [("piezo alone (PI)", alone(design, "fine"))]
        for label, variant in variants:
            for move_label, target in MOVES.items():
                r = move(plant, variant, target, DURATION)
                runs[label, move_label] = r
                rows.append(
                    [
                        label,
                        move_label,
                        *(_error(e) for e in r.final_error),
                        *(_settle(s) for s in r.settling_time),
                        *(f"{100 * abs(s):.0f}" for s in r.fine_at_rest),
                        f"{r.retries[0]} / {r.retries[1]}",
                    ]
                )
    headers = [
        "controller",
        "move",
        "end error x (set point - position)",
        "end error y",
        "settled ±10 nm x (ms)",
        "y (ms)",
        "fine at rest x (% of range)",
        "y (%)",
        "coarse retries x / y",
    ]
    dual = [runs[n, m] for n in DESIGNS for m in MOVES]
    slowest = max(s for r in dual for s in r.settling_time if s is not None)
    if any(s is None or s > GOAL for r in dual for s in r.settling_time):
        ctx.finding(f"Hybrid stage: a dual-stage move misses the {GOAL * 1e3:.0f} ms settling goal.")

    draws = ctx.pick(200, 50)
    mc_rows = []
    for name in DESIGNS:
        result = friction_monte_carlo(params, name, CONTROLLERS["hybrid_xy"][name].params(), draws, seed=13)
        counts = tally(result)
        residual = np.abs([d.stuck_residual for d in result])
        mc_rows.append(
            [
                name,
                *(f"{counts[c]} ({100 * counts[c] / draws:.0f} %)" for c in CASES),
                f"{np.mean(residual > stroke) * 100:.0f} %",
                f"{np.median(residual) * 1e6:.1f}",
                f"{np.median([d.retries for d in result]):.0f}",
            ]
        )

    lines = ctx.pick(LINES, 4)  # quick: the field's first 4 lines (x's error repeats every line pair)
    pitch = RASTER / (LINES - 1)
    spec = RasterSpec(width=RASTER, height=pitch * (lines - 1), line_rate=LINE_RATE, lines=lines)
    path = raster(spec, BASE_RATE)
    scans = {}
    raster_rows = []
    for name in DESIGNS:
        defaults = CONTROLLERS["hybrid_xy"][name].params()
        for retry, ctrl in (("on", defaults), ("off", defaults.model_copy(update={"retry_pulse": 0.0}))):
            scan = run(plant, build_dual_stage(plant, name, ctrl), path.setpoints, active=path.active)
            scans[name, retry] = scan
            tr = scan.tracking
            raster_rows.append(
                [
                    name,
                    retry,
                    _error(tr.rms_error),
                    _error(tr.peak_error),
                    *(f"{_error(a.rms_error)} / {_error(a.peak_error)}" for a in (tr.x, tr.y)),
                    *(fmt(a.fine_share, ".2f") for a in (tr.x, tr.y)),
                ]
            )
    speed = float(np.max(np.abs(np.diff(path.setpoints[:, 0])))) * BASE_RATE
    fine = fine_pi()  # both designs' default fine loop
    lag = speed / (fine.ki * pz.dc_gain(params.fine_x))

    fig, ax = figure(1, 3, width=15.0, height=4.2)
    a, b, c = ax[0, 0], ax[0, 1], ax[0, 2]
    step = "1 mm step on x"
    for label in (DESIGNS[0], DESIGNS[1], "solenoid alone (MRZVB + retries)", "piezo alone (PI)"):
        r = runs[label, step]
        a.semilogy(r.block.t * 1e3, np.abs(r.block.outputs["position_x"] - 1e-3) + 1e-12, label=label, lw=0.9)
    a.axhline(10e-9, color="k", ls="--", lw=0.8, label="±10 nm")
    a.set_xlabel("time (ms)")
    a.set_ylabel("|target error x| (m)")
    a.set_title("1 mm step on x: the target's error")
    a.legend(fontsize=7)
    a.grid(True, which="both", alpha=0.3)
    r = runs[DESIGNS[0], step]
    b.plot(r.block.t * 1e3, (r.block.outputs["coarse_x"] - 1e-3) * 1e6, label="coarse x - set point")
    b.plot(r.block.t * 1e3, r.block.outputs["fine_x"] * 1e6, label="fine x")
    b.axhline(0.8 * stroke * 1e6, color="k", ls=":", lw=0.8, label="80 % of the fine range")
    b.axhline(-0.8 * stroke * 1e6, color="k", ls=":", lw=0.8)
    b.set_ylim(-60, 60)
    b.set_xlabel("time (ms)")
    b.set_ylabel("µm")
    b.set_title(f"{DESIGNS[0]}: the two stages share the move")
    b.legend(fontsize=7)
    b.grid(True, alpha=0.3)
    c.plot(path.setpoints[:, 0] * 1e6, path.setpoints[:, 1] * 1e6, "k", lw=0.6, label="set point")
    for name in DESIGNS:
        out = scans[name, "on"].block.outputs
        c.plot(out["position_x"] * 1e6, out["position_y"] * 1e6, lw=0.8, label=f"target, {name}")
    c.set_xlabel("x (µm)")
    c.set_ylabel("y (µm)")
    c.set_title(f"{RASTER * 1e6:.0f} µm raster at {LINE_RATE:.0f} lines/s, {lines} of {LINES} lines")
    c.legend(fontsize=7)
    c.grid(True, alpha=0.3)
    image = ctx.save(fig, "hybrid_dual_stage", "Dual-stage moves and a raster of the hybrid stage")

    body = (
        "The thesis names the integrated stage of Figure 6.1 as future work (Chapter 8) and never tests it; "
        "nothing here is compared with a thesis number. Plant `hybrid_xy` at its defaults (each axis the "
        "thesis's (4.24) solenoid and (5.4) piezo, fine range ±"
        f"{stroke * 1e6:.1f} µm); multi-rate loop at 10 kHz, coarse loops at 1 kHz. Modelling choices the "
        "numbers depend on: the fine loop reads the target (coarse + fine) quantised to the ADE 3800's 1 nm, "
        "without noise; the coarse loop of `mrzvb_pi` reads the Fotonic sensor quantised to "
        f"{FOTONIC_RESOLUTION * 1e6:g} µm (Section 6.1), that of `split` the target minus the fine drive "
        "times its DC gain; the ±5 nm and "
        "±10 nm are relative to that reading (the target's absolute accuracy stays the Fotonic's); "
        "friction is the thesis's F_c = 0.72 m/s² without static friction; the frame's acceleration rings "
        'the fine stage\'s 0.5 %-damped third mode (docs/models.md, "Hybrid XY stage" and "Dual-stage '
        'control").\n\n'
        + table(headers, rows)
        + f"\n\nSlowest dual-stage settling into ±10 nm: {slowest * 1e3:.1f} ms (goal {GOAL * 1e3:.0f} ms). "
        "'fine at rest' is the fine stage's displacement at the end as a share of its range (the "
        "claim keeps it within 80 %).\n\n"
        + f"**Raster**: a {RASTER * 1e6:.0f} µm x {RASTER * 1e6:.0f} µm field, {LINES} lines along x "
        f"(pitch {_error(pitch)}; run here: its first {lines}) at {LINE_RATE:.0f} lines/s (line and "
        "turnaround 0.1 s; `simulation.trajectories.raster` at its "
        f"default limits, line speed {speed * 1e3:.3g} mm/s), the target's error over the lines (not the "
        "turnarounds), the designs at their defaults and with the coarse retries off (`retry_pulse` 0). "
        "'fine share' is the fine stage's displacement range over the target's per axis. Along a line the "
        "fine loop (integral action only by default: K_p = 0, K_i = "
        f"{fine.ki:g} under a 150 Hz low-pass) runs behind by v / (K_i g) = {_error(lag)} (g the (5.4) "
        "actuator's DC gain); the field fits in the fine stage's range, and the coarse stage, at this line "
        "speed, sticks (the thesis's Coulomb friction) until its error passes the retry band: the retry "
        "pulse then jumps it by micrometres, which the fine loop takes out slowly, and those jumps are "
        "the peaks. Without retries the coarse stage stays put and the fine stage scans the field alone.\n\n"
        + table(
            [
                "design",
                "coarse retries",
                "RMS error (vector)",
                "peak error (vector)",
                "x RMS / peak",
                "y RMS / peak",
                "fine share x",
                "fine share y",
            ],
            raster_rows,
        )
        + "\n\n"
        + image
        + f"\n\n**Friction Monte Carlo** ({draws} seeded draws, 1 mm step on x, {DURATION * 1e3:.0f} ms): "
        "the x solenoid's F_c uniform in 0.5-1.6 m/s² and F_s = F_c + uniform 0-0.8 m/s². Each draw runs "
        "without retries (where the coarse first rests decides whether the fine stage alone can hold the "
        "target within 80 % of its range) and with them (recovered: the target ends within ±5 nm with the "
        "fine stage within 80 %).\n\n"
        + table(
            ["design", *CASES, "rests beyond the fine range", "median rest error (µm)", "median retries"],
            mc_rows,
        )
    )
    return Section(HEADING, body, level=2)
