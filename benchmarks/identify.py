"""``python -m benchmarks.identify``: identification accuracy against excitation time, per kind.

The piezo rig's plant (``piezo_cruciform`` away from (5.4): modes at 3600 and 9800 rad/s, damping
0.07 and 0.02) under PI (kp 0.01, ki 150 /s) at 10 kHz, 0.5 nm rms sensor noise, excited at the
plant input over 100-4000 Hz for 1, 2, 5 and 10 s with each kind. Per run: the worst error of the two
modes' natural frequencies and damping ratios and of the DC gain (fit ``auto``), and the worst
magnitude and phase error of the measured plant where the coherence exceeds 0.9, against the exact
sampled plant. See benchmarks/README.md.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: see benchmarks/README.md

import sys
import time
from typing import Any

import numpy as np

from simulation.catalog import ControllerChoice, PlantSpec, ScenarioError, resolve
from simulation.identify.estimate import estimate
from simulation.identify.excitation import ExcitationParams, generate
from simulation.identify.experiment import input_direction, run_excitation
from simulation.identify.modal_fit import fit_modes
from simulation.identify.sampled import controller_response, plant_linear_model, plant_response
from simulation.loop import Loop, Measurement

RATE = 10_000.0
PLANT = {"omega_1": 3600.0, "zeta_1": 0.07, "omega_2": 9800.0, "zeta_2": 0.02, "gain_1": 0.8, "gain_2": 0.25}
CONTROLLER = {"kp": 0.01, "ki": 150.0}
KINDS = ("chirp", "multisine", "prbs", "stepped_sine")
DURATIONS = (1.0, 2.0, 5.0, 10.0)
BAND = (100.0, 4000.0)


def one(kind: str, duration: float) -> dict[str, Any]:
    """Identify the plant once; the errors (%, dB, deg) and the wall time of estimate + fit (s)."""
    plant, design = resolve(
        PlantSpec(model="piezo_cruciform", params=PLANT), ControllerChoice(name="pi", params=CONTROLLER)
    )
    v = input_direction(plant)
    extra = {"points": int(min(60, duration / 0.06))} if kind == "stepped_sine" else {}
    params = ExcitationParams(
        kind=kind,
        injection="plant_input",
        amplitude=1e-7,
        f_min=BAND[0],
        f_max=BAND[1],
        duration=duration,
        **extra,
    )
    signal = generate(params, RATE)
    loop = Loop(plant, design, RATE, 0.0, Measurement(noise_std=0.5e-9, seed=5))
    recording = run_excitation(loop, signal)
    start = time.perf_counter()
    grid = np.geomspace(*BAND, 200)
    known = grid if signal.lines is None else np.union1d(grid, signal.lines)
    est = estimate(recording, signal, controller_response(plant, design, RATE, v, known), grid)
    model = fit_modes(est.fine_plant, "auto", RATE)
    wall = time.perf_counter() - start
    truth = plant_linear_model(plant, design, v)
    poles = [p for p in np.linalg.eigvals(truth.a) if p.imag > 0]
    d_omega = d_zeta = 0.0
    for p in poles:
        omega, zeta = abs(p), -p.real / abs(p)
        m = min(model.modes, key=lambda m: abs(m.omega_n - omega))
        d_omega = max(d_omega, abs(m.omega_n / omega - 1) * 100)
        d_zeta = max(d_zeta, abs(m.zeta / zeta - 1) * 100)
    exact = plant_response(plant, design, RATE, v, est.plant.frequencies)
    good = est.plant.coherence > 0.9
    ratio = est.plant.response[good] / exact[good]
    return {
        "omega_pct": d_omega,
        "zeta_pct": d_zeta,
        "dc_pct": abs(model.dc_gain / truth.dc_gain - 1) * 100,
        "db": float(np.max(np.abs(20 * np.log10(np.abs(ratio))))) if good.any() else None,
        "deg": float(np.max(np.abs(np.degrees(np.angle(ratio))))) if good.any() else None,
        "coherent": float(good.mean()),
        "modes": len(model.modes),
        "wall": wall,
    }


def _cell(v: float | None, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def main() -> int:
    """Run every kind at every duration and print the table."""
    rows = []
    for kind in KINDS:
        for duration in DURATIONS:
            try:
                r = one(kind, duration)
            except ScenarioError as e:
                print(f"{kind} {duration:g} s: {e}", file=sys.stderr)
                continue
            rows.append((kind, duration, r))
            print(f"{kind} {duration:g} s done", file=sys.stderr, flush=True)
    head = (
        "| kind | stage time | omega_n error | zeta error | DC gain error "
        "| worst magnitude / phase error (coherence > 0.9) | band with coherence > 0.9 | modes fitted "
        "| estimate + fit |"
    )
    print(head)
    print("|" + "---|" * 9)
    for kind, duration, r in rows:
        print(
            f"| {kind} | {duration:g} s | {_cell(r['omega_pct'], '.3f')} % | {_cell(r['zeta_pct'], '.2f')} % "
            f"| {_cell(r['dc_pct'], '.3f')} % | {_cell(r['db'], '.2f')} dB / {_cell(r['deg'], '.2f')} deg "
            f"| {r['coherent']:.0%} | {r['modes']} | {r['wall']:.2f} s |"
        )
    print(f"(load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
