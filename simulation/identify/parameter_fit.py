"""Time-domain least squares of a plant's own parameters from a recorded trace.

The recorded plant inputs are replayed into the plant (the compiled kernel, Coulomb friction and
its stick-slip included) from rest at the first measured position, and the chosen parameters are
adjusted until the simulated position matches the measured one (``scipy.optimize.least_squares``).
A plant unstable on its own (the dual solenoid: its magnetic stiffness is negative) drifts away from
any open-loop replay, so it is replayed in its closed loop instead (:class:`ClosedLoop`): the recorded
raw set point and excitation drive the controller that ran, on the plant with the trial parameters.
Each parameter's standard uncertainty is the square root of the diagonal of ``s^2 (J^T J)^-1``
(J the Jacobian at the solution, ``s^2`` the residual variance), valid for white measurement noise.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from simulation import kernel
from simulation.controllers.base import ControllerDesign
from simulation.loop import HOLD_PARAMS, Loop
from simulation.params import Params
from simulation.plants import PLANTS, build_plant
from simulation.plants.base import FloatArray


@dataclass(frozen=True)
class ParameterFit:
    """The fitted parameters (all of them, the free ones adjusted), each free one's standard
    uncertainty (same unit), the rms residual (m) and the rms of the measurement about its mean (m)."""

    params: Params
    uncertainty: dict[str, float]
    residual_rms: float
    signal_rms: float


@dataclass(frozen=True)
class ClosedLoop:
    """What a closed-loop replay runs: the controller that was in the loop, the raw set point of each
    sample (m) and the excitation added to its outputs (samples x inputs, plant input units)."""

    design: ControllerDesign
    setpoint: FloatArray
    injection: FloatArray


def replay_closed(
    plant_name: str, params: Params, loop: ClosedLoop, sample_rate: float, initial: float
) -> FloatArray:
    """The position (m) of plant ``plant_name`` with ``params`` in ``loop``, from rest at ``initial`` (m)."""
    run = Loop(build_plant(plant_name, params), loop.design, sample_rate, initial, limit=np.inf)
    block = run.run(loop.setpoint, injection=loop.injection)
    position = np.full(loop.setpoint.shape[0], np.nan)
    position[: block.position.size] = block.position
    return position


def replay(
    plant_name: str, params: Params, control: FloatArray, sample_rate: float, initial: float
) -> FloatArray:
    """The position (m) of plant ``plant_name`` with ``params`` driven by ``control`` (samples x
    inputs, held over each sample) from rest at ``initial`` (m) with the first inputs applied."""
    plant = build_plant(plant_name, params)
    u = np.ascontiguousarray(control, dtype=float)
    hold = ControllerDesign("replay", kernel.CTRL_HOLD, u[0].copy(), HOLD_PARAMS)
    loop = Loop(plant, hold, sample_rate, initial, limit=np.inf)
    block = loop.run(np.full(u.shape[0], initial), injection=u - u[0])
    position = np.full(u.shape[0], np.nan)
    position[: block.position.size] = block.position
    return position


def fit_parameters(
    plant_name: str,
    start: Params,
    free: Sequence[str],
    control: FloatArray,
    measured: FloatArray,
    sample_rate: float,
    closed: ClosedLoop | None = None,
) -> ParameterFit:
    """Least-squares estimates of the ``free`` parameters of ``plant_name``, starting from ``start``
    (every other parameter held at its value there), from the recorded plant inputs ``control``
    (samples x inputs) and the measured position ``measured`` (m) at ``sample_rate`` (Hz); replayed
    in ``closed`` (the loop the record was taken in) instead of from ``control`` when given.

    Raises ValueError naming a parameter that does not exist or is not a number."""
    model = PLANTS[plant_name][0]
    for name in free:
        if name not in model.model_fields or not isinstance(getattr(start, name), float):
            raise ValueError(f"{name}: not a numeric parameter of {plant_name}")
    y = np.asarray(measured, dtype=float)
    base = {name: float(getattr(start, name)) for name in free}
    scale = np.array([abs(v) if v != 0 else 1.0 for v in base.values()])
    x0 = np.array(list(base.values())) / scale
    fields = model.model_fields
    lo = np.array([_bound(fields[n].metadata, "lower") for n in free]) / scale
    hi = np.array([_bound(fields[n].metadata, "upper") for n in free]) / scale
    x0 = np.clip(x0, lo + 1e-12, hi - 1e-12)

    def params_at(x: FloatArray) -> Params:
        return start.model_copy(update={n: float(v) for n, v in zip(free, x * scale, strict=True)})

    def residual(x: FloatArray) -> FloatArray:
        if closed is None:
            sim = replay(plant_name, params_at(x), control, sample_rate, float(y[0]))
        else:
            sim = replay_closed(plant_name, params_at(x), closed, sample_rate, float(y[0]))
        r = sim - y
        return np.asarray(np.where(np.isfinite(r), r, 1.0))

    result = scipy.optimize.least_squares(
        residual, x0, bounds=(lo, hi), x_scale="jac", diff_step=1e-4, tr_solver="lsmr"
    )
    r = result.fun
    dof = max(1, r.size - len(free))
    variance = float(r @ r) / dof
    jtj = result.jac.T @ result.jac
    cov = np.linalg.pinv(jtj) * variance
    sigma = np.sqrt(np.clip(np.diag(cov), 0.0, None)) * scale
    return ParameterFit(
        params=params_at(result.x),
        uncertainty={n: float(s) for n, s in zip(free, sigma, strict=True)},
        residual_rms=float(np.sqrt(np.mean(r**2))),
        signal_rms=float(np.std(y)),
    )


def _bound(metadata: list[object], side: str) -> float:
    """A pydantic field's lower or upper bound (``ge``/``gt``, ``le``/``lt``), or -inf/inf."""
    names = ("ge", "gt") if side == "lower" else ("le", "lt")
    for item in metadata:
        for name in names:
            value = getattr(item, name, None)
            if value is not None:
                return float(value)
    return -np.inf if side == "lower" else np.inf
