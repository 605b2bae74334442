"""The worker side of a sweep: ``run_chunk(plan, values) -> rows``, in whatever process runs it.

A :class:`Runner` is made once per plan and process. It validates the base scenario once; a row whose
varied fields are all plant or controller parameters re-validates only those parameter sets, and each
distinct plant and controller is built once (the design of a shaper or a reference model is shared by all
rows that share its parameters). Making the runner also runs a two-sample scenario of the base's plant,
so the process compiles its loop kernel once, before its first timed row.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from simulation.catalog import (
    ControllerChoice,
    PlantSpec,
    ScenarioError,
    resolve_controller,
    resolve_plant,
    validate_request,
)
from simulation.controllers import ControllerDesign
from simulation.plants.base import PlantModel
from simulation.scenario import Prepared, Scenario, assemble, is_stable, metric_values, run_block
from simulation.sweep.spec import SweepSpec, Value, with_value

__all__ = ["Plan", "Row", "Runner", "error_row", "plan_of", "run_chunk"]

Row = dict[str, Any]
_log = logging.getLogger(__name__)
_CACHE_ENTRIES = 4096
_PARAMS = ("plant.params.", "controller.params.")


@dataclass(frozen=True)
class Plan:
    """What a worker needs besides the values: the base scenario (metrics only), the varied fields and
    the metrics to keep. ``key`` identifies the plan across processes."""

    base: dict[str, Any]
    paths: tuple[str, ...]
    metrics: tuple[str, ...]
    key: str


def plan_of(spec: SweepSpec) -> Plan:
    """The plan of a validated spec."""
    base = {**spec.explicit_base(), "include_traces": False}
    paths, metrics = spec.paths, tuple(spec.metrics)
    return Plan(base, paths, metrics, json.dumps([base, paths, metrics], sort_keys=True))


def error_row(plan: Plan, values: Sequence[Value], field: str, message: str) -> Row:
    """The row of a scenario that could not run: ``stable`` and the metrics null."""
    return {
        **dict(zip(plan.paths, values, strict=True)),
        "stable": None,
        **dict.fromkeys(plan.metrics),
        "error": {"field": field, "message": message},
    }


class Runner:
    """Runs the scenarios of one plan in this process, sharing validation and built models."""

    def __init__(self, plan: Plan) -> None:
        self.plan = plan
        self.base = validate_request(Scenario, plan.base, "scenario")
        self._params_only = all(p.startswith(_PARAMS) for p in plan.paths)
        self._plants: dict[str, PlantModel | ScenarioError] = {}
        self._designs: dict[str, ControllerDesign | ScenarioError] = {}
        warm = self.prepare(self.base)
        run_block(
            dataclasses.replace(
                warm, scenario=self.base.model_copy(update={"duration": 2 / warm.sample_rate})
            )
        )

    def scenario(self, values: Sequence[Value]) -> Scenario:
        """The scenario of one row: only the changed parameter sets are re-validated (by resolve)."""
        if not self._params_only:
            data = self.plan.base
            for path, value in zip(self.plan.paths, values, strict=True):
                data = with_value(data, path.split("."), value)
            return validate_request(Scenario, data, "scenario")
        plant, controller = dict(self.base.plant.params), dict(self.base.controller.params)
        for path, value in zip(self.plan.paths, values, strict=True):
            section, _, rest = path.split(".", 2)
            if section == "plant":
                plant = with_value(plant, rest.split("."), value)
            else:
                controller = with_value(controller, rest.split("."), value)
        return self.base.model_copy(
            update={
                "plant": PlantSpec.model_construct(model=self.base.plant.model, params=plant),
                "controller": ControllerChoice.model_construct(
                    name=self.base.controller.name, params=controller
                ),
            }
        )

    def _cached(self, cache: dict[str, Any], key: str, build: Any) -> Any:
        if key not in cache:
            if len(cache) >= _CACHE_ENTRIES:
                cache.clear()
            try:
                cache[key] = build()
            except ScenarioError as e:
                cache[key] = e
        found = cache[key]
        if isinstance(found, ScenarioError):
            raise found
        return found

    def prepare(self, scenario: Scenario) -> Prepared:
        """Resolve a scenario's plant and controller, each built once per distinct parameter set."""
        plant_key = json.dumps([scenario.plant.model, scenario.plant.params], sort_keys=True)
        plant: PlantModel = self._cached(self._plants, plant_key, lambda: resolve_plant(scenario.plant))
        design_key = json.dumps(
            [plant_key, scenario.controller.name, scenario.controller.params], sort_keys=True
        )
        design: ControllerDesign = self._cached(
            self._designs, design_key, lambda: resolve_controller(plant, scenario.controller)
        )
        return assemble(scenario, plant, design)

    def row(self, values: Sequence[Value]) -> Row:
        """Simulate one scenario; its row, or its error row (a defect is logged and blamed on
        ``"scenario"``)."""
        try:
            prepared = self.prepare(self.scenario(values))
            block = run_block(prepared)
            metrics = metric_values(prepared, block)
        except ScenarioError as e:
            return error_row(self.plan, values, e.field, e.detail)
        except Exception as e:
            _log.exception("scenario failed unexpectedly")
            return error_row(self.plan, values, "scenario", f"internal error: {type(e).__name__}: {e}")
        return {
            **dict(zip(self.plan.paths, values, strict=True)),
            "stable": is_stable(block, prepared.scenario.setpoint),
            **{name: metrics.get(name) for name in self.plan.metrics},
            "error": None,
        }


_runners: dict[str, Runner] = {}


def runner(plan: Plan) -> Runner:
    """This process's runner of ``plan`` (made, and the kernel compiled, on first use)."""
    if plan.key not in _runners:
        _runners.clear()
        _runners[plan.key] = Runner(plan)
    return _runners[plan.key]


def run_chunk(plan: Plan, values: Sequence[Sequence[Value]]) -> list[Row]:
    """The rows of consecutive scenarios of a plan (the task every executor runs)."""
    r = runner(plan)
    return [r.row(v) for v in values]
