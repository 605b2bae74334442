"""Interlocks: the gate between every controller and every output, real or simulated.

Once per sample :meth:`Interlocks.gate` takes the input volts, the measured position and the
controller's requested output volts, and returns the volts to write. It

- clamps each output to its ``[low, high]`` and limits its change per sample to ``slew / rate``;
- trips on a non-finite or out-of-range input, a position outside the travel, an input that stays
  unchanged while the outputs move (stuck sensor), a non-finite request, both coils of a push-pull
  pair driven above ``exclusive_above`` at once, a coil's duty (a first-order thermal model of the
  power fraction) above its limit, and a sample served later than ``loop_margin``;
- accepts trips from outside (:meth:`Interlocks.trip_now`): e-stop, the loop watchdog thread, the
  target-link watchdogs, driver errors.

A trip writes the safe outputs in the very sample it is detected (going safe skips the slew limit),
latches, records why (:class:`Trip`) and holds until :meth:`Interlocks.arm`; an arm is refused while
an observable cause persists. Cold start is disarmed with the safe outputs. A stuck sensor cannot be
observed while the outputs rest, so that cause does not block a re-arm; the detector trips again if
the sensor still does not follow the outputs. A failed read blocks a re-arm until a read succeeds.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
import numpy.typing as npt

from hardware.io import FloatArray


class Cause(IntEnum):
    """Why a rig tripped; the values are the target link's cause codes (docs/target-link.md)."""

    NONE = 0
    ESTOP = 1
    SENSOR_NONFINITE = 2
    SENSOR_RANGE = 3
    SENSOR_STUCK = 4
    TRAVEL = 5
    OUTPUT_NONFINITE = 6
    EXCLUSIVE = 7
    DUTY = 8
    LOOP_LATE = 9
    LOOP_STALL = 10
    LINK_TIMEOUT = 11
    LINK_CLOSED = 12
    HOST_SILENT = 13
    IO_ERROR = 14


@dataclass(frozen=True)
class Trip:
    """A latched trip: the cause, a sentence, the sample it happened at, the channel and the value."""

    cause: Cause
    detail: str
    sample: int
    channel: str | None = None
    value: float = math.nan

    def as_dict(self) -> dict[str, object]:
        """JSON-ready form (``value`` is None when not finite)."""
        return {
            "cause": self.cause.name.lower(),
            "detail": self.detail,
            "sample": self.sample,
            "channel": self.channel,
            "value": self.value if math.isfinite(self.value) else None,
        }


class ArmRefusedError(RuntimeError):
    """An arm refused because a cause of a trip persists; ``cause`` says which."""

    def __init__(self, cause: Cause, detail: str) -> None:
        super().__init__(f"{cause.name.lower()}: {detail}")
        self.cause = cause
        self.detail = detail


@dataclass(frozen=True)
class OutputLimit:
    """Limits of one output at the connector.

    Parameters
    ----------
    low, high : float
        Clamp in volts, e.g. 0 to 10 for a coil.
    slew : float
        Largest rate of change in V/s (``math.inf``: none).
    safe : float
        Voltage of a disarmed or tripped rig, in volts, within the clamp.
    duty_rated : float or None
        Voltage at which the coil dissipates its rated power; None disables the duty limit.
    duty_tau : float
        Thermal time constant of the duty model in s.
    duty_limit : float
        Trip when the filtered power fraction ``(u / duty_rated)**2`` exceeds this, 0 to 1.
    """

    low: float
    high: float
    slew: float = math.inf
    safe: float = 0.0
    duty_rated: float | None = None
    duty_tau: float = 1.0
    duty_limit: float = 1.0

    def __post_init__(self) -> None:
        if not self.low <= self.safe <= self.high:
            raise ValueError(f"safe: {self.safe} V lies outside the clamp [{self.low}, {self.high}] V")
        if not self.slew > 0:
            raise ValueError("slew: must be > 0 V/s")


@dataclass(frozen=True)
class InputLimit:
    """Valid range of one input at the connector: readings outside ``[low, high]`` V trip; readings
    within ``stuck_tolerance`` V of each other count as unchanged for the stuck-sensor check."""

    low: float = -10.0
    high: float = 10.0
    stuck_tolerance: float = 0.0


@dataclass(frozen=True)
class InterlockConfig:
    """Everything the interlocks check, at ``sample_rate`` Hz.

    ``travel`` (m) bounds the position input (index ``position_input``); ``exclusive`` lists pairs of
    output indices (push-pull coils) that may not both exceed ``exclusive_above`` V at once.
    ``stuck_samples`` (0: off) is how long an input may stay unchanged while the outputs move by at
    least ``stuck_motion`` V in total (summed |change|; a push-pull pair by its difference) during the
    older half of that window.
    ``loop_margin`` (s) is the lateness a sample may have. ``rearm_duty`` is the fraction of a duty
    limit below which a hot coil may be re-armed.
    """

    sample_rate: float
    outputs: tuple[OutputLimit, ...]
    inputs: tuple[InputLimit, ...]
    output_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    position_input: int = 0
    travel: tuple[float, float] | None = None
    exclusive: tuple[tuple[int, int], ...] = ()
    exclusive_above: float = math.inf
    stuck_samples: int = 0
    stuck_motion: float = 1.0
    loop_margin: float = math.inf
    rearm_duty: float = 0.8

    def __post_init__(self) -> None:
        if not self.sample_rate > 0:
            raise ValueError("sample_rate: must be > 0 Hz")
        if self.output_names and len(self.output_names) != len(self.outputs):
            raise ValueError("output_names: one per output")
        if self.input_names and len(self.input_names) != len(self.inputs):
            raise ValueError("input_names: one per input")
        for a, b in self.exclusive:
            if not (0 <= a < len(self.outputs) and 0 <= b < len(self.outputs) and a != b):
                raise ValueError(f"exclusive: ({a}, {b}) is not a pair of distinct outputs")

    def output_name(self, i: int) -> str:
        """Name of output ``i`` (``"out<i>"`` without names)."""
        return self.output_names[i] if self.output_names else f"out{i}"

    def input_name(self, i: int) -> str:
        """Name of input ``i`` (``"in<i>"`` without names)."""
        return self.input_names[i] if self.input_names else f"in{i}"

    @property
    def safe(self) -> FloatArray:
        """Safe output voltages, V."""
        return np.array([o.safe for o in self.outputs], dtype=np.float64)


Condition = Callable[[], str | None]
"""An outside condition that blocks arming: returns why, or None when it does not hold."""


@dataclass
class _Stuck:
    """Per input: how long its reading stayed within tolerance, and the output motion history."""

    ref: float = math.nan
    unchanged: int = 0


class Interlocks:
    """The per-sample gate and the trip latch; thread-safe (see the module docstring)."""

    def __init__(self, config: InterlockConfig, on_trip: Callable[[Trip], None] | None = None) -> None:
        self.config = config
        self.on_trip = on_trip
        self._lock = threading.RLock()
        n_out = len(config.outputs)
        self._low = [o.low for o in config.outputs]
        self._high = [o.high for o in config.outputs]
        self._step = [o.slew / config.sample_rate for o in config.outputs]
        self._safe = [o.safe for o in config.outputs]
        self._duty = [
            (i, math.exp(-1.0 / (o.duty_tau * config.sample_rate)), 1.0 / o.duty_rated**2, o.duty_limit)
            for i, o in enumerate(config.outputs)
            if o.duty_rated
        ]
        self.heat = [0.0] * n_out
        self._last = list(self._safe)
        self._stuck = [_Stuck() for _ in config.inputs]
        n = max(2, config.stuck_samples)
        self._motion: collections.deque[float] = collections.deque([0.0] * n, maxlen=n)
        self._half = n // 2
        self._old_motion = 0.0
        self._motion_count = 0
        paired = {i for pair in config.exclusive for i in pair}
        self._single = [i for i in range(n_out) if i not in paired]
        self._conditions: list[tuple[Cause, Condition]] = []
        self.armed = False
        self.trip: Trip | None = None
        self.history: collections.deque[Trip] = collections.deque(maxlen=100)
        self.sample = -1
        self.input_fault: Trip | None = None
        self.last_lateness = 0.0
        self.limited = 0  # samples in which a clamp or slew limit changed a request

    # ---- state ----------------------------------------------------------------------------------

    @property
    def tripped(self) -> bool:
        """True while a trip is latched."""
        return self.trip is not None

    @property
    def outputs(self) -> FloatArray:
        """The volts returned by the last gate (the safe values before the first)."""
        return np.array(self._last, dtype=np.float64)

    def add_condition(self, cause: Cause, condition: Condition) -> None:
        """Block arming while ``condition()`` returns a reason (e.g. the link is down)."""
        with self._lock:
            self._conditions.append((cause, condition))

    def persisting(self) -> tuple[Cause, str] | None:
        """The first cause that would refuse an arm now, with why; None when arming is allowed."""
        cfg = self.config
        with self._lock:
            if self.sample < 0:
                return Cause.IO_ERROR, "no sample has been read yet"
            if self.input_fault is not None:
                return self.input_fault.cause, self.input_fault.detail
            if self.last_lateness > cfg.loop_margin:
                return Cause.LOOP_LATE, f"the last sample was {self.last_lateness * 1e3:.3g} ms late"
            for i, _, _, limit in self._duty:
                if self.heat[i] > cfg.rearm_duty * limit:
                    share = self.heat[i] / limit
                    return Cause.DUTY, f"{cfg.output_name(i)} at {share:.0%} of its duty limit: let it cool"
            for cause, condition in self._conditions:
                reason = condition()
                if reason is not None:
                    return cause, reason
        return None

    def arm(self) -> None:
        """Clear a latched trip and arm; raises :class:`ArmRefusedError` while a cause persists."""
        with self._lock:
            blocking = self.persisting()
            if blocking is not None:
                raise ArmRefusedError(*blocking)
            self.trip = None
            self.armed = True
            for s in self._stuck:
                s.unchanged = 0

    def disarm(self) -> None:
        """Safe outputs from the next gate on (no trip is latched)."""
        with self._lock:
            self.armed = False

    def trip_now(
        self, cause: Cause, detail: str, channel: str | None = None, value: float = math.nan
    ) -> Trip:
        """Latch a trip from outside the gate (e-stop, watchdogs, driver errors); the next gate, or
        the caller, writes the safe outputs."""
        with self._lock:
            return self._latch(Trip(cause, detail, self.sample + 1, channel, value))

    def read_failed(self, detail: str) -> Trip:
        """A read of the inputs failed: latch an ``IO_ERROR`` trip that refuses an arm until a read
        succeeds (the next gate)."""
        with self._lock:
            self.input_fault = self._latch(Trip(Cause.IO_ERROR, detail, self.sample + 1))
            return self.input_fault

    def _latch(self, trip: Trip) -> Trip:
        self.armed = False
        self.history.append(trip)
        if self.trip is None:
            self.trip = trip
            if self.on_trip is not None:
                self.on_trip(trip)
        return trip

    # ---- the gate -------------------------------------------------------------------------------

    def _check_inputs(self, sample: int, volts: FloatArray, position: float) -> Trip | None:
        cfg = self.config
        fault: Trip | None = None
        for i, limit in enumerate(cfg.inputs):
            v = float(volts[i])
            if not math.isfinite(v):
                fault = fault or Trip(
                    Cause.SENSOR_NONFINITE, f"{cfg.input_name(i)} read {v}", sample, cfg.input_name(i), v
                )
            elif not limit.low <= v <= limit.high:
                fault = fault or Trip(
                    Cause.SENSOR_RANGE,
                    f"{cfg.input_name(i)} read {v:.6g} V outside [{limit.low}, {limit.high}] V",
                    sample,
                    cfg.input_name(i),
                    v,
                )
        if fault is not None:
            return fault
        name = cfg.input_name(cfg.position_input)
        if not math.isfinite(position):
            return Trip(Cause.SENSOR_RANGE, f"{name} cannot be calibrated to a position", sample, name)
        if cfg.travel is not None and not cfg.travel[0] <= position <= cfg.travel[1]:
            return Trip(
                Cause.TRAVEL,
                f"position {position:.6g} m outside the travel [{cfg.travel[0]}, {cfg.travel[1]}] m",
                sample,
                name,
                position,
            )
        return None

    def _check_stuck(self, sample: int, volts: FloatArray) -> Trip | None:
        cfg = self.config
        if cfg.stuck_samples <= 0:
            return None
        found: Trip | None = None
        for i, s in enumerate(self._stuck):
            v = float(volts[i])
            if math.isfinite(s.ref) and abs(v - s.ref) <= cfg.inputs[i].stuck_tolerance:
                s.unchanged += 1
            else:
                s.ref, s.unchanged = v, 1
            if found is None and s.unchanged >= cfg.stuck_samples and self._old_motion >= cfg.stuck_motion:
                name = cfg.input_name(i)
                found = Trip(
                    Cause.SENSOR_STUCK,
                    f"{name} stayed at {v:.6g} V for {s.unchanged} samples while the outputs moved "
                    f"{self._old_motion:.3g} V",
                    sample,
                    name,
                    v,
                )
        return found

    def _record_motion(self, out: list[float]) -> None:
        """Push this sample's output motion (V: the summed |change| of the single outputs and of each
        push-pull pair's difference, since a common-mode change moves nothing); keep the sum over the
        older half of the window."""
        m = self._motion
        self._old_motion += m[-self._half] - m[0]
        change = [a - b for a, b in zip(out, self._last, strict=True)]
        motion = sum(abs(change[i]) for i in self._single) + sum(
            abs(change[a] - change[b]) for a, b in self.config.exclusive
        )
        m.append(motion)
        self._motion_count += 1
        if self._motion_count >= len(m):  # recompute now and then: no drift from the running sum
            self._motion_count = 0
            self._old_motion = sum(list(m)[: len(m) - self._half])

    def _candidate(self, sample: int, request: FloatArray) -> tuple[list[float], Trip | None]:
        cfg = self.config
        out: list[float] = []
        limited = False
        for i in range(len(self._low)):
            r = float(request[i])
            if not math.isfinite(r):
                name = cfg.output_name(i)
                return out, Trip(Cause.OUTPUT_NONFINITE, f"{name} request {r}", sample, name, r)
            v = min(max(r, self._low[i]), self._high[i])
            prev = self._last[i]
            v = min(max(v, prev - self._step[i]), prev + self._step[i])
            limited = limited or v != r
            out.append(v)
        if limited:
            self.limited += 1
        for a, b in cfg.exclusive:
            if out[a] > cfg.exclusive_above and out[b] > cfg.exclusive_above:
                name = f"{cfg.output_name(a)}+{cfg.output_name(b)}"
                return out, Trip(
                    Cause.EXCLUSIVE,
                    f"{cfg.output_name(a)} = {out[a]:.4g} V and {cfg.output_name(b)} = {out[b]:.4g} V "
                    f"both above {cfg.exclusive_above} V",
                    sample,
                    name,
                    max(out[a], out[b]),
                )
        for i, decay, inv, limit in self._duty:
            heat = decay * self.heat[i] + (1.0 - decay) * out[i] * out[i] * inv
            if heat > limit:
                name = cfg.output_name(i)
                return out, Trip(
                    Cause.DUTY, f"{name} duty {heat:.3f} above its limit {limit}", sample, name, heat
                )
        return out, None

    def gate(
        self,
        sample: int,
        volts: npt.ArrayLike,
        position: float,
        request: npt.ArrayLike | None,
        lateness: float = 0.0,
    ) -> FloatArray:
        """The volts to write in ``sample``.

        Parameters
        ----------
        sample : int
            Sample index.
        volts : array_like
            Input voltages of this sample, V.
        position : float
            The calibrated position input, m (NaN when it cannot be calibrated).
        request : array_like or None
            The controller's output voltages, V; None while no controller runs.
        lateness : float
            How late this sample was served, s.
        """
        cfg = self.config
        v_in = np.asarray(volts, dtype=np.float64)
        with self._lock:
            self.sample = sample
            self.last_lateness = lateness
            fault = self._check_inputs(sample, v_in, position)
            self.input_fault = fault
            trip = fault if fault is not None else self._check_stuck(sample, v_in)
            if trip is None and lateness > cfg.loop_margin:
                trip = Trip(
                    Cause.LOOP_LATE,
                    f"sample served {lateness * 1e3:.3g} ms late (margin {cfg.loop_margin * 1e3:.3g} ms)",
                    sample,
                    None,
                    lateness,
                )
            out = self._safe
            if self.armed:
                if trip is None and request is not None:
                    candidate, trip = self._candidate(sample, np.asarray(request, dtype=np.float64))
                    if trip is None:
                        out = candidate
                if trip is not None:
                    self._latch(trip)
            for i, decay, inv, _ in self._duty:
                self.heat[i] = decay * self.heat[i] + (1.0 - decay) * out[i] * out[i] * inv
            self._record_motion(out)
            self._last = list(out)
            return np.array(out, dtype=np.float64)


@dataclass
class Watchdog:
    """Calls ``on_expire`` (once per stall) from its own thread when :meth:`feed` was not called
    for ``timeout`` s: a blocked loop thread."""

    timeout: float
    on_expire: Callable[[float], None]
    now: Callable[[], float] = time.monotonic
    _last: float = field(default=math.nan, init=False)
    _fired: bool = field(default=False, init=False)
    _stop: threading.Event = field(default_factory=threading.Event, init=False)
    _thread: threading.Thread | None = field(default=None, init=False)

    def start(self) -> None:
        """Start watching (the first feed is due within ``timeout``)."""
        self._last = self.now()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="stagelab-watchdog", daemon=True)
        self._thread.start()

    def feed(self) -> None:
        """The loop is alive."""
        self._last = self.now()
        self._fired = False

    @property
    def expired(self) -> bool:
        """True while watching and the loop has not fed the watchdog for ``timeout``."""
        running = self._thread is not None and self._thread.is_alive()
        return running and self.now() - self._last > self.timeout

    def stop(self) -> None:
        """Stop watching."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def _run(self) -> None:
        poll = min(self.timeout / 4.0, 0.05)
        while not self._stop.wait(poll):
            silent = self.now() - self._last
            if silent > self.timeout and not self._fired:
                self._fired = True
                self.on_expire(silent)
