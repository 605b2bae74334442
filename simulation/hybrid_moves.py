"""Moves of the hybrid XY stage under a dual-stage controller, and what they achieve: where the target
ends, when it settles into a band, how much of its range the fine stage holds, how often the coarse loop
retried (issue 13, items 1 and 7)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simulation import kernel
from simulation.channels import Channel
from simulation.controllers import build_dual_stage
from simulation.controllers.dual_stage import BASE_RATE, DualStageDesign
from simulation.multirate import MultiRateBlock, MultiRateLoop
from simulation.params import Params
from simulation.plants import build_plant
from simulation.plants import hybrid_xy as hx
from simulation.plants.base import FloatArray, PlantModel
from simulation.tracking import TrackingMetrics, tracking_metrics

AXES = ("x", "y")
REST_SHARE = 0.8  # the fine stage's share of its range allowed at rest (issue 13's claim)
END_BAND = 5e-9  # m: where the target must end (issue 13's claim)


def start(
    plant: PlantModel, design: DualStageDesign, at: tuple[float, float] = (0.0, 0.0), seed: int = 0
) -> MultiRateLoop:
    """The loop at rest with both coarse stages at ``at`` (m) and the design's rest inputs held."""
    params = plant.params
    assert isinstance(params, hx.HybridXYParams)
    u0 = np.array(design.rest_inputs)
    x0 = hx.rest_xy(params, at, u0)
    return MultiRateLoop(plant, design.channels, BASE_RATE, x0, u0, seed)


def axis_of(channel: Channel) -> int:
    """The axis (0: x, 1: y) of the output a channel reads."""
    return AXES.index(channel.measure[-1])


def setpoints(design: DualStageDesign, targets: FloatArray) -> FloatArray:
    """Each channel's set point (samples x channels, m) from the target's (samples x 2: x, y, m): the
    target's on the axis it reads."""
    return np.column_stack([targets[:, axis_of(ch)] for ch in design.channels])


def alone(design: DualStageDesign, stage: str) -> DualStageDesign:
    """The design's ``"coarse"`` (retrying balance) or ``"fine"`` channels only: the other stage is held
    (coils at the start's balance level, piezo drives at 0)."""
    coarse = stage == "coarse"
    channels = tuple(ch for ch in design.channels if (ch.design.kind == kernel.CTRL_RETRY) == coarse)
    return DualStageDesign(f"{design.name} ({stage} alone)", design.params, channels, design.rest_inputs)


@dataclass(frozen=True)
class MoveResult:
    """One move: its block, its tracking (per axis: settling into the band from t = 0, final error = set
    point - position, ``simulation.tracking``), and per axis (x, y) the fine stage's displacement at the
    end as a fraction of its range and the coarse loop's retries."""

    block: MultiRateBlock
    tracking: TrackingMetrics
    fine_at_rest: tuple[float, float]
    retries: tuple[int, int]

    @property
    def final_error(self) -> tuple[float, float]:
        """Set point minus the target's position at the end, per axis (m)."""
        return self.tracking.x.final_error, self.tracking.y.final_error

    @property
    def settling_time(self) -> tuple[float | None, float | None]:
        """When the target last enters the band, per axis (s; None: never)."""
        return self.tracking.x.settling_time, self.tracking.y.settling_time


def run(
    plant: PlantModel,
    design: DualStageDesign,
    targets: FloatArray,
    at: tuple[float, float] | None = None,
    band: float = 10e-9,
    active: FloatArray | None = None,
    seed: int = 0,
) -> MoveResult:
    """Run the target's set points ``targets`` (samples x 2: x, y, m; one per base-rate sample from t = 0)
    from rest with the coarse stages at ``at`` (m; None: the first set point) and measure the tracking:
    settling into ``+-band`` (m) of the last set point, the errors over the samples where ``active`` (a
    mask; None: all) is true. A run cut short by a trip is measured up to the trip."""
    params = plant.params
    assert isinstance(params, hx.HybridXYParams)
    loop = start(plant, design, (float(targets[0, 0]), float(targets[0, 1])) if at is None else at, seed)
    block = loop.run(setpoints(design, targets))
    done = len(block.t)
    positions = np.column_stack([block.outputs[f"position_{axis}"] for axis in AXES])
    fine = np.column_stack([block.outputs[f"fine_{axis}"] for axis in AXES])
    mask = None if active is None else active[:done]
    tracking = tracking_metrics(block.t, targets[:done], positions, band=band, active=mask, fine=fine)
    retries = [
        sum(
            int(loop.controller_state(k)[kernel.RS_COUNT])
            for k, ch in enumerate(design.channels)
            if ch.design.kind == kernel.CTRL_RETRY and axis_of(ch) == i
        )
        for i in range(2)
    ]
    at_rest = fine[-1] / np.array(hx.fine_range(params))
    return MoveResult(block, tracking, (float(at_rest[0]), float(at_rest[1])), (retries[0], retries[1]))


def move(
    plant: PlantModel,
    design: DualStageDesign,
    target: tuple[float, float],
    duration: float,
    at: tuple[float, float] = (0.0, 0.0),
    band: float = 10e-9,
    seed: int = 0,
) -> MoveResult:
    """Step the target from ``at`` to ``target`` (m) at t = 0 and run ``duration`` s; settling into
    ``+-band`` (m) of the target."""
    targets = np.tile(np.array(target, dtype=float), (round(duration * BASE_RATE), 1))
    return run(plant, design, targets, at, band, seed=seed)


@dataclass(frozen=True)
class FrictionDraw:
    """One friction draw of the Monte Carlo: the x solenoid's F_c and F_s (m/s^2); where its coarse stage
    first comes to rest without retries (m from the target) and whether the fine stage alone then holds
    the target within its 80 %; with the retries, the retries fired and whether the target ends within
    ``+-5 nm`` with the fine stage inside 80 % of its range."""

    coulomb: float
    static: float
    stuck_residual: float
    fine_alone_holds: bool
    retries: int
    recovered: bool


def _holds(result: MoveResult) -> bool:
    return abs(result.final_error[0]) <= END_BAND and abs(result.fine_at_rest[0]) <= REST_SHARE


def friction_monte_carlo(
    params: hx.HybridXYParams,
    controller: str,
    controller_params: Params,
    draws: int,
    seed: int,
    coulomb: tuple[float, float] = (0.5, 1.6),
    extra_static: tuple[float, float] = (0.0, 0.8),
    step: float = 1e-3,
    duration: float = 0.2,
) -> list[FrictionDraw]:
    """A 1 mm step on x (``step``, m) under dual-stage ``controller`` for ``draws`` seeded friction draws of
    the x solenoid: F_c uniform in ``coulomb``, F_s = F_c + uniform ``extra_static`` (m/s^2). Each draw runs
    twice: without retry pulses (``retry_pulse`` 0) and with ``controller_params``'s."""
    rng = np.random.default_rng(seed)
    no_retry = controller_params.model_copy(update={"retry_pulse": 0.0})
    out = []
    for _ in range(draws):
        fc = float(rng.uniform(*coulomb))
        fs = fc + float(rng.uniform(*extra_static))
        solenoid = params.coarse_x.model_copy(update={"coulomb": fc, "static": fs})
        plant = build_plant("hybrid_xy", params.model_copy(update={"coarse_x": solenoid}))
        plain = move(plant, build_dual_stage(plant, controller, no_retry), (step, 0.0), duration)
        retried = move(plant, build_dual_stage(plant, controller, controller_params), (step, 0.0), duration)
        residual = step - float(plain.block.outputs["coarse_x"][-1])
        out.append(FrictionDraw(fc, fs, residual, _holds(plain), retried.retries[0], _holds(retried)))
    return out


CASES = ("fine takes the residual", "stuck outside, recovered by retries", "not recovered")


def tally(draws: list[FrictionDraw]) -> dict[str, int]:
    """How many draws fall in each of ``CASES``: the fine stage alone holds the target where the coarse
    first rests; it does not, and the retries recover it; neither."""
    counts = dict.fromkeys(CASES, 0)
    for d in draws:
        counts[CASES[0] if d.fine_alone_holds else CASES[1] if d.recovered else CASES[2]] += 1
    return counts
