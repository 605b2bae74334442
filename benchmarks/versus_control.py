"""Benchmark a: one MRZV step on the friction oscillator, stagelab vs python-control, speed and accuracy.

The loop: friction oscillator (3.44) (zeta 0.03, omega 100 rad/s, F_c 1.5 m/s^2, F_v 0), MRZV (3.75)
``u = r~ + k_mp (y_m - y)`` with the ZV shaper and the reference model (3.41) at the plant's nominal
mode, a 1 mm step (the thesis's r = 1e-3 m), 1 s, outputs at 10 kHz.

``k_mp = 1``, not the default 100: sampled at 10 kHz, the zero-order hold removes about
``omega_cl T / 2`` of damping, which for k_mp = 100 (omega_cl = 1005 rad/s, 0.05) exceeds the plant's
0.03, so the 10 kHz loop would diverge. k_mp = 1 (omega_cl = 141 rad/s) keeps it stable.

What is compared, and why it is fair:

* **Speed.** stagelab runs the loop as it runs on a rig: the law evaluated at 10 kHz and held between
  samples. The timed call is the whole public ``run_scenario(dict)`` (validation, set-up, simulation,
  metrics, traces), warm (numba compiled beforehand). python-control gets the natural user model: an
  ``nlsys`` with states ``[y, v, y_m, v_m]``, the law evaluated continuously, ``sign(v)`` friction,
  the shaped command (stagelab's own 10 kHz command samples) as the input signal, and
  ``input_output_response`` with its defaults (``solve_ivp_method='RK45'``, rtol 1e-3, atol 1e-6);
  only that call is timed (the system is built outside the timer). Both produce the same 10 kHz record.
  The two describe slightly different controllers (sampled vs continuous law; their exact solutions
  differ by the "ZOH model gap" reported). To compare like with like on the *same* continuous model as
  well, stagelab is also timed with the continuous law approximated at 1 MHz (controller MRC, fed
  python-control's interpolated input sampled at 1 MHz, the law held for 1 us only).
* **Accuracy.** Each simulator is measured against the exact solution of the model it integrates
  (see ``benchmarks.reference``): stagelab at 10 kHz against the closed-form sampled-data solution,
  python-control and stagelab at 1 MHz against the event-located DOP853 solution (rtol 1e-12) of the
  continuous model. The error is the largest ``|y - y_exact|`` over the 10 kHz samples.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from benchmarks.common import Row, best_of
from benchmarks.reference import FloatArray, OscillatorLoop, continuous_reference, sampled_reference
from simulation.catalog import ControllerChoice, PlantSpec, resolve
from simulation.loop import Loop
from simulation.scenario import run_scenario

SAMPLE_RATE = 10_000.0
SETPOINT = 1e-3
LOOP = OscillatorLoop(omega=100.0, zeta=0.03, coulomb=1.5, viscous=0.0, k_mp=1.0)


def scenario(duration: float, loop: OscillatorLoop = LOOP) -> dict[str, Any]:
    """The stagelab scenario of this benchmark (of ``loop``)."""
    return {
        "plant": {
            "model": "friction_oscillator",
            "params": {"zeta": loop.zeta, "omega_n": loop.omega, "coulomb": loop.coulomb, "viscous": 0.0},
        },
        "controller": {"name": "mrzv", "params": {"k_mp": loop.k_mp, "shaper": "zv"}},
        "setpoint": SETPOINT,
        "duration": duration,
        "sample_rate": SAMPLE_RATE,
    }


def control_system(loop: OscillatorLoop = LOOP) -> Any:
    """The same closed loop as a python-control ``nlsys``: states ``[y, v, y_m, v_m]``, input ``r~``."""
    import control

    w, z, fc, fv, k = loop.omega, loop.zeta, loop.coulomb, loop.viscous, loop.k_mp
    wm, zm = loop.omega_m, loop.zeta_m

    def update(t: float, x: FloatArray, u: FloatArray, params: dict[str, Any]) -> list[float]:
        y, v, ym, vm = x
        r = u[0]
        law = r + k * (ym - y)
        dv = -2 * z * w * v - w * w * y + w * w * law - fv * v - fc * np.sign(v)
        return [v, dv, vm, -2 * zm * wm * vm - wm * wm * ym + wm * wm * r]

    def output(t: float, x: FloatArray, u: FloatArray, params: dict[str, Any]) -> float:
        return float(x[0])

    return control.nlsys(
        update, output, inputs=["r"], outputs=["y"], states=["y", "v", "y_m", "v_m"], name="mrzv"
    )


def _stagelab_fine(t: FloatArray, command: FloatArray, rate: float) -> FloatArray:
    """stagelab with the law at ``rate`` (the continuous law approximated), fed the interpolated
    command; positions at the times ``t``."""
    plant, design = resolve(
        PlantSpec(model="friction_oscillator", params=scenario(1.0)["plant"]["params"]),
        ControllerChoice(name="mrc", params={"k_mp": LOOP.k_mp}),
    )
    step = round(rate / SAMPLE_RATE)
    fine_t = np.arange((t.size - 1) * step + 1) / rate
    loop = Loop(plant, design, rate, 0.0)
    block = loop.run(np.interp(fine_t, t, command))
    out: FloatArray = block.position[::step]
    return out


def run(quick: bool) -> tuple[list[Row], dict[str, Any]]:
    """Run benchmark a; the table rows and the details for the JSON report."""
    duration = 0.2 if quick else 1.0
    sc = scenario(duration)
    t_stagelab, res = best_of(lambda: run_scenario(sc), 3 if quick else 20)
    t = np.asarray(res["traces"]["t"])
    y_stagelab = np.asarray(res["traces"]["position"])
    command = np.asarray(res["traces"]["command"])
    if t.size != round(duration * SAMPLE_RATE):
        raise RuntimeError("the traces were decimated: raise max_trace_points")

    import control

    system = control_system()

    def python_control() -> FloatArray:
        resp = control.input_output_response(system, t, command, [0.0] * 4, solve_ivp_method="RK45")
        y: FloatArray = np.asarray(resp.outputs, dtype=float)
        return y

    t_control, y_control = best_of(python_control, 1 if quick else 3)

    fine_rate = 1e6
    t_fine, y_fine = best_of(lambda: _stagelab_fine(t, command, fine_rate), 1 if quick else 3)

    exact_sampled = sampled_reference(LOOP, command, SAMPLE_RATE)
    exact_continuous = continuous_reference(LOOP, t, command, rtol=1e-12)
    reference_spread = float(np.max(np.abs(exact_continuous - continuous_reference(LOOP, t, command, 1e-10))))

    def err(y: FloatArray, ref: FloatArray) -> float:
        return float(np.max(np.abs(y - ref)))

    e_stagelab = err(y_stagelab, exact_sampled)
    e_control = err(y_control, exact_continuous)
    e_fine = err(y_fine, exact_continuous)
    gap = err(exact_sampled, exact_continuous)
    speedup = t_control / t_stagelab
    label = f"MRZV {duration:g} s @10 kHz"
    rows = [
        Row("a", f"{label}: stagelab run_scenario", t_stagelab, "s"),
        Row("a", f"{label}: python-control input_output_response", t_control, "s"),
        Row("a", f"{label}: speed ratio python-control / stagelab", speedup, "x", 1000.0, "higher"),
        Row("a", "max |y - exact|, python-control (continuous model)", e_control, "m"),
        Row(
            "a",
            "max |y - exact|, stagelab (sampled model) vs python-control's",
            e_stagelab,
            "m",
            e_control,
            "lower",
        ),
        Row("a", "stagelab, continuous law @1 MHz: time", t_fine, "s"),
        Row("a", "stagelab, continuous law @1 MHz: speed ratio", t_control / t_fine, "x"),
        Row("a", "stagelab, continuous law @1 MHz: max |y - exact|", e_fine, "m", e_control, "lower"),
        Row("a", "ZOH model gap: exact sampled vs exact continuous", gap, "m"),
    ]
    details = {
        "duration_s": duration,
        "sample_rate_hz": SAMPLE_RATE,
        "setpoint_m": SETPOINT,
        "loop": LOOP.__dict__,
        "stagelab_run_scenario_s": t_stagelab,
        "python_control_s": t_control,
        "speed_ratio": speedup,
        "stagelab_1MHz_s": t_fine,
        "speed_ratio_1MHz": t_control / t_fine,
        "error_m": {
            "stagelab_10kHz_vs_exact_sampled": e_stagelab,
            "python_control_vs_exact_continuous": e_control,
            "stagelab_1MHz_vs_exact_continuous": e_fine,
            "zoh_model_gap": gap,
            "continuous_reference_rtol_1e-12_vs_1e-10": reference_spread,
        },
        "final_position_m": {
            "stagelab_10kHz": float(y_stagelab[-1]),
            "exact_sampled": float(exact_sampled[-1]),
            "python_control": float(y_control[-1]),
            "exact_continuous": float(exact_continuous[-1]),
        },
    }
    return rows, details
