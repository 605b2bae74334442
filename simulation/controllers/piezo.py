"""Piezo controllers: the identification loop P, PI (5.6), single- and two-mode ZV (Tables 5.3/5.4,
(5.11)) and MRZV (5.12)/(5.13)."""

from __future__ import annotations

from simulation import kernel
from simulation.controllers.base import ControllerDesign, ControllerSpec, LinearModel, Mode, ShaperFields
from simulation.filters import FilterFields
from simulation.params import quantity
from simulation.plants.base import PlantModel
from simulation.plants.piezo_cruciform import PiezoCruciformParams, closed_loop_matrices

PLANT = "piezo_cruciform"
MODE_1 = Mode(omega_n=3436.9, zeta=0.08)
MODE_3 = Mode(omega_n=10264.0, zeta=0.0046)


class PParams(FilterFields):
    """The identification loop u = r - kp y of (5.4)/(5.12)."""

    kp: float = quantity(0.3, "1", "Proportional feedback gain")


class PiParams(FilterFields):
    """PI control (5.6): u = kp (r - y) + ki integral(r - y), the gains of Table 7.7."""

    kp: float = quantity(0.3, "1", "Proportional gain K_p (Table 5.2 tries -0.5 too)")
    ki: float = quantity(
        333.0, "1/s", "Integral gain K_i (the simulated optimum of 5.2.1; 1000 is unstable on (5.4))", ge=0.0
    )


class Zv1Params(ShaperFields, PParams):
    """The identification loop with a single-mode ZV shaper on the first mode (Table 5.3)."""

    modes: list[Mode] = quantity([MODE_1], "", "Modes the shaper cancels (Table 5.1)", min_length=1)


class ZvpParams(Zv1Params):
    """The identification loop with the two-mode ZV shaper (Table 5.4, (5.11))."""

    modes: list[Mode] = quantity([MODE_1, MODE_3], "", "Modes the shaper cancels (Table 5.1)", min_length=1)


class MrzvParams(ZvpParams):
    """MRZV (5.12)/(5.13): the identification loop plus model-reference P and I on y_m - y."""

    k_mp: float = quantity(0.3, "1", "Model-reference proportional gain K_mp, (5.12)", ge=0.0)
    k_mi: float = quantity(
        333.0, "1/s", "Model-reference integral gain K_mi ((5.12)'s 1000 is unstable on (5.4))", ge=0.0
    )


def _modes(params: Zv1Params) -> list[tuple[float, float]]:
    return [(m.omega_n, m.zeta) for m in params.modes]


def identified_loop(plant: PlantModel) -> LinearModel:
    """The identified closed loop (5.4) of this plant's parameters, the MRZV reference model."""
    assert isinstance(plant.params, PiezoCruciformParams)
    a, b, c = closed_loop_matrices(plant.params)
    return LinearModel(a, b[:, 0], c[0])


def build_p(params: PParams, plant: PlantModel) -> ControllerDesign:
    """u = r - kp y."""
    return ControllerDesign("p", kernel.CTRL_LINEAR, kernel.linear_vector(1.0, params.kp), params)


def build_pi(params: PiParams, plant: PlantModel) -> ControllerDesign:
    """(5.6)."""
    return ControllerDesign(
        "pi", kernel.CTRL_LINEAR, kernel.linear_vector(params.kp, params.kp, k_i=params.ki), params
    )


def build_shaped_p(params: Zv1Params, plant: PlantModel) -> ControllerDesign:
    """The P loop with a shaper on ``modes``: one mode for zv1, two for zvp (5.11)."""
    name = "zvp" if isinstance(params, ZvpParams) else "zv1"
    return ControllerDesign(
        name,
        kernel.CTRL_LINEAR,
        kernel.linear_vector(1.0, params.kp),
        params,
        shaper=params.impulses(_modes(params)),
    )


def build_mrzv(params: MrzvParams, plant: PlantModel) -> ControllerDesign:
    """(5.12): u = r~ - kp y + k_mp (y_m - y) + k_mi sum Ts (y_m - y), y_m from (5.4) driven by r~."""
    cp = kernel.linear_vector(1.0, params.kp, k_mp=params.k_mp, k_mi=params.k_mi)
    return ControllerDesign(
        "mrzv",
        kernel.CTRL_LINEAR,
        cp,
        params,
        shaper=params.impulses(_modes(params)),
        reference=identified_loop(plant),
    )


SPECS = [
    ControllerSpec("p", PLANT, "Proportional (identification loop)", "(5.3)/(5.12)", PParams, build_p),
    ControllerSpec("pi", PLANT, "PI", "(5.6)", PiParams, build_pi),
    ControllerSpec("zv1", PLANT, "Single-mode ZV", "(5.9)/(5.10), Table 5.3", Zv1Params, build_shaped_p),
    ControllerSpec("zvp", PLANT, "Two-mode ZV", "Tables 5.3/5.4, (5.11)", ZvpParams, build_shaped_p),
    ControllerSpec("mrzv", PLANT, "Model reference zero vibration", "(5.12)/(5.13)", MrzvParams, build_mrzv),
]
