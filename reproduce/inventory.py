"""Every table and figure of the thesis, and what stagelab does with it: which report section reproduces
it, which module implements what it draws, or why it is not reproduced.

Statuses:

* ``reproduced``: a report section computes it from the thesis's equations; ``where`` is the start of that
  section's heading.
* ``compared``: a Chapter 7 experiment, run in simulation beside the thesis's measurements; ``where`` is
  the start of the section's heading.
* ``implemented``: a block diagram, a model or a set-up, realised as code; ``where`` is the module.
* ``not reproduced``: ``where`` says why, and what it would take.
* ``illustration``: a photograph or drawing with nothing to compute; ``where`` says what models it.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Literal

from reproduce.report import Section, table

Status = Literal["reproduced", "compared", "implemented", "not reproduced", "illustration"]
STATUSES: tuple[Status, ...] = ("reproduced", "compared", "implemented", "not reproduced", "illustration")


@dataclass(frozen=True)
class Item:
    """One table or figure of the thesis."""

    number: str
    """``"Figure 3.2"`` or ``"Table 7.7"``."""
    caption: str
    status: Status
    where: str


FIG_3_16 = "Figure 3.16:"
PHASE = "Figures 3.8-3.15 and Theorem 3.2:"
ZVOO = "Table 4.1:"
PI_GRID = "Table 5.2"
SHAPERS_5 = "Tables 5.3 and 5.4"
PIEZO_77 = "Table 7.7:"
SHAPED = "Figures 7.11-7.13:"
HYSTERESIS = "Figures 7.19 and 7.20:"

ITEMS: tuple[Item, ...] = (
    Item("Figure 1.1", "Converse effects on the cruciform actuator", "illustration",
         "piezoelectric physics; the plant `piezo_cruciform` models its result, (5.4)"),
    Item("Figure 1.2", "Polarization process", "illustration", "material science; nothing to compute"),
    Item("Figure 2.1", "Modeling of friction (Olsson et al.)", "implemented", "simulation.kernel"),
    Item("Figure 2.2", "Block diagram of an ultra-high precision positioning system", "implemented",
         "simulation.loop"),
    Item("Figure 3.1", "Input shaping convolution scheme", "implemented", "simulation.shapers"),
    Item("Figure 3.2", "Residual vibration vs viscous friction", "reproduced", "Figure 3.2:"),
    Item("Figure 3.3", "ZV step with Coulomb friction", "reproduced", "Figure 3.3:"),
    Item("Figure 3.4", "Coulomb friction vs steady-state error", "reproduced", "Figure 3.4:"),
    Item("Figure 3.5", "Block diagram of linear model reference control", "implemented",
         "simulation.controllers.generic"),
    Item("Figure 3.6", "Model reference control of a plant with friction", "implemented",
         "simulation.controllers.generic"),
    Item("Figure 3.7", "Model error, simulated and by (3.51)", "reproduced", FIG_3_16),
    Item("Figure 3.8", "Phase diagram of the error oscillator (3.57), e_v >= -v_m", "reproduced", PHASE),
    Item("Figure 3.9", "Phase diagram of the oscillator (3.60), e_v < -v_m", "reproduced", PHASE),
    Item("Figure 3.10", "Velocity of the error against that of the reference model", "reproduced", PHASE),
    Item("Figure 3.11", "Phase diagram of the oscillator (3.57)", "reproduced", PHASE),
    Item("Figure 3.12", "Phase diagram of the oscillator (3.65), e_v > -v_m", "reproduced", PHASE),
    Item("Figure 3.13", "Phase diagram of the oscillator (3.65), e_v < -v_m", "reproduced", PHASE),
    Item("Figure 3.14", "Phase diagram of the oscillator (3.65)", "reproduced", PHASE),
    Item("Figure 3.15", "Phase diagram of the oscillators (3.68) and (3.69)", "reproduced", PHASE),
    Item("Figure 3.16", "MRC step on a plant with friction", "reproduced", FIG_3_16),
    Item("Figure 3.17", "l2 norm of the error vs k_mp", "reproduced", "Figure 3.17:"),
    Item("Figure 3.18", "Block diagram of MRZV control", "implemented", "simulation.controllers.generic"),
    Item("Figure 3.19", "MRZV steady-state error vs k_mp", "reproduced", "Figure 3.19:"),
    Item("Figure 3.20", "MRZV vibration error vs k_mp", "reproduced", "Figure 3.20:"),
    Item("Figure 4.1", "Cross section of a single solenoid", "illustration",
         "the plant `dual_solenoid` models it, (4.1)-(4.20)"),
    Item("Figure 4.2", "Cross section of the dual solenoid actuator", "implemented",
         "simulation.plants.dual_solenoid"),
    Item("Figure 4.3", "Block diagram of on-off control", "implemented", "simulation.controllers.solenoid"),
    Item("Figure 4.4", "On-off step at 1.8 mm and its control signals", "reproduced", ZVOO),
    Item("Figure 4.5", "Block diagram of balance control", "implemented", "simulation.controllers.solenoid"),
    Item("Figure 4.6", "Block diagram of ZVOO control", "implemented", "simulation.controllers.solenoid"),
    Item("Figure 4.7", "Peak time t_p and tuned t_2", "reproduced", ZVOO),
    Item("Figure 4.8", "ZVOO step at 1.8 mm", "reproduced", ZVOO),
    Item("Figure 4.9", "ZVOO step at 1.65 mm", "reproduced", ZVOO),
    Item("Figure 4.10", "Block diagram of MRZVB", "implemented", "simulation.controllers.solenoid"),
    Item("Table 4.1", "ZV shaper parameters (simulation)", "reproduced", ZVOO),
    Item("Table 4.2", "ZV shaper of the linearised balance loop", "reproduced", "Table 4.2:"),
    Item("Table 4.3", "Settling time of the reference model vs K", "reproduced", "Table 4.3:"),
    Item("Figure 5.1", "Draft of the cruciform nano-actuator", "illustration",
         "the plant `piezo_cruciform` models it, (5.4)"),
    Item("Figure 5.2", "Wiring of the electrodes", "illustration",
         "one drive input of the plant `piezo_cruciform`"),
    Item("Figure 5.3", "2-mode input shaping staircase", "reproduced", SHAPERS_5),
    Item("Figure 5.4", "Block diagram of MRZV on the piezo", "implemented", "simulation.controllers.piezo"),
    Item("Table 5.1", "Identified parameters of the piezo", "implemented",
         "simulation.plants.piezo_cruciform"),
    Item("Table 5.2", "Simulated RMSE with PI gains", "reproduced", PI_GRID),
    Item("Table 5.3", "Single-mode ZV shaper parameters", "reproduced", SHAPERS_5),
    Item("Table 5.4", "2-mode ZV shaper parameters", "reproduced", SHAPERS_5),
    Item("Figure 6.1", "Sketch of the two-axis hybrid stage", "implemented", "simulation.plants.hybrid_xy"),
    Item("Figure 6.2", "Picture of the dual solenoid actuator", "illustration", "a photograph"),
    Item("Figure 6.3", "Set-up of the solenoid's control system", "implemented", "hardware.station"),
    Item("Figure 6.4", "Operating principle of the Fotonic sensor", "illustration",
         "optics; the sensor's calibration (6.1)/(6.2) is `hardware.calibration`"),
    Item("Figure 6.5", "Calibration curve of the Fotonic sensor", "implemented", "hardware.calibration"),
    Item("Figure 6.6", "The VI of the solenoid positioning system", "implemented", "backend.app"),
    Item("Figure 6.7", "Picture of the piezo nano-actuator", "illustration", "a photograph"),
    Item("Figure 6.8", "Set-up of the piezo nano-positioner", "implemented", "hardware.station"),
    Item("Table 6.1", "Properties of the 601C amplifier", "implemented", "hardware.calibration"),
    Item("Figure 7.1", "On-off steps at 1.8 mm, 3 repeats", "compared", "Table 7.2:"),
    Item("Figure 7.2", "ZVOO steps at 1.8 mm, 3 repeats", "compared", "Table 7.2:"),
    Item("Figure 7.3", "Balance control steps", "compared", "Table 7.3:"),
    Item("Figure 7.4", "ZVB steps, 3 repeats", "compared", "Table 7.3:"),
    Item("Figure 7.5", "MRZVB steps, 3 repeats", "compared", "Table 7.3:"),
    Item("Figure 7.6", "ZVB with the slow reference model (K = 6000)", "compared", "Table 7.4:"),
    Item("Figure 7.7", "VMRZVB with the slow reference model (K = 6000)", "compared", "Table 7.4:"),
    Item("Figure 7.8", "ZVB with the fast reference model (K = 9000)", "compared", "Table 7.5:"),
    Item("Figure 7.9", "VMRZVB with the fast reference model (K = 9000)", "compared", "Table 7.5:"),
    Item("Figure 7.10", "RMSE of the piezo vs PI gains", "compared", PI_GRID),
    Item("Figure 7.11", "PI step on the piezo (K_p = 0.3, K_i = 1000)", "not reproduced",
         "this PI is unstable on the identified model (5.4): its step diverges in the Figures 7.11-7.13 "
         "section; Table 7.7's runs use K_i = 333"),
    Item("Figure 7.12", "Single-mode ZV on the piezo at 1 µm", "reproduced", SHAPED),
    Item("Figure 7.13", "2-mode ZV on the piezo at 1 µm", "reproduced", SHAPED),
    Item("Figure 7.14", "2-mode ZV on the piezo at 0.5 µm", "compared", PIEZO_77),
    Item("Figure 7.15", "2-mode ZV on the piezo at 1.2 µm", "compared", PIEZO_77),
    Item("Figure 7.16", "MRZV on the piezo at 0.5 µm", "compared", PIEZO_77),
    Item("Figure 7.17", "MRZV on the piezo at 1 µm", "compared", PIEZO_77),
    Item("Figure 7.18", "MRZV on the piezo at 1.2 µm", "compared", PIEZO_77),
    Item("Figure 7.19", "Hysteresis of the open-loop piezo", "not reproduced",
         "the thesis prints no drive amplitude, frequency or loop width; the Figures 7.19 and 7.20 section "
         "draws the loop of a Bouc-Wen fitted to Table 7.7's 2-mode ZV steady states, with nothing to check "
         "it against"),
    Item("Figure 7.20", "MRZV steady state at several set points", "compared", HYSTERESIS),
    Item("Table 7.1", "ZV shaper parameters (experimental)", "not reproduced",
         "its t2 of 0.034/0.048/0.058 s were retuned by hand on the stage; the report designs t2 from "
         "simulated peak times (Table 4.1's section, which lists the difference)"),
    Item("Table 7.2", "On-off control and ZVOO", "compared", "Table 7.2:"),
    Item("Table 7.3", "Balance control, ZVB and MRZVB, K = 7500", "compared", "Table 7.3:"),
    Item("Table 7.4", "ZVB and VMRZVB, K = 6000", "compared", "Table 7.4:"),
    Item("Table 7.5", "ZVB and VMRZVB, K = 9000", "compared", "Table 7.5:"),
    Item("Table 7.6", "RMSE of the piezo with PI gains (experiment)", "compared", PI_GRID),
    Item("Table 7.7", "PI, 2-mode ZV and MRZV on the piezo", "compared", PIEZO_77),
)  # fmt: skip


def section() -> Section:
    """The report's inventory: a line per table and figure, and the count of each status."""
    counts = Counter(item.status for item in ITEMS)
    summary = ", ".join(f"{counts[s]} {s}" for s in STATUSES)
    rows = [[item.number, item.caption, item.status, item.where] for item in ITEMS]
    body = (
        f"{len(ITEMS)} tables and figures: {summary}. `where` is the report section (reproduced, "
        "compared), the module (implemented) or the reason (not reproduced, illustration).\n\n"
        + table(["item", "caption", "status", "where"], rows)
    )
    return Section("Every table and figure of the thesis", body, level=2)
