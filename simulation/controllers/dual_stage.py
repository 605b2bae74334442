"""Dual-stage controllers of the hybrid XY stage (issue 13, item 3): per axis a coarse solenoid loop and
a fine piezo loop on the multi-rate kernel, the coarse re-centring the fine stage.

- ``mrzvb_pi``: the coarse MRZVB (4.50)-(4.53) on its Fotonic sensor (the target's error minus the fine
  stage's displacement, read at the Fotonic's 6 um), the fine PI (5.6) on the target at 10 kHz taking the
  residual within its range.
- ``split``: the decoupled split: the fine PI on the target takes the whole error at once; the coarse ZVB
  loop reads the target minus the fine stage's displacement estimated from its drive (nanometre
  readings), so it takes the fine's correction over at the coarse loop's bandwidth (the crossover) and
  re-centres it: the fine keeps the high-frequency part, the coarse the low.

Both coarse loops fire retry pulses when their stage rests outside a band (the RETRY kernel), and the
fine integrator holds while its error pushes its drive further into the amplifier's rails (anti-windup):
when the fine stage saturates the coarse loop takes over and the fine re-centres. A design is pure data
(its channels), so a live rig can switch or retune it between blocks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pydantic import field_validator

from simulation import kernel
from simulation.channels import Channel
from simulation.controllers.base import ControllerDesign, ControllerSpec
from simulation.controllers.piezo import PiParams, build_pi
from simulation.controllers.solenoid import MrzvbParams, ZvbParams, build_mrzvb, build_zvb
from simulation.filters import FilterStage
from simulation.params import Params, quantity
from simulation.plants import build_plant
from simulation.plants import hybrid_xy as hx
from simulation.plants import piezo_cruciform as pz
from simulation.plants.base import PlantModel

PLANT = "hybrid_xy"
BASE_RATE = 10_000.0  # Hz: the fine loops' rate, the multi-rate loop's base rate
FOTONIC_RESOLUTION = 6e-6  # m: the coarse sensor's resolution (Section 6.1; 2.8-9.3 um over the travel)
AXES = (("x", 0, 4), ("y", 2, 5))  # axis, its first coil input and its piezo input


def fine_pi() -> PiParams:
    """The fine loop's default: integral action under a 150 Hz low-pass (the open-loop (5.4) actuator at
    10 kHz rings unstably under (5.6)'s K_p = 0.3; docs/models.md, "Dual-stage control")."""
    return PiParams(kp=0.0, ki=150.0, filters=[FilterStage(kind="low_pass", frequency=150.0)])


class DualStageParams(Params):
    """What both dual-stage controllers share: the fine loop, the coarse rate and the retry."""

    fine: PiParams = quantity(fine_pi(), "", "Fine loop on the target, per axis, at 10 kHz: PI (5.6)")
    coarse_rate: float = quantity(
        1000.0, "Hz", "Coarse loop rate: 10 kHz divided by a whole number, 500 Hz to 10 kHz", ge=500.0, le=1e4
    )
    retry_band: float = quantity(
        8e-6, "m", "A coarse stage resting farther than this from its set point gets a retry pulse", gt=0.0
    )
    retry_pulse: float = quantity(
        2.0, "V", "Retry pulse added to K e (towards the set point)", ge=0.0, le=10.0
    )
    retry_on: float = quantity(2e-3, "s", "Length of a retry pulse", gt=0.0, le=0.1)
    retry_wait: float = quantity(5e-3, "s", "Rest of the coarse reading before a retry", gt=0.0, le=1.0)

    @field_validator("coarse_rate")
    @classmethod
    def _whole_divisor(cls, rate: float) -> float:
        every = BASE_RATE / rate
        if abs(every - round(every)) > 1e-9 * every:
            raise ValueError(f"must divide {BASE_RATE:g} Hz by a whole number")
        return rate

    @property
    def every(self) -> int:
        """Base samples per coarse sample."""
        return round(BASE_RATE / self.coarse_rate)


class MrzvbPiParams(DualStageParams):
    """Coarse MRZVB (4.50)-(4.53) on the Fotonic sensor per axis, the fine PI on the target's residual."""

    coarse: MrzvbParams = quantity(MrzvbParams(), "", "Coarse MRZVB per axis, the parameters (7.3)")


class SplitParams(DualStageParams):
    """The decoupled split: the coarse ZVB loop reads the target minus the fine stage's share."""

    coarse: ZvbParams = quantity(ZvbParams(), "", "Coarse ZVB per axis (4.27)/(4.28), Table 4.2")


@dataclass(frozen=True)
class DualStageDesign:
    """A dual-stage controller ready to run: its multi-rate channels (x coarse, x fine, y coarse, y fine),
    each channel's set point the target's on the axis it reads, and the plant inputs at rest (coils at
    Bal, V; piezo drives 0, m), which hold a stage whose channels are left out."""

    name: str
    params: DualStageParams
    channels: tuple[Channel, ...]
    rest_inputs: tuple[float, ...]


def _retry(params: DualStageParams, base: ControllerDesign) -> ControllerDesign:
    """``base`` (a BALANCE design) with the retry pulses of ``params`` at the coarse rate."""
    rate = params.coarse_rate
    bal, k, k_mo, k_mp = (float(v) for v in base.cp[: kernel.BALANCE_SIZE])
    on, wait = max(1, round(params.retry_on * rate)), max(1, round(params.retry_wait * rate))
    cp = kernel.retry_vector(bal, k, k_mo, k_mp, params.retry_band, params.retry_pulse, on, wait)
    return ControllerDesign(base.name, kernel.CTRL_RETRY, cp, base.params, base.shaper, base.reference)


def _hybrid(plant: PlantModel) -> hx.HybridXYParams:
    assert isinstance(plant.params, hx.HybridXYParams)
    return plant.params


def _build(
    name: str,
    params: MrzvbPiParams | SplitParams,
    plant: PlantModel,
    coarse_law: Callable[[Any, PlantModel], ControllerDesign],
    split: bool,
) -> DualStageDesign:
    """Per axis the coarse ``coarse_law`` with retry at ``coarse_rate`` (on ``coarse_<axis>``, or with
    ``split`` on ``position_<axis>`` minus the fine drive times its DC gain) and the fine PI on
    ``position_<axis>`` at the base rate, read at the fine sensor's resolution."""
    hybrid = _hybrid(plant)
    fine_resolution = hybrid.fine_sensor.resolution
    fine = build_pi(params.fine, plant)
    channels = []
    for axis, coils, drive in AXES:
        solenoid = build_plant("dual_solenoid", getattr(hybrid, f"coarse_{axis}"))
        coarse = _retry(params, coarse_law(params.coarse, solenoid))
        if split:
            gain, other = pz.dc_gain(getattr(hybrid, f"fine_{axis}")), 9 - drive  # the other axis's drive
            share = ((drive, gain), (other, hybrid.cross_coupling * gain))
            reading = Channel(coarse, f"position_{axis}", coils, params.every, fine_resolution, feed=share)
        else:
            reading = Channel(coarse, f"coarse_{axis}", coils, params.every, FOTONIC_RESOLUTION)
        channels += [reading, Channel(fine, f"position_{axis}", drive, 1, fine_resolution)]
    bal = params.coarse.bal
    return DualStageDesign(name, params, tuple(channels), (bal, bal, bal, bal, 0.0, 0.0))


def build_mrzvb_pi(params: MrzvbPiParams, plant: PlantModel) -> DualStageDesign:
    """Coarse MRZVB on the Fotonic sensor, fine PI on the target."""
    return _build("mrzvb_pi", params, plant, build_mrzvb, split=False)


def build_split(params: SplitParams, plant: PlantModel) -> DualStageDesign:
    """Coarse ZVB on the target minus the fine's share, fine PI on the target."""
    return _build("split", params, plant, build_zvb, split=True)


SPECS = [
    ControllerSpec(
        "mrzvb_pi",
        PLANT,
        "Dual-stage: coarse MRZVB, fine PI on the residual",
        "(4.50)-(4.53), (5.6)",
        MrzvbPiParams,
        build_mrzvb_pi,
    ),
    ControllerSpec(
        "split",
        PLANT,
        "Dual-stage split: the coarse follows the fine's low-frequency share",
        "(4.27)/(4.28), (5.6)",
        SplitParams,
        build_split,
    ),
]
