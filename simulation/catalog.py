"""The catalog: which plants and controllers exist (the registries of ``simulation.plants`` and
``simulation.controllers``), their resolution from names and parameters, and the field error that every
layer builds from a pydantic ``ValidationError``.

Every refusal names the offending input by its dotted path (``ScenarioError.field``), e.g.
``plant.params.coulomb`` or ``controller.params.filters.0.frequency``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

from pydantic import Field, ValidationError

from simulation import filters
from simulation.controllers import (
    CONTROLLERS,
    ControllerDesign,
    DualStageDesign,
    LoopMismatchError,
    build_controller,
    build_dual_stage,
)
from simulation.params import Params, quantity
from simulation.plants import PLANTS, build_plant
from simulation.plants.base import PlantModel

P = TypeVar("P", bound=Params)
D = TypeVar("D")

SHAPERS = {
    "zv": "Zero vibration, two impulses per mode (3.17)-(3.20)",
    "zvd": "Zero vibration and derivative: three impulses, robust to frequency error",
    "ei": "Extra-insensitive: three impulses, residual vibration within 5 % over a wide band",
}
"""The input-shaper kinds (name: description)."""


class ScenarioError(ValueError):
    """Invalid input; the message starts with the dotted path of the offending field."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.detail = message


def first_error(error: ValidationError) -> tuple[tuple[int | str, ...], str]:
    """The first error of ``error``: its location and its message. A validator's own ``"key: message"``
    (a ``ValueError`` that names a field, e.g. ``"coarse_x.static: must be >= ..."``) adds ``key`` to the
    location; pydantic's ``"Value error, "`` prefix goes."""
    first = error.errors()[0]
    loc: tuple[int | str, ...] = tuple(first["loc"])
    message = str(first["msg"]).removeprefix("Value error, ")
    inner, sep, rest = message.partition(": ")
    if sep and inner.replace("_", "").replace(".", "").isalnum():
        return (*loc, inner), rest
    return loc, message


def field_error(error: ValidationError, prefix: str = "") -> ScenarioError:
    """``error`` as a ScenarioError naming its field by dotted path after ``prefix``
    (e.g. ``"plant.params."``)."""
    loc, message = first_error(error)
    path = ".".join(str(p) for p in loc)
    return ScenarioError(prefix + path if path else prefix.rstrip("."), message)


class PlantSpec(Params):
    """Which plant, with which parameters (missing ones take the thesis's values)."""

    model: str = quantity(..., "", "Plant model name")
    params: dict[str, Any] = Field(default_factory=dict, description="Plant parameters")


class ControllerChoice(Params):
    """Which controller, with which parameters."""

    name: str = quantity(..., "", "Controller name (see the catalog of the plant)")
    params: dict[str, Any] = Field(default_factory=dict, description="Controller parameters")


def validate_request(model: type[P], data: Any, what: str) -> P:
    """Validate a top-level JSON object (``what`` names it in the error when it is not an object)."""
    if not isinstance(data, dict):
        raise ScenarioError(what, "must be a JSON object")
    request = validate_model(model, data, "")
    assert isinstance(request, model)
    return request


def validate_model(model: type[Params], data: Any, prefix: str) -> Params:
    """Validate ``data`` as ``model``; ScenarioError names the field, prefixed with ``prefix``."""
    try:
        return model.model_validate(data)
    except ValidationError as e:
        raise field_error(e, prefix) from None


def resolve_plant(plant: PlantSpec) -> PlantModel:
    """Validate and build a plant; ScenarioError names the bad field."""
    if plant.model not in PLANTS:
        raise ScenarioError("plant.model", f"unknown model {plant.model!r}; known: {', '.join(PLANTS)}")
    plant_params = validate_model(PLANTS[plant.model][0], plant.params, "plant.params.")
    try:
        return build_plant(plant.model, plant_params)
    except (ValueError, ArithmeticError) as e:  # e.g. a mode at 1e300 rad/s overflows its matrices
        raise ScenarioError("plant.params", str(e)) from None


def _built(
    model: PlantModel, controller: ControllerChoice, build: Callable[[PlantModel, str, Params], D]
) -> D:
    """``controller`` of a built plant, validated and built by ``build``; ScenarioError names the bad field
    (``controller.name`` also for a controller of the other loop)."""
    specs = CONTROLLERS[model.name]
    if controller.name not in specs:
        raise ScenarioError(
            "controller.name",
            f"unknown controller {controller.name!r} for {model.name}; known: {', '.join(specs)}",
        )
    ctrl_params = validate_model(specs[controller.name].params, controller.params, "controller.params.")
    try:
        return build(model, controller.name, ctrl_params)
    except LoopMismatchError as e:
        raise ScenarioError("controller.name", str(e)) from None
    except ValueError as e:
        raise _named(e, ctrl_params) from None


def resolve_controller(model: PlantModel, controller: ControllerChoice) -> ControllerDesign:
    """Validate and build a controller of a built plant; ScenarioError names the bad field."""
    return _built(model, controller, build_controller)


def resolve_dual_stage(model: PlantModel, controller: ControllerChoice) -> DualStageDesign:
    """Validate and build a dual-stage controller of a built plant (``hybrid_xy``); ScenarioError names
    the bad field."""
    return _built(model, controller, build_dual_stage)


def _named(error: ValueError, params: Params) -> ScenarioError:
    """A design's refusal as a ScenarioError: one that names a parameter (``"k: ..."``,
    ``"filters.0.frequency: ..."``) names ``controller.params.<it>``."""
    inner, sep, rest = str(error).partition(": ")
    if sep and inner.split(".")[0] in type(params).model_fields:
        return ScenarioError(f"controller.params.{inner}", rest)
    return ScenarioError("controller.params", str(error))


def check_rate(design: ControllerDesign, sample_rate: float) -> None:
    """Refuse filter stages that ``sample_rate`` (Hz) cannot run (at or above its Nyquist frequency):
    ScenarioError naming ``controller.params.filters.<i>.<field>``."""
    try:
        filters.check_rate(design.filters, sample_rate)
    except ValueError as e:
        raise _named(e, design.params) from None


def resolve(plant: PlantSpec, controller: ControllerChoice) -> tuple[PlantModel, ControllerDesign]:
    """Validate and build a plant and a controller; ScenarioError names the bad field."""
    model = resolve_plant(plant)
    return model, resolve_controller(model, controller)


def describe() -> dict[str, Any]:
    """Every plant with its controllers (JSON Schemas with bounds, units and defaults, for generated
    forms), and the shaper kinds."""
    plants = {}
    for name, (model, _) in PLANTS.items():
        plants[name] = {
            "schema": model.model_json_schema(),
            "defaults": model().model_dump(mode="json"),
            "controllers": {
                c.name: {
                    "title": c.title,
                    "equations": c.equations,
                    "schema": c.params.model_json_schema(),
                    "defaults": c.params().model_dump(mode="json"),
                }
                for c in CONTROLLERS[name].values()
            },
        }
    return {"plants": plants, "shapers": SHAPERS}
