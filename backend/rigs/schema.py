"""The typed shapes of what a live rig answers: its status, its trip, the records of accepted commands and
its captures. :meth:`backend.rigs.rig.Rig.status` (with what a subclass or the service's
:class:`backend.rigs.process.RigProcess` lays over it), :meth:`backend.rigs.rig.Rig._accepted` and
:meth:`backend.rigs.rig.Capture.summary` build these dicts; the routes declare these models, so
``/openapi.json`` and the panel's generated TypeScript say exactly what is sent. SI units throughout.

The models forbid keys they do not name (a key added to a status without its field here fails the API
tests), and a field that only some rigs send is optional: the routes leave out what a rig did not send
(``response_model_exclude_unset``), so the JSON is the rig's own."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from backend.rigs.triggers import TriggerConfig
from simulation.metrics import Metrics

TripCause = Literal[
    # the rigs' own
    "estop",
    "sensor_nan",
    "sensor_stuck",
    "diverging_state",
    "converter_timeout",
    "io_error",
    # the service's (backend.rigs.process)
    "loop_stalled",
    "process_exit",
    # the interlocks' and the target link's (hardware.interlocks.Cause, lower case)
    "sensor_nonfinite",
    "sensor_range",
    "travel",
    "output_nonfinite",
    "exclusive",
    "duty",
    "loop_late",
    "loop_stall",
    "link_timeout",
    "link_closed",
    "host_silent",
]
"""Why a rig tripped: every cause a rig, the service, the interlocks or the target link latch."""


class Strict(BaseModel):
    """A rig's answer: no key beyond the fields."""

    model_config = ConfigDict(extra="forbid")


class TriggerState(TriggerConfig):
    """A rig's channel trigger (:meth:`backend.rigs.triggers.Trigger.status`)."""

    state: Literal["waiting", "done"] = Field(description="done: a single trigger that fired")
    fired: int = Field(description="Windows captured since it was set")
    last_trigger: int | None = Field(description="Sample index of the last trigger (null: none yet)")
    since: int = Field(description="Sample index from which it runs")


class TriggeredBy(TriggerConfig):
    """The channel trigger that fired a capture."""

    cause: Literal["level", "timeout"] = Field(description="A crossing of the level, or auto's timeout")
    number: int = Field(description="Its firing: 1 for the first since it was set")


class Trip(Strict):
    """A latched trip (the first one's description is kept until an arm clears it)."""

    reason: str = Field(description="What happened, for a person")
    cause: TripCause
    sample: int = Field(description="Rig sample index of the trip")
    time: float = Field(description="Rig time of that sample, s")
    channel: str | None = Field(None, description="The channel an interlock or the target tripped on")
    value: float | None = Field(None, description="The value that tripped it (null: not finite)")


class HardwareTrip(Strict):
    """A trip latched by a station's interlocks or the target (:meth:`hardware.interlocks.Trip.as_dict`)."""

    cause: TripCause
    detail: str
    sample: int
    channel: str | None
    value: float | None = Field(description="null: not finite")


class ControllerRef(Strict):
    """A controller and its complete parameters (SI units)."""

    name: str
    params: dict[str, Any] = Field(description="Parameters of the controller's model in the catalog")


class Stability(Strict):
    """Whether the design's loop is stable on the rig's plant, in continuous time and sampled."""

    continuous_stable: bool
    sampled_stable: bool
    max_pole_magnitude: float = Field(description="Largest |z| of the sampled loop (stable: < 1)")
    sample_rate: float = Field(description="Hz")


class HistoryCounts(Strict):
    """How many controller changes can be undone and redone."""

    undo: int
    redo: int


class LoopStats(Strict):
    """Loop timing since the start or the last reset (:class:`backend.rigs.rig.LoopStats`)."""

    blocks: int
    overruns: int
    lateness_p99: float = Field(description="s, of the last 2000 blocks")
    lateness_max: float = Field(description="s")
    compute_p99: float = Field(description="s, of the last 2000 blocks")
    cpu_share: float = Field(description="The loop thread's share of one core")


class Watchdog(Strict):
    """A station's output watchdog."""

    timeout: float = Field(description="s")
    running: bool
    expired: bool


class LoopStatus(LoopStats):
    """The loop's timing, whether it runs at real-time priority, and its process."""

    realtime: bool
    process: int = Field(description="The loop process's id")
    watchdog: Watchdog | None = Field(None, description="A station rig's watchdog (null: none)")


class Pacing(Strict):
    """The pacing schedule: block k after the anchor is computed at ``anchor_time + k * block_period``."""

    anchor_time: float = Field(description="UNIX time, s")
    anchor_sample: int
    block_period: float = Field(description="Wall s")


class NotYet(Strict):
    """An empty object: not known yet (the loop has not started)."""


class StuckCheck(Strict):
    """A simulated rig's stuck-sensor check."""

    window: float = Field(description="s (0: off)")
    motion: float = Field(description="Output motion that counts as driven, plant input units")
    quiet: float | None = Field(description="s a noisy reading may repeat (null: the noise does not tell)")


class ArmRefusal(Strict):
    """What refuses an arm now."""

    cause: TripCause
    detail: str


class Interlocks(Strict):
    """A station rig's interlocks."""

    armed: bool
    tripped: bool
    trip: HardwareTrip | None
    arm_refused_by: ArmRefusal | None
    limited_samples: int = Field(description="Samples in which a clamp or slew limit changed a request")
    heat: list[float] = Field(description="Duty accumulators of the outputs")


class IoStatus(Strict):
    """A hardware rig's I/O (the target's with its address and decimation)."""

    kind: str
    file: str = Field(description="The rig file")
    rate: float = Field(description="Hz of the rig file")
    address: str | None = None
    decimation: int | None = None


class LinkStatus(Strict):
    """A target rig's link: alive, the host's latched trip, the counters and round trips (s)."""

    alive: bool
    trip: HardwareTrip | None
    rx_frames: float | None
    tx_frames: float | None
    telemetry_frames: float | None
    records: float | None
    events: float | None
    crc_errors: float | None
    malformed: float | None
    seq_gaps: float | None
    stale: float | None
    acks_missing: float | None
    round_trip_p50: float | None = Field(description="s (null before any)")
    round_trip_p99: float | None = Field(description="s (null before any)")


class ProcessStatus(Strict):
    """The service's view of a rig's loop process."""

    pid: int | None
    running: bool
    answering: bool
    last_block_age: float = Field(description="s since its last block")
    watchdog_timeout: float | None = Field(description="s of silence that latch loop_stalled")
    restarts: int


class RigStatus(Strict):
    """Everything a front panel shows at a glance (:meth:`backend.rigs.rig.Rig.status`)."""

    id: str
    title: str
    plant: str
    simulated: bool
    sample_rate: float = Field(description="Hz")
    block_samples: int
    time_scale: float = Field(description="Wall seconds per simulated second")
    ready: bool = Field(description="The loop runs paced and answers")
    armed: bool
    tripped: bool
    trip: Trip | None
    controller: ControllerRef
    stability: Stability | None = Field(description="null: a design without a linear model")
    previous_params: dict[str, Any] | None = Field(description="What an undo returns to (null: nothing)")
    param_history: HistoryCounts
    setpoint: float = Field(description="m")
    position: float | None = Field(description="Measured, m (null: not finite)")
    samples: int
    time: float = Field(description="Rig time, s")
    outputs: list[float | None] = Field(description="The plant's inputs now, their units (null: not finite)")
    inputs: list[str]
    input_units: list[str]
    channels: list[str]
    travel: tuple[float, float] = Field(description="m")
    display_unit: Literal["m", "mm", "um", "nm"]
    faults: list[str] = Field(description="Faults injected now (a simulated rig's)")
    plant_params: dict[str, Any] = Field(
        description="The plant's parameters (a simulated rig's: the plant it simulates), SI"
    )
    model_params: dict[str, Any] = Field(
        description="The design model's parameters, SI: the plant model the controllers are designed from"
    )
    noise_std: float | None = Field(description="Sensor noise, m rms (null: not a simulated rig)")
    loop: LoopStatus
    pacing: Pacing | NotYet
    controllers: list[str] = Field(description="The catalog's controllers of the rig's plant")
    stuck_check: StuckCheck | None = Field(None, description="A simulated rig's")
    interlocks: Interlocks | None = Field(None, description="A station rig's")
    io: IoStatus | None = Field(None, description="A hardware rig's")
    link: LinkStatus | None = Field(None, description="A target rig's")
    process: ProcessStatus | None = Field(None, description="Of a rig in a loop process of its own")
    trigger: TriggerState | None = Field(description="The channel trigger (null: off)")


# ---- the records of accepted commands -------------------------------------------------------------


class CommandRecord(Strict):
    """An accepted command, as audited: who, the value before and after, and the sample at which it took
    effect (:meth:`backend.rigs.rig.Rig._accepted`)."""

    command: str
    who: str
    old: Any = Field(description="The value before the command")
    new: Any = Field(description="The value after it")
    sample: int = Field(description="Rig sample index at which it took effect")
    time: float = Field(description="Rig time of that sample, s")


class SetpointRecord(CommandRecord):
    """A set point moved (m)."""

    command: Literal["setpoint"]
    old: float
    new: float


class TriggerRecord(CommandRecord):
    """A capture triggered."""

    command: Literal["trigger"]
    old: None
    new: None


class TriggerConfigRecord(CommandRecord):
    """The channel trigger set (or turned off: null)."""

    command: Literal["trigger_config"]
    old: TriggerConfig | None
    new: TriggerConfig | None


class ControllerRecord(CommandRecord):
    """A controller switched, retuned, undone or redone."""

    command: Literal["controller", "parameters", "undo", "redo"]
    old: ControllerRef
    new: ControllerRef
    forced: bool = Field(description="A refusal (unstable at the rig's rate) overridden by force")
    history: HistoryCounts


class DesignState(ControllerRef):
    """A controller and the design model it was designed from."""

    model: dict[str, Any] = Field(description="The design model's plant parameters, SI")


class DesignModelRecord(CommandRecord):
    """A new design model, and the active controller redesigned from it."""

    command: Literal["design_model"]
    old: DesignState
    new: DesignState
    forced: bool = Field(description="A refusal (unstable at the rig's rate) overridden by force")
    history: HistoryCounts


class ArmedBefore(Strict):
    """A rig's state before an arm."""

    armed: bool
    trip: Trip | None
    setpoint: float = Field(description="m")


class ArmedAfter(Strict):
    """A rig's state after an arm: the set point is the measured position."""

    armed: Literal[True]
    setpoint: float = Field(description="m")


class ArmRecord(CommandRecord):
    """An arm."""

    command: Literal["arm"]
    old: ArmedBefore
    new: ArmedAfter
    forced: bool


class SafeRecord(CommandRecord):
    """A disarm or an e-stop: whether the rig was armed, and now not."""

    command: Literal["disarm", "estop"]
    old: bool
    new: Literal[False]


class Fault(Strict):
    """An injected fault."""

    kind: str
    duration: float = Field(description="s")


class FaultRecord(CommandRecord):
    """A fault injected."""

    command: Literal["fault"]
    old: None
    new: Fault


class DisturbanceRecord(CommandRecord):
    """A simulated plant's parameters and sensor noise (``noise_std``, m rms) before and after."""

    command: Literal["disturbance"]
    old: dict[str, Any]
    new: dict[str, Any]


class TimeScaleRecord(CommandRecord):
    """A time scale changed."""

    command: Literal["time_scale"]
    old: float
    new: float


class StatsRecord(CommandRecord):
    """The loop statistics started afresh."""

    command: Literal["reset_stats"]
    old: LoopStats
    new: LoopStats


# ---- captures ----------------------------------------------------------------------------------


class EnvelopeCheck(Strict):
    """Did ``model_position - position`` leave the predicted envelope? (:class:`simulation.envelope.
    EnvelopeCheck`)"""

    exceeded: bool
    excess: float = Field(description="m, the largest |e| - e_max")
    first_exceeded: float | None = Field(description="s after the trigger (null: never)")
    bound_max: float = Field(description="m")
    error_max: float = Field(description="m")
    tolerance: float = Field(description="m: 1e-4 of the step plus 6 rms of the sensor noise")
    noise: float = Field(description="m rms: the sensor noise measured on the pre-trigger readings")


class CaptureSummary(Strict):
    """A capture without its samples (:meth:`backend.rigs.rig.Capture.summary`)."""

    id: int
    rig: str
    trigger: int = Field(description="Sample index of the step")
    start: int = Field(description="Sample index of the first sample")
    t_trigger: float = Field(description="Rig time of the step, s")
    pre_trigger: float = Field(description="s before the step")
    samples: int
    setpoint: float = Field(description="m")
    initial: float = Field(description="m")
    metrics: Metrics
    controller: ControllerRef
    envelope: EnvelopeCheck | None = Field(description="null: no envelope (no reference model, no step)")
    source: Literal["step", "trigger"] = Field(
        description="A set point or manual trigger, or a channel trigger"
    )
    trigger_config: TriggeredBy | None = Field(description="The channel trigger's (null: a step's)")


class CaptureFull(CaptureSummary):
    """A capture with its full-rate samples (channels x samples lists, SI units)."""

    channels: list[str]
    data: dict[str, list[float]]
    error_bound: list[float] | None = Field(description="The predicted envelope per sample, m")
    error_bound_unit: Literal["m"]
