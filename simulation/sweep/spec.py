"""The sweep spec: a base scenario, grid axes and a random design over its fields by dotted path.

``parse_spec(data)`` validates a sweep up front: the spec's own structure, the base scenario, every
dotted path against the base's models (``controller.params.k_mp`` must be a parameter of the base's
controller) and the metric names. Its errors are :class:`~simulation.catalog.ScenarioError` naming the
spec field (``grid.controller.params.kmp``). Values of a field are checked per scenario: one out of its
field's range gives that scenario an error row, never a spec error.

A list-valued field is varied whole (each grid value a JSON list: ``controller.params.filters``) or by
element, its index a path segment (``controller.params.filters.0.frequency``,
``controller.params.impulse_times.1``): the index must exist in the base's list (its default when the
base leaves it out).
"""

from __future__ import annotations

import contextlib
import math
import types
import typing
from collections.abc import Sequence
from dataclasses import dataclass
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
    "Target",
    "parse_spec",
    "target",
    "with_value",
]

MAX_SCENARIOS = 10_000_000
DEFAULT_METRICS = ("overshoot_percent", "settling_time", "steady_state_error", "rmse", "max_model_error")
_NOT_VARIED = {"include_traces": "a sweep keeps metrics only", "max_trace_points": "a sweep keeps no traces"}

Scalar = float | int | str | bool
Value = Scalar | list[Any]
"""A varied field's value: a number, name or flag, or a whole list (a list-valued field's)."""


class Axis(Params):
    """One grid axis: explicit values (a JSON list), or ``linspace``/``logspace`` ``[start, stop, n]``."""

    values: list[Value] | None = Field(
        None, min_length=1, description="Explicit values (JSON lists for a list-valued field)"
    )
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

    def points(self) -> list[Value]:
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
                    fields[path] = target(base, path).unit
        return {**fields, **{name: METRIC_UNITS.get(name, "") for name in self.metrics}}

    def explicit_base(self) -> dict[str, Any]:
        """The base scenario with each list that a path indexes written out (its default, where the base
        leaves it out), so that every row can set the element in it."""
        base, out = Scenario.model_validate(self.base), self.base
        for path in self.paths:
            found = target(base, path)
            if found.list_field is not None and not _given(out, found.list_field.split(".")):
                out = with_value(out, found.list_field.split("."), found.list_value)
        return out


def with_value(data: Any, path: Sequence[str], value: Any) -> Any:
    """A copy of ``data`` (dicts and lists) with ``value`` at ``path`` (keys and list indices; only the
    containers along the path are copied, a missing dict is made)."""
    head, *rest = path
    if isinstance(data, list):
        items, i = list(data), int(head)
        items[i] = with_value(items[i], rest, value) if rest else value
        return items
    out = dict(data)
    out[head] = with_value(out.get(head) or {}, rest, value) if rest else value
    return out


def _given(data: Any, path: Sequence[str]) -> bool:
    """Whether the dicts of ``data`` hold ``path`` (dict keys only)."""
    for name in path:
        if not isinstance(data, dict) or data.get(name) is None:
            return False
        data = data[name]
    return True


def _params_model(annotation: Any) -> type[Params] | None:
    """The Params model a field holds (also inside ``X | None``), or None."""
    candidates = typing.get_args(annotation) if isinstance(annotation, types.UnionType) else (annotation,)
    for c in candidates:
        if isinstance(c, type) and issubclass(c, Params):
            return c
    return None


def _items(annotation: Any) -> Any:
    """The element annotation of a list field (also inside ``list[X] | None``), or None."""
    candidates = typing.get_args(annotation) if isinstance(annotation, types.UnionType) else (annotation,)
    for c in candidates:
        if typing.get_origin(c) is list:
            return typing.get_args(c)[0] if typing.get_args(c) else Any
    return None


@dataclass(frozen=True)
class Target:
    """What a dotted path names in a base scenario: the field's SI unit ("" for a name, a flag or a list
    of groups), whether its value is a whole list, and the outermost list whose element it names (its
    dotted path and the base's value of it as JSON; None outside lists)."""

    unit: str
    is_list: bool
    list_field: str | None = None
    list_value: Any = None


def target(base: Scenario, path: str) -> Target:
    """What ``path`` names in ``base`` (validated); ValueError unless a sweep may vary it."""
    parts = path.split(".")
    annotation: Any = Scenario
    value: Any = base
    unit, list_field, list_value = "", None, None
    for depth, name in enumerate(parts):
        here = ".".join(parts[:depth]) or "the scenario"
        items = _items(annotation)
        if items is not None:
            if not name.isdigit():
                raise ValueError(f"{here} is a list: name an element by its index ({here}.0)")
            if value is None:
                raise ValueError(f"{here} is not set in the base: set it there to vary an element")
            if int(name) >= len(value):
                raise ValueError(
                    f"index {name} is out of range: the base's {here} has {len(value)} element(s)"
                )
            if list_field is None:
                list_field = here
                list_value = [v.model_dump(mode="json") if isinstance(v, Params) else v for v in value]
            annotation, value = items, value[int(name)]
            continue
        model = _params_model(annotation)
        if model is None:
            raise ValueError(f"{here} has no fields")
        if name not in model.model_fields:
            raise ValueError(f"{name!r} is not a field of {here}; known: {', '.join(model.model_fields)}")
        if depth == 0 and name in _NOT_VARIED:
            raise ValueError(f"{name} cannot be varied: {_NOT_VARIED[name]}")
        field = model.model_fields[name]
        extra = field.json_schema_extra
        unit = str(extra.get("unit", "")) if isinstance(extra, dict) else ""
        annotation, value = field.annotation, getattr(value, name)
        if parts[: depth + 1] == ["plant", "params"]:
            annotation = PLANTS[base.plant.model][0]
            value = annotation.model_validate(value)
        elif parts[: depth + 1] == ["controller", "params"]:
            annotation = CONTROLLERS[base.plant.model][base.controller.name].params
            value = annotation.model_validate(value)
    if _params_model(annotation) is not None:
        raise ValueError("names a group of fields, not one field")
    return Target(unit, _items(annotation) is not None, list_field, list_value)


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
    seen = 0
    for section, paths in sections:
        for path in paths:
            try:
                found = target(base, path)
            except ValueError as e:
                raise ScenarioError(f"{section}.{path}", str(e)) from None
            if section == "random.vary" and path in spec.grid:
                raise ScenarioError(f"{section}.{path}", "is already a grid axis")
            if section == "random.vary" and found.is_list:
                raise ScenarioError(
                    f"{section}.{path}", f"is a list: a draw is one number, vary an element ({path}.0)"
                )
            earlier, seen = spec.paths[:seen], seen + 1
            inside = [p for p in earlier if p.startswith(path + ".") or path.startswith(p + ".")]
            if inside:
                raise ScenarioError(f"{section}.{path}", f"overlaps the varied field {inside[0]}")
    for i, name in enumerate(spec.metrics):
        if name not in METRICS:
            raise ScenarioError(f"metrics.{i}", f"unknown metric {name!r}; known: {', '.join(METRICS)}")
    if spec.size > MAX_SCENARIOS:
        raise ScenarioError("grid", f"{spec.size} scenarios exceed {MAX_SCENARIOS}")
    return spec
