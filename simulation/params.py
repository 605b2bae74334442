"""Parameter models: the one definition of every plant's and controller's parameters.

Each parameter set is a pydantic model (unknown fields forbidden, NaN/inf refused, bounds and
units in the JSON Schema), so validation, defaults, the API catalog and the front panel's forms
all come from the same class.
"""

from __future__ import annotations

import math
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator
from pydantic_core import InitErrorDetails, PydanticCustomError


def non_finite_at(value: Any) -> tuple[tuple[str | int, ...], float] | None:
    """The first NaN or infinity inside ``value``: where (dict keys, list indices) and which, or None."""
    stack: list[tuple[Any, tuple[str | int, ...]]] = [(value, ())]
    while stack:
        item, path = stack.pop()
        if isinstance(item, float) and not math.isfinite(item):
            return path, item
        if isinstance(item, dict):
            stack.extend((v, (*path, str(k))) for k, v in reversed(item.items()))
        elif isinstance(item, (list, tuple)):
            stack.extend((v, (*path, i)) for i, v in reversed(list(enumerate(item))))
    return None


class Params(BaseModel):
    """Base of every parameter model: frozen, strict about unknown fields and non-finite values, also
    those inside a field of free-form values (``{"params": {"kp": 1e309}}``: 422 at ``params.kp``)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _finite(cls, data: Any) -> Any:
        found = non_finite_at(data) if isinstance(data, dict) else None
        if found is not None:
            error = PydanticCustomError("finite_number", "Input should be a finite number")
            raise ValidationError.from_exception_data(
                cls.__name__, [InitErrorDetails(type=error, loc=found[0], input=str(found[1]))]
            )
        return data


def quantity(default: Any, unit: str, description: str, **bounds: Any) -> Any:
    """A pydantic field with a unit (``json_schema_extra["unit"]``), a description and bounds.

    ``bounds`` are pydantic's ``gt``, ``ge``, ``lt``, ``le``; ``unit`` is an SI unit string
    such as ``"m"``, ``"V"``, ``"rad/s"`` or ``"1"`` for dimensionless values.
    """
    return Field(default, description=description, json_schema_extra={"unit": unit}, **bounds)
