"""Generic controllers on the friction oscillator: open loop, ZV, MRC (3.42) and MRZV (3.75)."""

from __future__ import annotations

from simulation import kernel
from simulation.controllers.base import ControllerDesign, ControllerSpec, ShaperFields, second_order
from simulation.filters import FilterFields
from simulation.params import quantity
from simulation.plants.base import FloatArray, PlantModel
from simulation.plants.friction_oscillator import FrictionOscillatorParams

PLANT = "friction_oscillator"


class ReferenceFields(FilterFields):
    """The reference model (3.41); ``None`` takes the plant's nominal value."""

    zeta_m: float | None = quantity(
        None, "1", "Reference-model damping ratio (default: the plant's zeta)", ge=0.0, lt=1.0
    )
    omega_m: float | None = quantity(
        None, "rad/s", "Reference-model natural frequency (default: the plant's)", gt=0.0
    )

    def mode(self, plant: PlantModel) -> tuple[float, float]:
        """``(omega_m, zeta_m)`` with the plant's nominal values filled in."""
        nominal = plant.params
        assert isinstance(nominal, FrictionOscillatorParams)
        omega = nominal.omega_n if self.omega_m is None else self.omega_m
        zeta = nominal.zeta if self.zeta_m is None else self.zeta_m
        return omega, zeta


class OpenLoopParams(FilterFields):
    """No parameters: u = r."""


class ZvParams(ShaperFields, ReferenceFields):
    """u = shaped r, the shaper designed for the reference model's mode."""


class MrcParams(ReferenceFields):
    """(3.42): u = r + k_mp (y_m - y)."""

    k_mp: float = quantity(100.0, "1", "Model-reference gain k_mp, (3.42)", gt=-1.0)


class MrzvParams(ShaperFields, MrcParams):
    """(3.75): u = shaped r + k_mp (y_m - y), reference model driven by the shaped r."""


def _feedforward(k_mp: float = 0.0) -> FloatArray:
    """LINEAR kernel vector of u = r + k_mp (y_m - y)."""
    return kernel.linear_vector(1.0, 0.0, k_mp=k_mp)


def build_open_loop(params: OpenLoopParams, plant: PlantModel) -> ControllerDesign:
    """u = r."""
    return ControllerDesign("open_loop", kernel.CTRL_LINEAR, _feedforward(), params)


def build_zv(params: ZvParams, plant: PlantModel) -> ControllerDesign:
    """u = r shaped by the ZV shaper of the nominal mode."""
    return ControllerDesign(
        "zv", kernel.CTRL_LINEAR, _feedforward(), params, shaper=params.impulses([params.mode(plant)])
    )


def build_mrc(params: MrcParams, plant: PlantModel) -> ControllerDesign:
    """(3.42) with the reference model (3.41)."""
    return ControllerDesign(
        "mrc",
        kernel.CTRL_LINEAR,
        _feedforward(params.k_mp),
        params,
        reference=second_order(*params.mode(plant)),
    )


def build_mrzv(params: MrzvParams, plant: PlantModel) -> ControllerDesign:
    """(3.75): MRC with the ZV shaper designed on the reference model."""
    mode = params.mode(plant)
    return ControllerDesign(
        "mrzv",
        kernel.CTRL_LINEAR,
        _feedforward(params.k_mp),
        params,
        shaper=params.impulses([mode]),
        reference=second_order(*mode),
    )


SPECS = [
    ControllerSpec("open_loop", PLANT, "Open loop", "u = r", OpenLoopParams, build_open_loop),
    ControllerSpec("zv", PLANT, "Zero vibration shaping", "(3.17)-(3.24)", ZvParams, build_zv),
    ControllerSpec("mrc", PLANT, "Model reference control", "(3.41)-(3.42)", MrcParams, build_mrc),
    ControllerSpec("mrzv", PLANT, "Model reference zero vibration", "(3.75)", MrzvParams, build_mrzv),
]
