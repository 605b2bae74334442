"""A live rig: a positioning loop in its own thread, paced to the wall clock in blocks.

Commands are validated in the caller's thread (controllers are built there), queued, and applied by
the loop thread at the next block boundary, which is a sample boundary; each returns the sample index
at which it took effect. Every block is published to the subscribers (the stream hub, the recorder) as
a :class:`BlockData`; events (commands, trips, captures) travel with the block they happened in.
"""

from __future__ import annotations

import collections
import dataclasses
import itertools
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from backend.rigs.config import RigConfig
from backend.rigs.pacing import Pacer, tighten_timer_slack
from backend.rigs.ring import SampleRing
from simulation.analysis import closed_loop, stability
from simulation.controllers import CONTROLLERS, ControllerDesign
from simulation.loop import Loop, Measurement
from simulation.metrics import step_metrics
from simulation.plants import PLANTS, build_plant
from simulation.plants.base import PlantModel
from simulation.scenario import ControllerChoice, ScenarioError, resolve

FloatArray = NDArray[np.float64]
CHANNELS = ("position", "command", "model_position", "error")
FAULTS = ("sensor_nan", "sensor_stuck", "converter_timeout")
COMMAND_TIMEOUT = 5.0


class CommandError(ValueError):
    """A command the rig refuses; ``field`` names the offending input."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.detail = message


@dataclass(frozen=True)
class BlockData:
    """One published block: samples x channels (``channels`` names them), events, and the rig's flags."""

    rig: str
    first: int
    sample_rate: float
    data: FloatArray
    channels: tuple[str, ...]
    events: list[dict[str, Any]]
    armed: bool
    tripped: bool


@dataclass
class Capture:
    """A triggered full-rate window around a step, with its metrics."""

    id: int
    rig: str
    trigger: int
    start: int
    sample_rate: float
    channels: tuple[str, ...]
    data: FloatArray
    setpoint: float
    initial: float
    metrics: dict[str, float | None]
    controller: dict[str, Any]

    def summary(self) -> dict[str, Any]:
        """JSON-ready description without the samples."""
        return {
            "id": self.id,
            "rig": self.rig,
            "trigger": self.trigger,
            "start": self.start,
            "t_trigger": self.trigger / self.sample_rate,
            "pre_trigger": (self.trigger - self.start) / self.sample_rate,
            "samples": int(self.data.shape[0]),
            "setpoint": self.setpoint,
            "initial": self.initial,
            "metrics": self.metrics,
            "controller": self.controller,
        }


@dataclass
class LoopStats:
    """Timing of the loop thread, in seconds."""

    blocks: int = 0
    overruns: int = 0
    lateness: collections.deque[float] = field(default_factory=lambda: collections.deque(maxlen=2000))
    compute: collections.deque[float] = field(default_factory=lambda: collections.deque(maxlen=2000))
    lateness_max: float = 0.0
    cpu_share: float = 0.0
    since: float = field(default_factory=time.monotonic)
    """When (``time.monotonic``) the counting started: the loop's start or the last reset."""
    since_cpu: float = 0.0
    """The loop thread's CPU time (``time.thread_time``) then."""

    def account(self, deadline: float, start: float, done: float, period: float) -> None:
        """Count one block due at ``deadline`` that ran from ``start`` to ``done`` (loop thread)."""
        late = max(0.0, start - deadline)
        self.lateness.append(late)
        self.lateness_max = max(self.lateness_max, late)
        self.compute.append(done - start)
        self.blocks += 1
        if done > deadline + period:
            self.overruns += 1
        self.cpu_share = (time.thread_time() - self.since_cpu) / max(done - self.since, 1e-9)

    def as_dict(self) -> dict[str, Any]:
        """Blocks, overruns, the largest lateness (s) since ``since``; lateness and compute time p99 (s) of
        the last 2000 blocks; the loop's CPU share of one core."""
        late = np.array(self.lateness) if self.lateness else np.zeros(1)
        comp = np.array(self.compute) if self.compute else np.zeros(1)
        return {
            "blocks": self.blocks,
            "overruns": self.overruns,
            "lateness_p99": float(np.percentile(late, 99)),
            "lateness_max": self.lateness_max,
            "compute_p99": float(np.percentile(comp, 99)),
            "cpu_share": self.cpu_share,
        }


class Rig:
    """One simulated rig (the hardware layer will put real I/O behind the same loop)."""

    def __init__(self, config: RigConfig) -> None:
        self.config = config
        plant, design = resolve(config.plant, config.controller)
        self._plant_params = plant.params
        self.rate = config.sample_rate
        self.block_samples = max(1, round(config.block * self.rate))
        self.safe = np.array(config.safe_outputs, dtype=float)
        travel = max(abs(config.travel[0]), abs(config.travel[1]))
        self.loop = Loop(
            plant, design, self.rate, config.initial_position, _measurement(config), limit=2.0 * travel
        )
        self.loop.hold(self.safe)
        self.design = design
        self.stability = self._sampled_check(design)
        self.controller_params: dict[str, Any] = design.params.model_dump(mode="json")
        self.previous_params: dict[str, Any] | None = None
        self.time_scale = config.time_scale
        self.armed = False
        self.trip: dict[str, Any] | None = None
        self.setpoint = config.initial_position
        self.channels = (*CHANNELS, *(f"control_{name}" for name in plant.inputs))
        self.stats = LoopStats()
        self.pacing: dict[str, float] = {}
        self.captures: collections.deque[Capture] = collections.deque(maxlen=20)
        self._capture_ids = itertools.count(1)
        self._pending_captures: list[tuple[int, float, float]] = []
        pre, post = round(config.capture_pre * self.rate), round(config.capture_post * self.rate)
        self._pre, self._post = pre, post
        self._ring = SampleRing(pre + post + 2 * self.block_samples, len(self.channels))
        self._faults: dict[str, int] = {}
        self._commands: queue.SimpleQueue[tuple[Callable[[], dict[str, Any]], _Reply]] = queue.SimpleQueue()
        self._events: list[dict[str, Any]] = []
        self._announced: list[dict[str, Any]] = []
        self._subscribers: list[Callable[[BlockData], None]] = []
        self._thread: threading.Thread | None = None
        self._epoch = self._phase = 0.0
        self._stop = threading.Event()
        self.ready = threading.Event()  # set once the loop runs paced (after its kernel compiled)
        self._lock = threading.Lock()

    # ---- lifecycle ---------------------------------------------------------------------------------

    @property
    def id(self) -> str:
        """The rig id of the configuration."""
        return self.config.id

    @property
    def plant(self) -> PlantModel:
        """The plant model currently simulated."""
        return self.loop.plant

    @property
    def running(self) -> bool:
        """True while the loop thread runs."""
        return self._thread is not None and self._thread.is_alive()

    def start(self, epoch: float | None = None, phase: float = 0.0) -> None:
        """Start the loop thread. Its blocks fall due ``phase`` (0 to 1) of a block period after the
        multiples of the period since ``epoch`` (``time.monotonic`` s; default now), so that rigs sharing
        an epoch at different phases do not all wake, and want the interpreter, at the same instant."""
        self._stop.clear()
        self._epoch = time.monotonic() if epoch is None else epoch
        self._phase = phase
        self._thread = threading.Thread(target=self._run, name=f"rig-{self.id}", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the loop thread (outputs are left at the safe values)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self.loop.hold(self.safe)

    def subscribe(self, callback: Callable[[BlockData], None]) -> Callable[[], None]:
        """Call ``callback`` from the loop thread with every block; returns the unsubscribe function."""
        with self._lock:
            self._subscribers.append(callback)

        def unsubscribe() -> None:
            with self._lock:
                if callback in self._subscribers:
                    self._subscribers.remove(callback)

        return unsubscribe

    # ---- the loop ----------------------------------------------------------------------------------

    def _run(self) -> None:
        self.step_block()  # the first block compiles the kernel (about 2 s): keep it out of the timing
        self.ready.set()
        tighten_timer_slack()
        pacer = Pacer()
        period = self.block_samples / self.rate * self.time_scale
        slots = math.ceil((time.monotonic() - self._epoch) / period - self._phase)
        t0 = self._epoch + (slots + self._phase) * period
        self._anchor(t0)
        self.stats = LoopStats(since=t0, since_cpu=time.thread_time())
        k = 0
        while not self._stop.is_set():
            deadline = t0 + k * period
            pacer.wait(deadline)
            start = time.monotonic()
            self.step_block()
            self.stats.account(deadline, start, time.monotonic(), period)
            k += 1
            new_period = self.block_samples / self.rate * self.time_scale
            if new_period != period:
                t0, k, period = time.monotonic(), 0, new_period
                self._anchor(t0)
            elif time.monotonic() > t0 + (k + 10) * period:
                t0, k = time.monotonic(), 0  # fell far behind (e.g. the process was suspended): re-anchor
                self._anchor(t0)

    def _anchor(self, t0: float) -> None:
        """Remember when (UNIX time, s) the pacing schedule starts and at which sample: block k after the
        anchor is computed at ``anchor_time + k * block_period`` (clients measure their latency with it)."""
        self.pacing = {
            "anchor_time": time.time() - (time.monotonic() - t0),
            "anchor_sample": self.loop.samples,
            "block_period": self.block_samples / self.rate * self.time_scale,
        }

    def step_block(self) -> BlockData:
        """Apply queued commands, run one block of samples and publish it (the loop thread calls this)."""
        while True:
            try:
                apply, reply = self._commands.get_nowait()
            except queue.Empty:
                break
            try:
                reply.set(apply())
            except CommandError as e:
                reply.fail(e)
        n = self.block_samples
        first = self.loop.samples
        noise = self._noise_with_faults(n)
        block = self.loop.run(np.full(n, self.setpoint), noise)
        done = len(block.t)
        if block.tripped:
            self._trip("non-finite or diverging state" if done < n else "diverging state", first + done)
            self.loop.tripped = False
            if not np.all(np.isfinite(self.loop.x)) or abs(self.loop.position) > self.loop.limit:
                self.loop.x = self.plant.rest_state(self.config.initial_position, self.safe)
            rest = self.loop.run(np.full(n - done, self.setpoint))
            block = _concat(block, rest)
        data = self._channels(block)
        self._ring.push(first, data)
        self._finish_captures()
        self._tick_faults(n)
        with self._lock:
            announced, self._announced = self._announced, []
        events, self._events = [*self._events, *announced], []
        out = BlockData(
            self.id, first, self.rate, data, self.channels, events, self.armed, self.trip is not None
        )
        with self._lock:
            subscribers = list(self._subscribers)
        for callback in subscribers:
            callback(out)
        return out

    def _channels(self, block: Any) -> FloatArray:
        n = len(block.t)
        data = np.empty((n, len(self.channels)))
        data[:, 0] = block.measured
        data[:, 1] = block.command
        data[:, 2] = block.model_position if block.model_position is not None else block.command
        data[:, 3] = block.command - block.measured
        data[:, 4:] = block.control
        return np.where(np.isfinite(data), data, 0.0)

    def _noise_with_faults(self, n: int) -> FloatArray | None:
        """NaN readings while a sensor-NaN fault lasts; otherwise None (the loop adds its own noise)."""
        return np.full(n, np.nan) if "sensor_nan" in self._faults else None

    def _tick_faults(self, n: int) -> None:
        for kind in list(self._faults):
            self._faults[kind] -= n
            if self._faults[kind] <= 0:
                del self._faults[kind]
                if kind == "sensor_stuck":
                    self.loop.set_sensor_stuck(False)
                self._event("fault_cleared", kind=kind)

    def _trip(self, reason: str, sample: int) -> None:
        self.loop.hold(self.safe)
        if self.trip is None:
            self.trip = {"reason": reason, "sample": sample, "time": sample / self.rate}
        self.armed = False
        self._event("trip", **self.trip)

    def announce(self, event_type: str, **fields: Any) -> None:
        """Publish an event (JSON-ready ``fields``) with the next block; callable from any thread."""
        with self._lock:
            self._announced.append({"type": event_type, **fields})

    def _event(self, event_type: str, **fields: Any) -> None:
        self._events.append({"type": event_type, "sample": self.loop.samples, **fields})

    # ---- captures ----------------------------------------------------------------------------------

    def _start_capture(self, initial: float) -> None:
        self._pending_captures.append((self.loop.samples, initial, self.setpoint))

    def _finish_captures(self) -> None:
        end = self._ring.end
        for pending in list(self._pending_captures):
            trigger, initial, setpoint = pending
            if end < trigger + self._post:
                continue
            self._pending_captures.remove(pending)
            start, data = self._ring.window(trigger - self._pre, trigger + self._post)
            t = (np.arange(data.shape[0]) + start - trigger) / self.rate
            metrics: dict[str, float | None] = dict.fromkeys(
                ("overshoot_percent", "settling_time", "steady_state_error", "rmse")
            )
            if setpoint != initial:
                m = step_metrics(t, data[:, 0], setpoint, initial, band=self.config.settling_band)
                metrics = {
                    k: (None if v is None or not math.isfinite(v) else float(v))
                    for k, v in m.as_dict().items()
                }
            capture = Capture(
                next(self._capture_ids),
                self.id,
                trigger,
                start,
                self.rate,
                self.channels,
                data,
                setpoint,
                initial,
                metrics,
                {"name": self.design.name, "params": self.controller_params},
            )
            self.captures.append(capture)
            self._event("capture", **capture.summary())

    def capture(self, capture_id: int) -> Capture:
        """A stored capture by id."""
        for c in self.captures:
            if c.id == capture_id:
                return c
        raise KeyError(capture_id)

    # ---- commands (any thread) -----------------------------------------------------------------------

    def _submit(self, apply: Callable[[], dict[str, Any]]) -> dict[str, Any]:
        if self._thread is None or not self._thread.is_alive():
            return apply()
        reply = _Reply()
        self._commands.put((apply, reply))
        return reply.wait(COMMAND_TIMEOUT)

    def _accepted(self, command: str, who: str, old: Any, new: Any, **extra: Any) -> dict[str, Any]:
        record = {
            "command": command,
            "who": who,
            "old": old,
            "new": new,
            "sample": self.loop.samples,
            "time": self.loop.samples / self.rate,
            **extra,
        }
        self._event("command", **record)
        return record

    def set_setpoint(self, position: float, who: str) -> dict[str, Any]:
        """Move the set point (shaped by the active controller's shaper); starts a capture."""
        lo, hi = self.config.travel
        if not (math.isfinite(position) and lo <= position <= hi):
            raise CommandError("position", f"must lie within the travel [{lo}, {hi}] m")

        def apply() -> dict[str, Any]:
            old = self.setpoint
            self.setpoint = float(position)
            if position != old:
                self._start_capture(old)
            return self._accepted("setpoint", who, old, position)

        return self._submit(apply)

    def trigger(self, who: str) -> dict[str, Any]:
        """A manual capture trigger at the next sample."""

        def apply() -> dict[str, Any]:
            self._start_capture(self.setpoint)
            return self._accepted("trigger", who, None, None)

        return self._submit(apply)

    def _design(self, name: str, params: dict[str, Any]) -> ControllerDesign:
        try:
            _, design = resolve(
                self.config.plant.model_copy(update={"params": self._plant_params.model_dump()}),
                ControllerChoice(name=name, params=params),
            )
        except ScenarioError as e:
            raise CommandError(e.field.removeprefix("controller."), e.detail) from None
        return design

    def _sampled_check(
        self, design: ControllerDesign, plant: PlantModel | None = None
    ) -> dict[str, Any] | None:
        """Is the design stable on ``plant`` (default: the rig's) in continuous time, and at this rig's
        sample rate? None for a design without a linear model (a relay)."""
        try:
            loop = closed_loop(plant or self.plant, design, self.rate)
        except ScenarioError:
            return None
        return {**stability(loop), "sample_rate": self.rate}

    def set_controller(self, name: str, params: dict[str, Any], who: str) -> dict[str, Any]:
        """Switch controller (bumpless) at the next sample; parameters are validated first."""
        design = self._design(name, params)
        check = self._sampled_check(design)

        def apply() -> dict[str, Any]:
            old = {"name": self.design.name, "params": self.controller_params}
            self.previous_params = self.controller_params
            self.design, self.controller_params = design, design.params.model_dump(mode="json")
            self.stability = check
            if self.armed:
                self.loop.switch(design)
            new = {"name": design.name, "params": self.controller_params}
            self._event("controller_switched", name=design.name, params=self.controller_params)
            return self._accepted("controller", who, old, new)

        return self._submit(apply)

    def patch_params(self, params: dict[str, Any], who: str) -> dict[str, Any]:
        """Retune the active controller at the next sample; invalid values leave the old ones in place."""
        merged = {**self.controller_params, **params}
        design = self._design(self.design.name, merged)
        check = self._sampled_check(design)

        def apply() -> dict[str, Any]:
            old = self.controller_params
            self.previous_params = old
            self.design, self.controller_params = design, design.params.model_dump(mode="json")
            self.stability = check
            if self.armed:
                self.loop.retune(design)
            self._event("parameters_changed", name=design.name, params=self.controller_params)
            return self._accepted("parameters", who, old, self.controller_params)

        return self._submit(apply)

    def arm(self, who: str) -> dict[str, Any]:
        """Arm: the controller takes over from the measured state (clears a latched trip)."""

        def apply() -> dict[str, Any]:
            old = {"armed": self.armed, "trip": self.trip}
            self.trip = None
            self.armed = True
            self.loop.switch(self.design)
            self._event("armed")
            return self._accepted("arm", who, old, {"armed": True})

        return self._submit(apply)

    def disarm(self, who: str) -> dict[str, Any]:
        """Disarm: outputs go to their safe values at the next sample."""

        def apply() -> dict[str, Any]:
            old = self.armed
            self.armed = False
            self.loop.hold(self.safe)
            self._event("disarmed")
            return self._accepted("disarm", who, old, False)

        return self._submit(apply)

    def estop(self, who: str) -> dict[str, Any]:
        """Emergency stop: safe outputs at the next sample, latched until an explicit arm."""

        def apply() -> dict[str, Any]:
            old = self.armed
            self._trip("e-stop", self.loop.samples)
            return self._accepted("estop", who, old, False)

        return self._submit(apply)

    def inject_fault(self, kind: str, duration: float, who: str) -> dict[str, Any]:
        """Inject a fault for ``duration`` s (simulated rigs): sensor NaN, stuck sensor, converter timeout."""
        if kind not in FAULTS:
            raise CommandError("kind", f"unknown fault {kind!r}; known: {', '.join(FAULTS)}")
        if not (math.isfinite(duration) and 0 < duration <= 3600):
            raise CommandError("duration", "must be between 0 and 3600 s")

        def apply() -> dict[str, Any]:
            self._faults[kind] = max(1, round(duration * self.rate))
            if kind == "sensor_stuck":
                self.loop.set_sensor_stuck(True)
            elif kind == "converter_timeout":
                self._trip("converter timeout", self.loop.samples)
            self._event("fault", kind=kind, duration=duration)
            return self._accepted("fault", who, None, {"kind": kind, "duration": duration})

        return self._submit(apply)

    def set_disturbance(self, changes: dict[str, Any], who: str) -> dict[str, Any]:
        """Change the simulated plant's parameters (friction, drift) or the sensor noise; state is kept."""
        noise = changes.pop("noise_std", None)
        if noise is not None and not (
            isinstance(noise, (int, float)) and math.isfinite(noise) and noise >= 0
        ):
            raise CommandError("noise_std", "must be a non-negative number of metres")
        model = PLANTS[self.plant.name][0]
        try:
            params = model.model_validate({**self._plant_params.model_dump(), **changes})
        except ValidationError as e:
            first = e.errors()[0]
            raise CommandError(".".join(str(p) for p in first["loc"]), str(first["msg"])) from None
        plant = build_plant(self.plant.name, params)

        check = self._sampled_check(self.design, plant)

        def apply() -> dict[str, Any]:
            old = {**self._plant_params.model_dump(), "noise_std": self.loop.measurement.noise_std}
            self._plant_params = params
            self.loop.plant = plant
            self.stability = check
            if noise is not None:
                self.loop.measurement = dataclasses.replace(self.loop.measurement, noise_std=float(noise))
            new = {**params.model_dump(), "noise_std": self.loop.measurement.noise_std}
            self._event("disturbance", changes={**changes, **({} if noise is None else {"noise_std": noise})})
            return self._accepted("disturbance", who, old, new)

        return self._submit(apply)

    def set_time_scale(self, scale: float, who: str) -> dict[str, Any]:
        """Run slower than real time (``scale`` wall seconds per simulated second, 1 to 1000)."""
        if not (math.isfinite(scale) and 1.0 <= scale <= 1000.0):
            raise CommandError("time_scale", "must be between 1 and 1000")

        def apply() -> dict[str, Any]:
            old, self.time_scale = self.time_scale, float(scale)
            return self._accepted("time_scale", who, old, scale)

        return self._submit(apply)

    def reset_stats(self, who: str) -> dict[str, Any]:
        """Start the loop timing statistics (blocks, overruns, lateness, compute, CPU share) afresh."""

        def apply() -> dict[str, Any]:
            old, self.stats = self.stats.as_dict(), LoopStats(since_cpu=time.thread_time())
            return self._accepted("reset_stats", who, old, self.stats.as_dict())

        return self._submit(apply)

    # ---- status ------------------------------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        """Everything a front panel shows at a glance (JSON-ready, SI units)."""
        stats = self.stats.as_dict()
        return {
            "id": self.id,
            "title": self.config.title,
            "plant": self.plant.name,
            "simulated": True,
            "sample_rate": self.rate,
            "block_samples": self.block_samples,
            "time_scale": self.time_scale,
            "ready": self.ready.is_set(),
            "armed": self.armed,
            "tripped": self.trip is not None,
            "trip": self.trip,
            "controller": {"name": self.design.name, "params": self.controller_params},
            "stability": self.stability,
            "previous_params": self.previous_params,
            "setpoint": self.setpoint,
            "position": _finite(self.loop.measured),
            "samples": self.loop.samples,
            "time": self.loop.samples / self.rate,
            "outputs": [_finite(v) for v in self.loop.outputs],
            "inputs": list(self.plant.inputs),
            "input_units": list(self.plant.input_units),
            "channels": list(self.channels),
            "travel": list(self.config.travel),
            "display_unit": self.config.display_unit,
            "faults": sorted(self._faults),
            "plant_params": self._plant_params.model_dump(mode="json"),
            "noise_std": self.loop.measurement.noise_std,
            "loop": stats,
            "pacing": self.pacing,
            "controllers": sorted(CONTROLLERS[self.plant.name]),
        }


class _Reply:
    """The answer to a queued command, handed from the loop thread to the caller."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self._value: dict[str, Any] | None = None
        self._error: CommandError | None = None

    def set(self, value: dict[str, Any]) -> None:
        self._value = value
        self._event.set()

    def fail(self, error: CommandError) -> None:
        self._error = error
        self._event.set()

    def wait(self, timeout: float) -> dict[str, Any]:
        if not self._event.wait(timeout):
            raise CommandError("rig", "the loop did not take the command in time")
        if self._error is not None:
            raise self._error
        assert self._value is not None
        return self._value


def _measurement(config: RigConfig) -> Measurement:
    s = config.sensor
    return Measurement(s.bandwidth, s.noise_std, s.resolution, s.seed)


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _concat(a: Any, b: Any) -> Any:
    """Join two loop blocks (the part before a trip and the safe part after it)."""
    model = None
    if a.model_position is not None and b.model_position is not None:
        model = np.concatenate([a.model_position, b.model_position])
    elif a.model_position is not None or b.model_position is not None:
        model = np.concatenate(
            [
                a.model_position if a.model_position is not None else a.command,
                b.model_position if b.model_position is not None else b.command,
            ]
        )
    return dataclasses.replace(
        a,
        t=np.concatenate([a.t, b.t]),
        setpoint=np.concatenate([a.setpoint, b.setpoint]),
        command=np.concatenate([a.command, b.command]),
        position=np.concatenate([a.position, b.position]),
        measured=np.concatenate([a.measured, b.measured]),
        model_position=model,
        control=np.concatenate([a.control, b.control]),
        tripped=True,
    )
