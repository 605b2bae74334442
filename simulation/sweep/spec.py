"""The sweep spec: a base scenario, grid axes and a random design over its fields by dotted path.

``parse_spec(data)`` validates a sweep up front: the spec's own structure, the base scenario, every
dotted path against the base's models (``controller.params.k_mp`` must be a parameter of the base's
controller) and the metric names. Its errors are :class:`~simulation.catalog.ScenarioError` naming the
spec field (``grid.controller.params.kmp``). Values of a field are checked per scenario: one out of its
field's range gives that scenario an error row, never a spec error.
"""

from __future__ import annotations

import contextlib
import math
import types
import typing
from typing import Any, Literal

import numpy as np
from pydantic import Field, ValidationError, model_validator

from simulation.catalog import ScenarioError, first_error, resolve, validate_model
from simulation.controllers import CONTROLLERS
from simulation.params import Params
from simulation.plants import PLANTS
from simulation.scenario import METRIC_UNITS, METRICS, Scenario

__all__ = [
    "DEFAULT_METRICS",
    "MAX_SCENARIOS",
    "Axis",
    "Distribution",
    "RandomDesign",
    "SweepSpec",
    "parse_spec",
]

MAX_SCENARIOS = 10_000_000
DEFAULT_METRICS = ("overshoot_percent", "settling_time", "steady_state_error", "rmse", "max_model_error")
_NOT_VARIED = {"include_traces": "a sweep keeps metrics only", "max_trace_points": "a sweep keeps no traces"}

Scalar = float | int | str | bool


class Axis(Params):
    """One grid axis: explicit values (a JSON list), or ``linspace``/``logspace`` ``[start, stop, n]``."""

    values: list[Scalar] | None = Field(None, min_length=1, description="Explicit values")
    linspace: tuple[float, float, int] | None = Field(None, description="n values from start to stop")
    logspace: tuple[float, float, int] | None = Field(
        None, description="n values from start to stop (both > 0), evenly spaced in log"
    )

    @model_validator(mode="before")
    @classmethod
    def _list_is_values(cls, data: Any) -> Any:
        return {"values": data} if isinstance(data, list) else data

    @model_validator(mode="after")
    def _exactly_one(self) -> Axis:
        given = [k for k in ("values", "linspace", "logspace") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give a list of values, or exactly one of linspace, logspace")
        spacing = self.linspace or self.logspace
        if spacing is not None and spacing[2] < 1:
            raise ValueError("n must be >= 1")
        if self.logspace is not None and min(self.logspace[:2]) <= 0:
            raise ValueError("logspace start and stop must be > 0")
        return self

    def points(self) -> list[Scalar]:
        """The axis's values, in order."""
        if self.values is not None:
            return list(self.values)
        if self.linspace is not None:
            a, b, n = self.linspace
            return [float(v) for v in np.linspace(a, b, n)]
        assert self.logspace is not None
        a, b, n = self.logspace
        return [float(v) for v in np.logspace(math.log10(a), math.log10(b), n)]


class Distribution(Params):
    """One randomly drawn field: ``uniform [low, high]``, ``normal [mean, std]`` or
    ``log_uniform [low, high]`` (0 < low), in the field's unit."""

    uniform: tuple[float, float] | None = None
    normal: tuple[float, float] | None = None
    log_uniform: tuple[float, float] | None = None

    @model_validator(mode="after")
    def _exactly_one(self) -> Distribution:
        given = [k for k in ("uniform", "normal", "log_uniform") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of uniform, normal, log_uniform")
        a, b = getattr(self, given[0])
        if self.normal is not None and b <= 0:
            raise ValueError("normal: the standard deviation must be > 0")
        if self.normal is None and not a < b:
            raise ValueError(f"{given[0]}: low must be < high")
        if self.log_uniform is not None and a <= 0:
            raise ValueError("log_uniform: low must be > 0")
        return self


class RandomDesign(Params):
    """``n`` random draws of the ``vary`` fields from ``seed``, independent or a Latin hypercube."""

    n: int = Field(..., ge=1, le=MAX_SCENARIOS, description="Number of draws")
    seed: int = Field(0, ge=0, description="Seed of numpy's default generator")
    design: Literal["independent", "latin_hypercube"] = "independent"
    vary: dict[str, Distribution] = Field(..., min_length=1, description="Dotted field -> distribution")


class SweepSpec(Params):
    """A sweep: the product of the grid axes with each random draw, on one executor."""

    base: dict[str, Any] = Field(..., description="The base scenario (as for stagelab simulate)")
    grid: dict[str, Axis] = Field(default_factory=dict, description="Dotted field -> axis")
    random: RandomDesign | None = None
    metrics: list[str] = Field(default_factory=lambda: list(DEFAULT_METRICS), min_length=1)
    executor: Literal["local", "dask"] = "local"
    scheduler: str | None = Field(
        None, pattern=r"^(tcp|tls|inproc|ws|wss)://", description="Address of a running Dask scheduler"
    )
    workers: int | None = Field(None, ge=1, description="Worker processes (default: all cores)")

    @property
    def paths(self) -> tuple[str, ...]:
        """The varied fields: the grid's, then the random design's."""
        return (*self.grid, *(self.random.vary if self.random else ()))

    @property
    def size(self) -> int:
        """Number of scenarios."""
        return math.prod(len(a.points()) for a in self.grid.values()) * (self.random.n if self.random else 1)

    def units(self) -> dict[str, str]:
        """The SI unit of each column of the table: the varied fields' ("1" dimensionless, "" for names
        and flags, and for any field a stored spec of an older version no longer names) and the metrics'."""
        fields = dict.fromkeys(self.paths, "")
        with contextlib.suppress(ValidationError):
            base = Scenario.model_validate(self.base)
            for path in self.paths:
                with contextlib.suppress(ValueError, KeyError):
                    fields[path] = check_path(base, path)
        return {**fields, **{name: METRIC_UNITS.get(name, "") for name in self.metrics}}


def _params_model(annotation: Any) -> type[Params] | None:
    """The Params model a field holds (also inside ``X | None``), or None."""
    candidates = typing.get_args(annotation) if isinstance(annotation, types.UnionType) else (annotation,)
    for c in candidates:
        if isinstance(c, type) and issubclass(c, Params):
            return c
    return None


def check_path(base: Scenario, path: str) -> str:
    """The SI unit of the leaf field of ``base`` that ``path`` names ("" when it has none: a name, a
    flag); ValueError unless a sweep may vary it."""
    model: type[Params] = Scenario
    parts = path.split(".")
    for depth, name in enumerate(parts):
        where = ".".join(parts[:depth]) or "the scenario"
        if name not in model.model_fields:
            raise ValueError(f"{name!r} is not a field of {where}; known: {', '.join(model.model_fields)}")
        if depth == 0 and name in _NOT_VARIED:
            raise ValueError(f"{name} cannot be varied: {_NOT_VARIED[name]}")
        inner = _params_model(model.model_fields[name].annotation)
        if parts[: depth + 1] == ["plant", "params"]:
            inner = PLANTS[base.plant.model][0]
        elif parts[: depth + 1] == ["controller", "params"]:
            inner = CONTROLLERS[base.plant.model][base.controller.name].params
        if inner is None:
            if depth != len(parts) - 1:
                raise ValueError(f"{'.'.join(parts[: depth + 1])} has no fields")
            extra = model.model_fields[name].json_schema_extra
            return str(extra.get("unit", "")) if isinstance(extra, dict) else ""
        model = inner
    raise ValueError("names a group of fields, not one field")


def parse_spec(data: Any) -> SweepSpec:
    """Validate a sweep spec (a JSON object); ScenarioError names the offending spec field."""
    if not isinstance(data, dict):
        raise ScenarioError("sweep", "must be a JSON object")
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as e:
        loc, message = first_error(e)
        raise ScenarioError(".".join(str(p) for p in loc if p != "values") or "sweep", message) from None
    base = validate_model(Scenario, spec.base, "base.")
    assert isinstance(base, Scenario)
    try:
        resolve(base.plant, base.controller)
    except ScenarioError as e:
        raise ScenarioError(f"base.{e.field}", e.detail) from None
    sections: list[tuple[str, list[str]]] = [("grid", list(spec.grid))]
    if spec.random is not None:
        sections.append(("random.vary", list(spec.random.vary)))
    for section, paths in sections:
        for path in paths:
            try:
                check_path(base, path)
            except ValueError as e:
                raise ScenarioError(f"{section}.{path}", str(e)) from None
            if section == "random.vary" and path in spec.grid:
                raise ScenarioError(f"{section}.{path}", "is already a grid axis")
    for i, name in enumerate(spec.metrics):
        if name not in METRICS:
            raise ScenarioError(f"metrics.{i}", f"unknown metric {name!r}; known: {', '.join(METRICS)}")
    if spec.size > MAX_SCENARIOS:
        raise ScenarioError("grid", f"{spec.size} scenarios exceed {MAX_SCENARIOS}")
    return spec
