"""Dual-solenoid controllers: on-off (4.25)/(4.26), ZVOO (4.45)-(4.49), balance (4.27)/(4.28), ZVB,
MRZVB (4.50)-(4.53) and VMRZVB (Section 4.6)."""

from __future__ import annotations

from typing import Literal

import numpy as np

from simulation import kernel
from simulation.controllers.base import (
    ControllerDesign,
    ControllerSpec,
    LinearModel,
    ShaperFields,
    dominant_pair,
)
from simulation.filters import FilterFields
from simulation.params import quantity
from simulation.plants.base import FloatArray, PlantModel
from simulation.plants.dual_solenoid import DualSolenoidParams
from simulation.shapers import Impulses, from_step

PLANT = "dual_solenoid"


class OnOffParams(FilterFields):
    """On-off control (4.25)/(4.26) with the parameters (7.2)."""

    a: float = quantity(0.02e-3, "m", "Dead band a on the scaled error k_e (r - x)", ge=0.0)
    k_e: float = quantity(0.5, "1", "Error gain K_e", gt=0.0)
    u0: float = quantity(6.0, "V", "On amplitude u_0", ge=0.0)


class ZvooParams(OnOffParams):
    """Zero vibration on-off: the ZV shaper from the on-off step's overshoot and peak time, (4.43)-(4.47)."""

    overshoot: float = quantity(
        0.4079, "1", "Overshoot of the on-off step as a fraction, (4.43)", gt=0.0, lt=1.0
    )
    peak_time: float = quantity(0.060, "s", "Peak time t_p of the on-off step (1.8 mm set point)", gt=0.0)
    t2_offset: float = quantity(0.008, "s", "t_2 = t_p - offset, (4.47)", ge=0.0)


class BalanceParams(FilterFields):
    """Balance control (4.27)/(4.28) with the parameters (7.3)."""

    bal: float = quantity(4.0, "V", "Balance level Bal", gt=0.0)
    k: float = quantity(
        7500.0, "V/m", "Balance gain K (a negative one pushes away from the set point)", gt=0.0
    )
    k_mo: float = quantity(0.8615, "1", "Modify gain K_MO", gt=0.0)


class ZvbParams(ShaperFields, BalanceParams):
    """Balance control with the ZV shaper of the dominant mode of (4.39) (Table 4.2)."""


class MrzvbParams(ZvbParams):
    """MRZVB (4.50)-(4.53): balance control following the reference model (4.39)."""

    k_mp: float = quantity(0.2, "1", "Model-reference gain k_mp, (4.50) and Section 7.1.5", ge=0.0)


class VmrzvbParams(MrzvbParams):
    """VMRZVB: the reference model (4.39) and its shaper from a separately chosen balance gain."""

    k_m: float = quantity(
        9000.0, "V/m", "Balance gain of the reference model (Table 4.3: 6000 slow, 9000 fast)", gt=0.0
    )
    k_mo_m: float | None = quantity(None, "1", "K_MO of the reference model (default: unit DC gain)", gt=0.0)
    loop_gain: Literal["k", "k_m"] = quantity(
        "k",
        "",
        "Balance gain of the loop: 'k' (the loop keeps its own K, only the reference model and shaper use "
        "k_m) or 'k_m' (loop and reference model both run at k_m, Sections 4.6 and 7.1.6)",
    )


def balance_model(plant: DualSolenoidParams, bal: float, k: float, k_mo: float) -> LinearModel:
    """The balance-controlled third-order model (4.39) about x = 0, states ``[dx, dv, di2 - di1]``."""
    b0, m, d, r = plant.beta0, plant.mass, plant.d, plant.resistance
    a = np.array(
        [
            [0.0, 1.0, 0.0],
            [2 * b0 * bal**2 / (m * d**3 * r**2), -plant.viscous, b0 * bal / (m * d**2 * r)],
            [-2 * k * d / b0, -2 * bal / (d * r), -r * d / b0],
        ]
    )
    return LinearModel(a, np.array([0.0, 0.0, 2 * k * k_mo * d / b0]), np.array([1.0, 0.0, 0.0]))


def _shapeable(plant: DualSolenoidParams, bal: float, k: float) -> bool:
    """Whether (4.39) at ``bal`` and ``k`` has a damped vibration mode (0 <= zeta < 1) to shape."""
    pairs = [p for p in np.linalg.eigvals(balance_model(plant, bal, k, 1.0).a) if p.imag > 0]
    return bool(pairs) and all(p.real <= 0 for p in pairs)


def shapeable_gains(plant: DualSolenoidParams, bal: float) -> tuple[float, float] | None:
    """The balance gains K (V/m) between which (4.39) at ``bal`` (V) has a damped vibration mode to
    shape, to four digits; None when no K has one."""
    grid = np.geomspace(1.0, 1e9, 181)
    inside = [k for k in grid if _shapeable(plant, bal, float(k))]
    if not inside:
        return None

    def edge(good: float, bad: float) -> float:
        while abs(bad - good) > 1e-5 * good:
            mid = 0.5 * (good + bad)
            good, bad = (mid, bad) if _shapeable(plant, bal, mid) else (good, mid)
        return good

    low, high = float(inside[0]), float(inside[-1])
    return edge(low, low / grid[1] * grid[0]), edge(high, high * grid[1] / grid[0])


def _shaper(
    params: ZvbParams, plant: DualSolenoidParams, model: LinearModel, gain: str, k: float
) -> Impulses:
    """The shaper of (4.39)'s dominant mode; a ``k`` without a damped mode to shape is refused naming
    the gain (``gain``) and the range that has one at this balance level."""
    if _shapeable(plant, params.bal, k):
        return params.impulses([dominant_pair(model)])
    gains = shapeable_gains(plant, params.bal)
    where = "no K has one" if gains is None else f"only K from {gains[0]:.4g} to {gains[1]:.4g} V/m has one"
    raise ValueError(
        f"{gain}: with bal = {params.bal:g} V the balance model (4.39) at K = {k:g} V/m has no damped "
        f"vibration mode for the shaper: {where}"
    )


def _solenoid(plant: PlantModel) -> DualSolenoidParams:
    assert isinstance(plant.params, DualSolenoidParams)
    return plant.params


def _balance_vector(params: BalanceParams, k_mp: float = 0.0, k: float | None = None) -> FloatArray:
    return kernel.balance_vector(params.bal, params.k if k is None else k, params.k_mo, k_mp)


def build_on_off(params: OnOffParams, plant: PlantModel) -> ControllerDesign:
    """(4.25)/(4.26)."""
    return ControllerDesign(
        "on_off", kernel.CTRL_ONOFF, kernel.on_off_vector(params.a, params.k_e, params.u0), params
    )


def build_zvoo(params: ZvooParams, plant: PlantModel) -> ControllerDesign:
    """(4.45)-(4.49): the two-impulse shaper with A_1 = 1/(1 + overshoot), t_2 = t_p - offset."""
    step = from_step(params.overshoot, params.peak_time)
    shaper = Impulses(np.array([0.0, params.peak_time - params.t2_offset]), step.amplitudes)
    return ControllerDesign(
        "zvoo",
        kernel.CTRL_ONOFF,
        kernel.on_off_vector(params.a, params.k_e, params.u0),
        params,
        shaper=shaper,
    )


def build_balance(params: BalanceParams, plant: PlantModel) -> ControllerDesign:
    """(4.27)/(4.28)."""
    return ControllerDesign("balance", kernel.CTRL_BALANCE, _balance_vector(params), params)


def build_zvb(params: ZvbParams, plant: PlantModel) -> ControllerDesign:
    """Balance control with the ZV shaper of (4.39)'s dominant mode."""
    solenoid = _solenoid(plant)
    model = balance_model(solenoid, params.bal, params.k, params.k_mo)
    return ControllerDesign(
        "zvb",
        kernel.CTRL_BALANCE,
        _balance_vector(params),
        params,
        shaper=_shaper(params, solenoid, model, "k", params.k),
    )


def build_mrzvb(params: MrzvbParams, plant: PlantModel) -> ControllerDesign:
    """(4.50)-(4.53) with the reference model (4.39) at the loop's own balance parameters."""
    solenoid = _solenoid(plant)
    model = balance_model(solenoid, params.bal, params.k, params.k_mo)
    return ControllerDesign(
        "mrzvb",
        kernel.CTRL_BALANCE,
        _balance_vector(params, params.k_mp),
        params,
        shaper=_shaper(params, solenoid, model, "k", params.k),
        reference=model,
    )


def build_vmrzvb(params: VmrzvbParams, plant: PlantModel) -> ControllerDesign:
    """MRZVB whose reference model (and shaper) come from the balance gain ``k_m``; the loop runs at
    ``k`` or, with ``loop_gain = "k_m"``, at ``k_m`` too (its K_MO stays ``k_mo``)."""
    solenoid = _solenoid(plant)
    model = balance_model(
        solenoid, params.bal, params.k_m, params.k_mo if params.k_mo_m is None else params.k_mo_m
    )
    if params.k_mo_m is None:
        model = balance_model(solenoid, params.bal, params.k_m, params.k_mo / model.dc_gain)
    return ControllerDesign(
        "vmrzvb",
        kernel.CTRL_BALANCE,
        _balance_vector(params, params.k_mp, params.k_m if params.loop_gain == "k_m" else params.k),
        params,
        shaper=_shaper(params, solenoid, model, "k_m", params.k_m),
        reference=model,
    )


SPECS = [
    ControllerSpec("on_off", PLANT, "On-off", "(4.25)/(4.26)", OnOffParams, build_on_off),
    ControllerSpec("zvoo", PLANT, "Zero vibration on-off", "(4.43)-(4.49)", ZvooParams, build_zvoo),
    ControllerSpec("balance", PLANT, "Balance", "(4.27)/(4.28)", BalanceParams, build_balance),
    ControllerSpec("zvb", PLANT, "Zero vibration balance", "(4.27)/(4.28), Table 4.2", ZvbParams, build_zvb),
    ControllerSpec(
        "mrzvb", PLANT, "Model reference zero vibration balance", "(4.50)-(4.53)", MrzvbParams, build_mrzvb
    ),
    ControllerSpec(
        "vmrzvb",
        PLANT,
        "Variable model reference zero vibration balance",
        "Section 4.6",
        VmrzvbParams,
        build_vmrzvb,
    ),
]
