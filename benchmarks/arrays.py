"""Benchmark g: ``simulation.simulate`` (a scenario in process, numpy arrays) against the bare compiled
loop and against python-control, for the MRZV friction-oscillator step of benchmark a at k_mp = 1 and 15.

Timed, warm, best of N, side by side in one run:

* **kernel**: ``Loop.run`` of the same samples on a loop built outside the timer (the compiled loop,
  its shaping and its output arrays: what a scenario cannot do without);
* **simulate**: the whole public call, ``simulate(dict)`` (validation, plant and controller built,
  the loop, metrics), returning full-rate arrays;
* **run_scenario**: the JSON form (decimated lists), for reference;
* **python-control**: ``input_output_response`` of the same closed loop (benchmark a's ``nlsys``).

Targets: simulate / kernel <= 1.5, python-control / simulate >= 2000.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from benchmarks.common import Row, best_of
from benchmarks.versus_control import LOOP, SAMPLE_RATE, SETPOINT, control_system, scenario
from simulation import run_scenario, simulate
from simulation.loop import Loop
from simulation.scenario import prepare

GAINS = (1.0, 15.0)


def run(quick: bool) -> tuple[list[Row], dict[str, Any]]:
    """Run benchmark g; the table rows and the details for the JSON report."""
    import control

    duration = 0.2 if quick else 1.0
    repeats = 5 if quick else 30
    rows: list[Row] = []
    details: dict[str, Any] = {"duration_s": duration, "sample_rate_hz": SAMPLE_RATE}
    for k_mp in GAINS:
        loop = dataclasses.replace(LOOP, k_mp=k_mp)
        sc = scenario(duration, loop)
        prepared = prepare(sc)
        r = np.full(round(duration * SAMPLE_RATE), SETPOINT)
        bare = Loop(prepared.plant, prepared.design, prepared.sample_rate, 0.0)
        t_kernel, _ = best_of(lambda: bare.run(r), repeats)  # noqa: B023 (called at once)
        t_simulate, response = best_of(lambda: simulate(sc), repeats)  # noqa: B023
        t_contract, _ = best_of(lambda: run_scenario(sc), repeats)  # noqa: B023
        system, command = control_system(loop), response["command"]

        def python_control(system: Any = system, command: Any = command, t: Any = response.t) -> Any:
            return control.input_output_response(system, t, command, [0.0] * 4, solve_ivp_method="RK45")

        t_control, _ = best_of(python_control, 1 if quick else 3)
        label = f"MRZV k_mp = {k_mp:g}, {duration:g} s @10 kHz"
        rows += [
            Row("g", f"{label}: bare loop (Loop.run)", t_kernel, "s"),
            Row("g", f"{label}: simulate (arrays)", t_simulate, "s"),
            Row("g", f"{label}: run_scenario (JSON lists)", t_contract, "s"),
            Row("g", f"{label}: simulate / bare loop", t_simulate / t_kernel, "x", 1.5, "lower"),
            Row("g", f"{label}: python-control / simulate", t_control / t_simulate, "x", 2000.0, "higher"),
        ]
        details[f"k_mp_{k_mp:g}"] = {
            "kernel_s": t_kernel,
            "simulate_s": t_simulate,
            "run_scenario_s": t_contract,
            "python_control_s": t_control,
            "stable": response.stable,
        }
    return rows, details
