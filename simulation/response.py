"""``simulate``: a scenario run in process, its signals as numpy arrays with their units, in the spirit
of python-control's ``TimeResponseData``. :func:`simulation.scenario.run_scenario` is the same run in the
JSON contract's form (decimated lists), for the CLI and HTTP.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from simulation.catalog import resolve
from simulation.loop import INTERNALS, Block, internal_units
from simulation.plants.base import FloatArray
from simulation.scenario import Prepared, Scenario, assemble, is_stable, metric_values, prepare, run_block


@dataclass(frozen=True)
class Response:
    """A simulated scenario at full rate.

    ``signals`` maps each name to its samples: ``setpoint`` (the raw command, m), ``command`` (the
    shaped set point the loop follows, m), ``position`` (true, m), ``measured`` (as sensed, m),
    ``model_position`` (the reference model's output, m; only with a reference model) and
    ``control_<input>`` (each plant input, in ``units``), then the controller's internals
    (:data:`simulation.loop.INTERNALS`: the integrators, m s, and its output before and after the filter
    stages). ``response["position"]`` reads one.
    ``metrics`` are those of :data:`simulation.scenario.METRICS` (None where undefined).
    """

    t: FloatArray
    """Sample times, s."""
    signals: Mapping[str, FloatArray]
    units: Mapping[str, str]
    metrics: Mapping[str, float | None]
    stable: bool
    tripped: bool
    plant: str
    controller: str
    sample_rate: float
    """Hz."""

    def __getitem__(self, name: str) -> FloatArray:
        return self.signals[name]


def response(prepared: Prepared, block: Block) -> Response:
    """The :class:`Response` of a simulated block (its arrays, not copies)."""
    signals: dict[str, FloatArray] = {
        "setpoint": block.setpoint,
        "command": block.command,
        "position": block.position,
        "measured": block.measured,
    }
    if block.model_position is not None:
        signals["model_position"] = block.model_position
    units = dict.fromkeys(signals, "m")
    plant = prepared.plant
    for j, (name, unit) in enumerate(zip(plant.inputs, plant.input_units, strict=True)):
        signals[f"control_{name}"] = block.control[:, j]
        units[f"control_{name}"] = unit
    for j, (name, unit) in enumerate(zip(INTERNALS, internal_units(plant.input_units[0]), strict=True)):
        signals[name] = block.internals[:, j]
        units[name] = unit
    return Response(
        t=block.t,
        signals=signals,
        units={"t": "s", **units},
        metrics=metric_values(prepared, block),
        stable=is_stable(block, prepared.scenario.setpoint),
        tripped=block.tripped,
        plant=plant.name,
        controller=prepared.design.name,
        sample_rate=prepared.sample_rate,
    )


def simulate(scenario: Scenario | Mapping[str, Any]) -> Response:
    """Validate (a dict as the JSON contract has it), build and run one scenario; ScenarioError names a
    bad field."""
    if isinstance(scenario, Scenario):
        prepared = assemble(scenario, *resolve(scenario.plant, scenario.controller))
    else:
        prepared = prepare(scenario)
    return response(prepared, run_block(prepared))
