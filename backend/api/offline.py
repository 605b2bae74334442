"""Offline work: the catalog, scenario simulations and linear analysis (as fast as possible)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from fastapi import APIRouter, Body
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, ConfigDict, Field

from backend.api.deps import unprocessable
from backend.auth import Operator, Reader
from simulation.analysis import Linearization, linearize
from simulation.catalog import ScenarioError, describe
from simulation.scenario import MULTI_AXIS, ScenarioResult, run_scenario

router = APIRouter(prefix="/api", tags=["offline"])

JsonSchema = dict[str, Any]
"""A JSON Schema document (of a parameter model: bounds, units, defaults): the forms' source."""


class CatalogEntry(BaseModel):
    """A parameter model: its JSON Schema and its defaults."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True)

    json_schema: JsonSchema = Field(alias="schema", description="JSON Schema of the parameters")
    defaults: dict[str, Any] = Field(description="Every parameter's default, SI units")


class CatalogController(CatalogEntry):
    """A controller of a plant."""

    title: str
    equations: str = Field(description="The thesis's equations it implements")


class CatalogPlant(CatalogEntry):
    """A plant and its controllers."""

    controllers: dict[str, CatalogController]


class Catalog(BaseModel):
    """Every plant with its controllers, and the shaper kinds (name: description)."""

    model_config = ConfigDict(extra="forbid")

    plants: dict[str, CatalogPlant]
    shapers: dict[str, str]


@router.get("/catalog", response_model=Catalog)
def get_catalog(who: Reader) -> dict[str, Any]:
    """Everything that can be simulated or run, with parameter schemas for generated forms."""
    return describe()


async def _offline(work: Callable[[Any], dict[str, Any]], data: dict[str, Any]) -> dict[str, Any]:
    """Run library ``work`` off the event loop; its ScenarioError becomes a 422 naming the field."""
    try:
        return await run_in_threadpool(work, data)
    except ScenarioError as e:
        raise unprocessable(e.field, e.detail) from None


@router.post("/simulations", response_model=ScenarioResult, response_model_exclude_unset=True)
async def simulate(who: Operator, scenario: dict[str, Any] = Body(...)) -> dict[str, Any]:  # noqa: B008
    """Run a scenario (the library's JSON contract) offline, as fast as possible; one axis only."""
    return await _offline(_one_axis, scenario)


def _one_axis(data: Any) -> dict[str, Any]:
    """``run_scenario`` of a single-axis scenario; a two-axis plant is refused naming ``plant.model`` (its
    ``HybridScenarioResult`` is not this route's answer: ``stagelab simulate`` or ``run_scenario`` run it)."""
    plant = data.get("plant") if isinstance(data, dict) else None
    if isinstance(plant, dict) and plant.get("model") in MULTI_AXIS:
        raise ScenarioError(
            "plant.model", f"{plant['model']} is two-axis: run it with `stagelab simulate` or run_scenario"
        )
    return run_scenario(data)


@router.post("/analysis/linearize", response_model=Linearization)
async def analyse(who: Operator, request: dict[str, Any] = Body(...)) -> dict[str, Any]:  # noqa: B008
    """Linear analysis of plant + controller: poles, sampled poles, DC gain, dominant mode, ZV shaper."""
    return await _offline(linearize, request)
