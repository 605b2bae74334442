"""What a controller hands to the loop: its kernel vector, its shaper and its reference model."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from pydantic import model_validator

from simulation.filters import FilterFields, FilterStage
from simulation.params import Params, quantity
from simulation.plants.base import FloatArray, PlantModel
from simulation.shapers import IDENTITY, Impulses, design


@dataclass(frozen=True)
class LinearModel:
    """A continuous-time SISO state-space model ``dx = A x + B u``, ``y = C x`` (SI units)."""

    a: FloatArray
    b: FloatArray
    c: FloatArray

    @property
    def dc_gain(self) -> float:
        """Static gain ``-C A^-1 B``."""
        return float(-self.c @ np.linalg.solve(self.a, self.b))

    def rest_state(self, output: float) -> FloatArray:
        """The equilibrium state whose output is ``output``."""
        return np.asarray(-np.linalg.solve(self.a, self.b) * (output / self.dc_gain), dtype=np.float64)


@dataclass(frozen=True)
class ControllerDesign:
    """A controller ready to run: kernel ``kind`` and vector ``cp`` (the sample period slot is
    filled by the loop), the shaper applied to the set point, and the reference model driven by
    the shaped set point (``None`` without one)."""

    name: str
    kind: int
    cp: FloatArray
    params: Params
    shaper: Impulses = IDENTITY
    reference: LinearModel | None = None

    @property
    def filters(self) -> list[FilterStage]:
        """The filter stages in series with the output (:class:`FilterFields`), none for parameters
        without them."""
        return list(self.params.filters) if isinstance(self.params, FilterFields) else []


@dataclass(frozen=True)
class ControllerSpec:
    """A registry entry: the parameter model and the builder of one controller of one plant."""

    name: str
    plant: str
    title: str
    equations: str
    params: type[Params]
    build: Callable[[Any, PlantModel], Any]
    """The builder: a ``ControllerDesign``, or for a dual-stage controller of the hybrid stage a
    ``simulation.controllers.dual_stage.DualStageDesign`` (``build_controller`` refuses those)."""


class Mode(Params):
    """One vibration mode a shaper is designed for."""

    omega_n: float = quantity(100.0, "rad/s", "Natural frequency of the mode", gt=0.0)
    zeta: float = quantity(0.03, "1", "Damping ratio of the mode", ge=0.0, lt=1.0)


class ShaperFields(Params):
    """The input shaper of a shaped controller: a design kind, or explicit impulses."""

    shaper: Literal["zv", "zvd", "ei", "none"] = quantity(
        "zv", "", "Shaper design: zero vibration (3.17)-(3.20), ZVD, extra-insensitive, or none"
    )
    impulse_times: list[float] | None = quantity(
        None,
        "s",
        "Explicit impulse times (first 0), e.g. designed from a measured step; overrides the design",
    )
    impulse_amplitudes: list[float] | None = quantity(
        None, "1", "Explicit impulse amplitudes (sum 1), given with impulse_times"
    )

    @model_validator(mode="after")
    def _impulses_together(self) -> ShaperFields:
        if (self.impulse_times is None) != (self.impulse_amplitudes is None):
            raise ValueError("impulse_times and impulse_amplitudes must be given together")
        if self.impulse_times is not None and self.impulse_amplitudes is not None:
            Impulses(np.array(self.impulse_times, float), np.array(self.impulse_amplitudes, float))
        return self

    def impulses(self, modes: list[tuple[float, float]]) -> Impulses:
        """The shaper: the explicit impulses if given, else the design for ``modes``."""
        if self.impulse_times is not None and self.impulse_amplitudes is not None:
            return Impulses(np.array(self.impulse_times, float), np.array(self.impulse_amplitudes, float))
        if self.shaper == "none":
            return IDENTITY
        return design(modes, self.shaper)


def second_order(omega: float, zeta: float) -> LinearModel:
    """The reference model (3.41): unit-gain second order with ``omega`` (rad/s) and ``zeta``."""
    return LinearModel(
        np.array([[0.0, 1.0], [-(omega**2), -2 * zeta * omega]]),
        np.array([0.0, omega**2]),
        np.array([1.0, 0.0]),
    )


def dominant_pair(model: LinearModel) -> tuple[float, float]:
    """``(omega_n, zeta)`` of the least-damped complex pole pair of ``model``."""
    poles = np.linalg.eigvals(model.a)
    pairs = [p for p in poles if p.imag > 0]
    if not pairs:
        raise ValueError("the model has no oscillatory mode to shape")
    p = min(pairs, key=lambda q: -q.real / abs(q))
    return float(abs(p)), float(-p.real / abs(p))
