"""A live rig of the service: a positioning loop in its own thread, paced to the wall clock in blocks.

:class:`Rig` holds what every live rig shares, whatever runs its samples: the command queue and its
replies, the audit events, captures over a ring of the latest samples, the loop statistics, the
subscribers and the loop thread. Commands are validated in the caller's thread (controllers are built
there), queued, and applied by the loop thread at the next block boundary, which is a sample boundary;
each returns the sample index at which it took effect. Every block is published to the subscribers
(the stream hub, the recorder, experiments) as a :class:`BlockData` with the channels
``position, command, model_position, error, control_<input>``; events (commands, trips, captures)
travel with the block they happened in.

The rigs are :class:`backend.rigs.simulated.SimulatedRig` (the simulation library's block kernel),
:class:`backend.rigs.station_rig.StationRig` (a hardware Station on simulated or NI-DAQmx I/O) and
:class:`backend.rigs.target_rig.TargetRig` (a real-time target behind the target link). The service
runs each in a process of its own (:class:`backend.rigs.process.RigProcess`).
"""

from __future__ import annotations

import collections
import contextlib
import itertools
import logging
import math
import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from backend.rigs.commands import COMMAND_TIMEOUT, NO_DEADLINE, TICKET, Exclusive, Reply, Ticket, tripped
from backend.rigs.commands import CommandError as CommandError  # where the rigs' callers import it
from backend.rigs.config import LiveRigConfig
from backend.rigs.history import Direction, ParamHistory
from backend.rigs.pacing import Pacer, realtime_priority, tighten_timer_slack
from backend.rigs.playback import Playback
from backend.rigs.ring import SampleRing
from backend.rigs.triggers import WINDOW_MAX, Fired, Trigger, TriggerConfig
from simulation.analysis import closed_loop, stability
from simulation.catalog import ControllerChoice, PlantSpec, ScenarioError, check_rate, resolve
from simulation.controllers import CONTROLLERS, ControllerDesign
from simulation.envelope import check_envelope, error_envelope, measurement_noise, unit_envelope
from simulation.identify.excitation import Limits, Signal, check
from simulation.loop import INTERNALS as INTERNALS  # a simulated rig's channels after the controls
from simulation.metrics import step_metrics
from simulation.params import Params
from simulation.plants import PLANTS, build_plant
from simulation.plants.base import PlantModel

FloatArray = NDArray[np.float64]
CHANNELS = ("position", "command", "model_position", "error")
CAPTURES_KEPT = 20
"""Captures a rig keeps (the oldest goes first)."""
WARM_UP_TIMEOUT = 120.0
"""s a rig waits for the others sharing its start barrier to compile their kernels."""

log = logging.getLogger(__name__)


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
    """A full-rate window around a trigger: a step (with its metrics), a manual trigger, or a channel
    trigger (:mod:`backend.rigs.triggers`; ``source`` says which)."""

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
    envelope: dict[str, Any] | None = None
    """:class:`simulation.envelope.EnvelopeCheck` of ``model_position - position`` (m, s after the
    trigger) against the predicted envelope; None without one (no reference model, no step)."""
    error_bound: FloatArray | None = None
    """The predicted envelope per sample, m (:func:`simulation.envelope.error_envelope` on the rig's
    configured plant model); None without one."""
    source: str = "step"
    """``step`` (a set point or a manual trigger) or ``trigger`` (a channel trigger)."""
    trigger_config: dict[str, Any] | None = None
    """A channel trigger's configuration, with ``cause`` (level or timeout) and ``number`` (its firing)."""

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
            "envelope": self.envelope,
            "source": self.source,
            "trigger_config": self.trigger_config,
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
    """What every live rig shares (see the module docstring); subclasses run the samples.

    A subclass implements :meth:`_run_block` (one block of samples, in the loop thread), the hooks that
    act on its loop (``_apply_*``), :attr:`samples`, :meth:`_position` and :meth:`_outputs`, the
    commands only a simulated plant can obey (faults, disturbances, time scale: implemented or
    refused), and may add to :meth:`status`.
    """

    simulated = True
    """Whether the rig's I/O is simulated (status ``simulated``)."""
    internals: tuple[str, ...] = ()
    """The controller-internal channels the rig streams after its controls (:data:`INTERNALS`)."""

    def __init__(
        self,
        config: LiveRigConfig,
        plant: PlantModel,
        plant_spec: PlantSpec,
        design: ControllerDesign,
        rate: float,
    ) -> None:
        self.config = config
        self.rate = float(rate)
        self._plant = plant
        self._plant_spec = plant_spec
        self.block_samples = max(1, round(config.block * self.rate))
        self.design = design
        self.stability = self._sampled_check(design, plant)
        self.controller_params: dict[str, Any] = design.params.model_dump(mode="json")
        self.history = ParamHistory()
        self._tuning = threading.Lock()  # one controller change at a time, from its merge to its reply
        self.time_scale = 1.0
        self.armed = False
        self.trip: dict[str, Any] | None = None
        self.setpoint = config.initial_position
        self.channels = (*CHANNELS, *(f"control_{name}" for name in plant.inputs), *self.internals)
        self.stats = LoopStats()
        self.pacing: dict[str, float] = {}
        self.captures: collections.deque[Capture] = collections.deque(maxlen=CAPTURES_KEPT)
        self._capture_ids = itertools.count(1)
        self._pending_captures: list[tuple[int, float, float]] = []
        self._capture_jobs: queue.SimpleQueue[tuple[Any, ...] | None] | None = None
        self._capture_worker = threading.Thread()
        self._unit_envelope: tuple[ControllerDesign, PlantModel, int, FloatArray | None] | None = None
        pre, post = round(config.capture_pre * self.rate), round(config.capture_post * self.rate)
        self._pre, self._post = pre, post
        self._ring = SampleRing(pre + post + 2 * self.block_samples, len(self.channels))
        self._commands: queue.SimpleQueue[tuple[Callable[[], dict[str, Any]], Reply]] = queue.SimpleQueue()
        self._command_ids = itertools.count(1)
        self.exclusive = Exclusive(config.id)
        """Which experiment holds the rig (its loop thread's commands are checked against it)."""
        self._events: list[dict[str, Any]] = []
        self._announced: list[dict[str, Any]] = []
        self._subscribers = Subscribers(config.id)
        self._thread: threading.Thread | None = None
        self._warmed: threading.Barrier | None = None
        self._priority = 0
        self.realtime = False
        """Whether the paced loop runs under the real-time scheduler."""
        self._epoch = self._phase = 0.0
        self._stop = threading.Event()
        self.ready = threading.Event()  # set once the loop runs paced (after its first block)
        self._lock = threading.Lock()
        self._playback: Playback | None = None
        """The excitation the loop plays (loop thread); the last one played stays in ``_played``."""
        self._played: Playback | None = None
        self._trigger: Trigger | None = None
        """The channel trigger (loop thread), None when off."""

    # ---- what a subclass provides ------------------------------------------------------------------

    @property
    def samples(self) -> int:
        """Index of the next sample (samples run since the start)."""
        raise NotImplementedError

    def _run_block(self) -> tuple[int, FloatArray]:
        """Run one block in the loop thread: ``(first sample index, samples x channels)``."""
        raise NotImplementedError

    def _position(self) -> float:
        """The latest measured position, m (NaN when unknown)."""
        raise NotImplementedError

    def _outputs(self) -> list[float]:
        """The latest outputs, in the plant's input units."""
        raise NotImplementedError

    def _apply_setpoint(self, position: float) -> None:
        """Loop thread: the new set point (m) from the next sample on."""

    def _prepare_controller(self, design: ControllerDesign) -> Any:
        """Caller's thread: whatever the loop needs to swap ``design`` in (e.g. a compiled controller)."""
        return None

    def _apply_controller(self, design: ControllerDesign, prepared: Any, *, retune: bool) -> None:
        """Loop thread: switch to (or retune to) ``design`` from the next sample on, bumpless."""
        raise NotImplementedError

    def _apply_arm(self) -> None:
        """Loop thread: arm; raise :class:`CommandError` when the rig refuses."""
        raise NotImplementedError

    def _apply_disarm(self) -> None:
        """Loop thread: safe outputs from the next sample on."""
        raise NotImplementedError

    def _apply_estop(self) -> None:
        """Trip to the safe outputs, latched until an explicit arm (the loop thread; a hardware rig's
        e-stop calls it from the caller's at once)."""
        raise NotImplementedError

    def _open(self) -> None:
        """Loop thread, before the first block: start the I/O."""

    def _paced(self) -> None:
        """Loop thread: the paced loop starts now (after the first block)."""

    def _close(self) -> None:
        """After the loop thread ended: leave the outputs safe and release the I/O."""

    @property
    def _paced_by_io(self) -> bool:
        """True when the I/O's own sample clock paces the loop (no wall-clock wait between blocks)."""
        return False

    plays_excitation = False
    """Whether :meth:`_run_block` plays :attr:`_playback` (:meth:`excite`); the others refuse it."""

    def _excitation_limits(self) -> Limits:
        """What an excitation must respect at the present operating point (a rig that plays one)."""
        raise NotImplementedError

    # ---- lifecycle ---------------------------------------------------------------------------------

    @property
    def id(self) -> str:
        """The rig id of the configuration."""
        return self.config.id

    @property
    def plant(self) -> PlantModel:
        """The plant model (simulated, or the model of the real stage)."""
        return self._plant

    @property
    def model_plant(self) -> PlantModel:
        """The configured plant model, which the error envelope predicts with: a simulated rig's
        disturbances change the plant it simulates, not this (they are what the model does not know)."""
        return self._plant

    @property
    def running(self) -> bool:
        """True while the loop thread runs."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def answering(self) -> bool:
        """True while the loop thread runs (a loop process's service side also watches its blocks)."""
        return self.running

    restarts = 0
    """Times the loop was restarted (a loop thread never is)."""

    def start(
        self,
        epoch: float | None = None,
        phase: float = 0.0,
        warmed: threading.Barrier | None = None,
        priority: int = 0,
    ) -> None:
        """Start the loop thread. Its blocks fall due ``phase`` (0 to 1) of a block period after the
        multiples of the period since ``epoch`` (``time.monotonic`` s; default now), so that rigs sharing
        an epoch at different phases do not all wake, and want the interpreter, at the same instant.
        Rigs sharing the ``warmed`` barrier start their paced loops (and watchdogs) only once all have
        run their first block: compiling a kernel holds the interpreter for seconds. The paced loop
        runs at real-time ``priority`` where the process may set one (pacing.realtime_priority)."""
        self._stop.clear()
        self._epoch = time.monotonic() if epoch is None else epoch
        self._phase = phase
        self._warmed = warmed
        self._priority = priority
        self._thread = threading.Thread(target=self._run, name=f"rig-{self.id}", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the loop thread; the outputs are left at their safe values."""
        self._stop.set()
        if self._warmed is not None:
            self._warmed.abort()  # rigs still waiting for the others to warm up go on, and stop
        if self._thread is not None:
            self._thread.join(timeout=5)
        if self._capture_jobs is not None:
            self._capture_jobs.put(None)  # the captures thread ends after the captures queued
            self._capture_jobs = None
        self._close()

    def subscribe(self, callback: Callable[[BlockData], None]) -> Callable[[], None]:
        """Call ``callback`` with every block, from the loop thread; returns the unsubscribe function."""
        return self._subscribers.add(callback)

    # ---- the loop ----------------------------------------------------------------------------------

    def _run(self) -> None:
        try:
            self._open()
        except Exception as e:  # the I/O did not start: the rig stays tripped, the loop still publishes
            log.exception("rig %s: the I/O did not start", self.id)
            self._trip(f"the I/O did not start: {e}", self.samples, cause="io_error")
        self.step_block()  # the first block compiles the kernels (seconds): keep it out of the timing
        if self._warmed is not None:
            with contextlib.suppress(threading.BrokenBarrierError):
                self._warmed.wait(WARM_UP_TIMEOUT)
        self._paced()
        self.ready.set()
        tighten_timer_slack()
        self.realtime = realtime_priority(self._priority)
        pacer = Pacer()
        period = self.block_samples / self.rate * self.time_scale
        slots = math.ceil((time.monotonic() - self._epoch) / period - self._phase)
        t0 = self._epoch + (slots + self._phase) * period
        self._anchor(t0)
        self.stats = LoopStats(since=t0, since_cpu=time.thread_time())
        k = 0
        idle = False
        while not self._stop.is_set():
            deadline = t0 + k * period
            if idle or not self._paced_by_io:  # an I/O that ran no sample (it failed) paces nothing
                pacer.wait(deadline)
            start = time.monotonic()
            try:
                idle = self.step_block().data.shape[0] == 0
            except Exception:  # a failure after the samples ran (captures, publishing) must not end the loop
                log.exception("rig %s: the block at sample %d failed", self.id, self.samples)
                idle = True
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
            "anchor_sample": self.samples,
            "block_period": self.block_samples / self.rate * self.time_scale,
        }

    def _apply_commands(self) -> None:
        """Carry out the queued commands in order, each only if its reply may still be taken (its caller
        still waits and its deadline has not passed): a command answered as cancelled never acts."""
        while True:
            try:
                apply, reply = self._commands.get_nowait()
            except queue.Empty:
                return
            if not reply.take():
                continue
            try:
                reply.set(apply())
            except CommandError as e:
                reply.fail(e)
            except Exception as e:  # never let a request end the loop thread
                log.exception("rig %s: a command failed", self.id)
                reply.fail(CommandError("rig", f"the command failed: {e}", kind="conflict"))

    def step_block(self) -> BlockData:
        """Apply queued commands, run one block of samples and publish it (the loop thread calls this)."""
        self._apply_commands()
        try:
            first, data = self._run_block()
        except Exception as e:  # a driver error the rig did not handle: safe, latched, and carry on
            if self.trip is None:
                log.exception("rig %s: a block failed", self.id)
            self._apply_estop_quietly()
            self._trip(f"the block failed: {e}", self.samples, cause="io_error")
            first, data = self.samples, np.zeros((0, len(self.channels)))
        if data.shape[0]:
            self._ring.push(first, data)
            if self._trigger is not None:
                self._run_trigger(first, data)
        self._finish_playback()
        self._finish_captures()
        with self._lock:
            announced, self._announced = self._announced, []
        events, self._events = [*self._events, *announced], []
        out = BlockData(
            self.id, first, self.rate, data, self.channels, events, self.armed, self.trip is not None
        )
        self._subscribers.publish(out)  # an empty block too (a target's silent link): the loop's heartbeat
        return out

    def _finish_playback(self) -> None:
        """Loop thread: announce an excitation that ended (``excitation_finished``) and keep its record."""
        playback = self._playback
        if playback is not None and playback.outcome is not None:
            self._playback, self._played = None, playback
            self._event("excitation_finished", **playback.summary())

    def _apply_estop_quietly(self) -> None:
        try:
            self._apply_estop()
        except Exception:
            log.exception("rig %s: cannot make the outputs safe", self.id)

    def _trip(self, reason: str, sample: int, **details: Any) -> None:
        """Latch a trip (the first one's description is kept) and publish it with the next block (from
        the loop thread or any other: a watchdog, a link's reader)."""
        if self.trip is None:
            self.trip = {"reason": reason, "sample": sample, "time": sample / self.rate, **details}
        self.armed = False
        playback = self._playback
        if playback is not None:
            playback.end("tripped", str(self.trip["reason"]))
        if self._thread is None or threading.current_thread() is self._thread:
            self._event("trip", **self.trip)
        else:
            self.announce("trip", **self.trip)

    def announce(self, event_type: str, **fields: Any) -> None:
        """Publish an event (JSON-ready ``fields``) with the next block; callable from any thread."""
        with self._lock:
            self._announced.append({"type": event_type, **fields})

    def _event(self, event_type: str, **fields: Any) -> None:
        """An event of the loop thread, at the current sample."""
        self._events.append({"type": event_type, "sample": self.samples, **fields})

    # ---- captures ----------------------------------------------------------------------------------

    def _start_capture(self, initial: float) -> None:
        self._pending_captures.append((self.samples, initial, self.setpoint))
        if self._envelope_ready(self.design, self._post):
            return
        if self._in_loop_thread():
            self._to_captures_thread(
                (self.design, self.model_plant, self._post)
            )  # ready before the window is
        else:  # no loop thread: the command's caller waits for it
            self._prepare_envelope(self.design, self.model_plant, self._post)

    def _prepare_envelope(
        self, design: ControllerDesign, plant: PlantModel, n: int
    ) -> tuple[ControllerDesign, PlantModel, int, FloatArray | None]:
        prepared = self._unit_envelope = (design, plant, n, unit_envelope(plant, design, self.rate, n))
        return prepared

    def _in_loop_thread(self) -> bool:
        return self._thread is not None and threading.current_thread() is self._thread

    def _envelope_ready(self, design: ControllerDesign, n: int) -> bool:
        return self._cached_envelope(design, n) is not None

    def _cached_envelope(
        self, design: ControllerDesign, n: int
    ) -> tuple[ControllerDesign, PlantModel, int, FloatArray | None] | None:
        cached = self._unit_envelope  # one read: the captures thread may replace it meanwhile
        ok = cached is not None and cached[0] is design and cached[1] is self.model_plant and cached[2] == n
        return cached if ok else None

    def _to_captures_thread(self, job: tuple[Any, ...]) -> None:
        if self._capture_jobs is None or not self._capture_worker.is_alive():
            self._capture_jobs = queue.SimpleQueue()
            self._capture_worker = threading.Thread(
                target=self._capture_thread,
                args=(self._capture_jobs,),
                name=f"captures-{self.id}",
                daemon=True,
            )
            self._capture_worker.start()
        self._capture_jobs.put(job)

    def _finish_captures(self) -> None:
        """Loop thread: measure each capture whose window is complete (:meth:`_add_capture`, 0.3 ms). A new
        design's envelope takes 1-25 ms (a block is 10 ms): the rig's captures thread computes it while the
        window fills, and measures the capture itself if it is not ready by then."""
        end = self._ring.end
        for pending in list(self._pending_captures):
            trigger, initial, setpoint = pending
            if end < trigger + self._post:
                continue
            self._pending_captures.remove(pending)
            start, data = self._ring.window(trigger - self._pre, trigger + self._post)
            job = (trigger, start, data, setpoint, initial, self.design, self.controller_params, self.samples)
            if not self._in_loop_thread() or self._envelope_ready(
                self.design, start + data.shape[0] - trigger
            ):
                self._event("capture", **self._add_capture(*job[:-1]).summary())
            else:
                self._to_captures_thread(job)

    def _capture_thread(self, jobs: queue.SimpleQueue[tuple[Any, ...] | None]) -> None:
        while (job := jobs.get()) is not None:
            try:
                if len(job) == 3:  # a design's envelope, ahead of its capture
                    self._prepare_envelope(*job)
                    continue
                capture = self._add_capture(*job[:-1])
            except Exception:  # one capture's failure must not end the others'
                log.exception("rig %s: a capture (or its envelope) failed", self.id)
                continue
            self.announce("capture", sample=job[-1], **capture.summary())

    def _add_capture(
        self,
        trigger: int,
        start: int,
        data: FloatArray,
        setpoint: float,
        initial: float,
        design: ControllerDesign,
        params: dict[str, Any],
    ) -> Capture:
        """Measure a capture and keep it (its event is the caller's to publish)."""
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
            dict.fromkeys(("overshoot_percent", "settling_time", "steady_state_error", "rmse")),
            {"name": design.name, "params": params},
        )
        t = (np.arange(data.shape[0]) + start - trigger) / self.rate
        if setpoint != initial and start <= trigger < start + data.shape[0] - 1:
            m = step_metrics(t, data[:, 0], setpoint, initial, band=self.config.settling_band)
            capture.metrics = {
                k: (None if v is None or not math.isfinite(v) else float(v)) for k, v in m.as_dict().items()
            }
            after = start + data.shape[0] - trigger  # samples from the trigger on
            capture.envelope, capture.error_bound = self._envelope_check(
                design, t, data, setpoint - initial, after
            )
        self.captures.append(capture)
        return capture

    def _envelope_check(
        self, design: ControllerDesign, t: FloatArray, data: FloatArray, step: float, n: int
    ) -> tuple[dict[str, Any] | None, FloatArray | None]:
        """:func:`simulation.envelope.check_envelope` of a capture (``n`` samples from the trigger on) and the
        envelope it checked against (m per sample), or Nones; the loop's envelope per m of step is computed
        once per design, plant and ``n`` (about 1.3 ms), then reused (30 us)."""
        cached = self._cached_envelope(design, n) or self._prepare_envelope(design, self.model_plant, n)
        plant = cached[1]
        if cached[3] is None:  # no reference model, or no stable linear loop to predict it
            return None, None
        bound = error_envelope(plant, design, self.rate, step, t, cached[3])
        assert bound is not None
        model = data[:, self.channels.index("model_position")]
        noise = measurement_noise(data[t < 0, 0])  # the pre-trigger readings, the stage at rest
        return check_envelope(t, model - data[:, 0], bound, step, noise).as_dict(), bound

    def _run_trigger(self, first: int, data: FloatArray) -> None:
        """Loop thread: the channel trigger on a block, and a capture for each window it completes; a
        failure turns it off (logged) and never keeps the block from being published."""
        assert self._trigger is not None
        try:
            for fired in self._trigger.push(first, data):
                self._event("capture", **self._add_triggered(fired).summary())
        except Exception:
            log.exception("rig %s: the channel trigger failed at sample %d; it is off", self.id, first)
            self._trigger = None

    def _add_triggered(self, fired: Fired) -> Capture:
        """Loop thread: keep a channel trigger's window as a capture (no step: no metrics)."""
        trigger = self._trigger
        assert trigger is not None
        capture = Capture(
            next(self._capture_ids),
            self.id,
            fired.trigger,
            fired.start,
            self.rate,
            self.channels,
            fired.data,
            self.setpoint,
            self.setpoint,
            dict.fromkeys(("overshoot_percent", "settling_time", "steady_state_error", "rmse")),
            self._controller(),
            source="trigger",
            trigger_config={
                **trigger.config.model_dump(mode="json"),
                "cause": fired.cause,
                "number": fired.number,
            },
        )
        self.captures.append(capture)
        return capture

    def set_trigger(self, config: TriggerConfig | None, who: str) -> dict[str, Any]:
        """Set the channel trigger (from the next sample on; a single one is armed again) or turn it off
        (None). Refused naming ``channel`` for a channel the rig does not have, ``post`` when the window
        ``pre + post`` exceeds :data:`backend.rigs.triggers.WINDOW_MAX`."""
        if config is not None:
            if config.channel not in self.channels:
                raise CommandError(
                    "channel", f"the rig has no channel {config.channel!r}: {', '.join(self.channels)}"
                )
            if config.pre + config.post > WINDOW_MAX:
                raise CommandError(
                    "post", f"the window pre + post must be at most {WINDOW_MAX:g} s (the trigger ring)"
                )

        def apply() -> dict[str, Any]:
            old = None if self._trigger is None else self._trigger.config.model_dump(mode="json")
            self._trigger = (
                None
                if config is None
                else Trigger(config, self.channels, self.rate, self.block_samples, self.samples)
            )
            new = None if config is None else config.model_dump(mode="json")
            return self._accepted("trigger_config", who, old, new)

        return self._submit(apply)

    @property
    def trigger_config(self) -> TriggerConfig | None:
        """The channel trigger's configuration (None: off)."""
        return None if self._trigger is None else self._trigger.config

    def capture(self, capture_id: int) -> Capture:
        """A stored capture by id."""
        for c in self.captures:
            if c.id == capture_id:
                return c
        raise KeyError(capture_id)

    # ---- commands (any thread) -----------------------------------------------------------------------

    def _submit(self, apply: Callable[[], dict[str, Any]]) -> dict[str, Any]:
        """Queue ``apply`` for the loop thread (or run it now when no loop runs) and wait for its record.

        The command is the rig method ``apply`` was defined in: the experiment holding the rig may refuse
        it (:class:`backend.rigs.commands.Exclusive`). Its ticket is the context's (a loop process's
        request carries the service's) or a new one: an e-stop (or a latch) never expires, any other
        command does after :data:`COMMAND_TIMEOUT` s (see :mod:`backend.rigs.commands` for the answers)."""
        command = apply.__qualname__.split(".<locals>", 1)[0].rsplit(".", 1)[-1]
        self.exclusive.check(command)
        if self._thread is None or not self._thread.is_alive():
            return apply()
        ticket = TICKET.get()
        if ticket is None:
            deadline = None if command in NO_DEADLINE else time.monotonic() + COMMAND_TIMEOUT
            ticket = Ticket(next(self._command_ids), deadline)
        reply = Reply(ticket)
        self._commands.put((apply, reply))
        return dict(reply.wait(COMMAND_TIMEOUT))

    def latch(self, reason: str, cause: str) -> dict[str, Any]:
        """Trip to the safe outputs from the service's side (a loop that stalled, a loop process that was
        restarted), latched until an explicit arm: ``{"trip": ...}``."""

        def apply() -> dict[str, Any]:
            self._apply_estop_quietly()
            self._trip(reason, self.samples, cause=cause)
            return {"trip": self.trip}

        return self._submit(apply)

    def _accepted(self, command: str, who: str, old: Any, new: Any, **extra: Any) -> dict[str, Any]:
        record = {
            "command": command,
            "who": who,
            "old": old,
            "new": new,
            "sample": self.samples,
            "time": self.samples / self.rate,
            **extra,
        }
        self._event("command", **record)
        return record

    def _refuse_while_tripped(self, command: str) -> None:
        """Loop thread: a motion command is refused while a trip (or e-stop) is latched."""
        if self.trip is not None:
            raise tripped(command, self.trip)

    def _refuse_unstable(self, design: ControllerDesign, check: dict[str, Any] | None, force: bool) -> bool:
        """Refuse ``design`` when its loop is unstable at the rig's rate, unless ``force``; returns
        whether ``force`` overrode a refusal (the audit's ``forced``)."""
        if check is None or check["sampled_stable"]:
            return False
        if force:
            return True
        raise CommandError(
            "controller",
            f"{design.name} is unstable at the rig's {self.rate:.6g} Hz: its sampled loop's largest |z| is "
            f"{check['max_pole_magnitude']:.6g} (stable needs < 1); send force: true to run it anyway",
            kind="conflict",
        )

    def set_setpoint(self, position: float, who: str) -> dict[str, Any]:
        """Move the set point (shaped by the active controller's shaper); starts a capture. Refused
        while tripped."""
        lo, hi = self.config.travel
        if not (math.isfinite(position) and lo <= position <= hi):
            raise CommandError("position", f"must lie within the travel [{lo}, {hi}] m")

        def apply() -> dict[str, Any]:
            self._refuse_while_tripped("a set point")
            old = self.setpoint
            self._apply_setpoint(float(position))
            self.setpoint = float(position)
            if position != old:
                self._start_capture(old)
            return self._accepted("setpoint", who, old, position)

        return self._submit(apply)

    def trigger(self, who: str) -> dict[str, Any]:
        """A manual capture trigger at the next sample; refused while tripped."""

        def apply() -> dict[str, Any]:
            self._refuse_while_tripped("a capture trigger")
            self._start_capture(self.setpoint)
            return self._accepted("trigger", who, None, None)

        return self._submit(apply)

    def _design(self, name: str, params: dict[str, Any]) -> ControllerDesign:
        """``name`` with ``params`` designed for the rig's plant and its rate (:func:`design_for`)."""
        return design_for(self._plant_spec, name, params, self.rate)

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

    @property
    def previous_params(self) -> dict[str, Any] | None:
        """The parameters an undo returns to (None when there is nothing to undo)."""
        entry = self.history.peek("undo")
        return None if entry is None else entry["params"]

    def _controller(self) -> dict[str, Any]:
        return {"name": self.design.name, "params": self.controller_params}

    @property
    def design_model(self) -> PlantSpec:
        """The plant model the rig's controllers are designed from (reference models, shapers of the
        plant, the error envelope): the configured one until :meth:`set_design_model` (a simulated
        rig's disturbances change the plant it simulates, not this)."""
        return self._plant_spec

    def _change_controller(
        self,
        command: str,
        design: ControllerDesign,
        who: str,
        force: bool,
        *,
        retune: bool,
        undo: Direction | None,
        restore: bool = False,
        model: PlantSpec | None = None,
    ) -> dict[str, Any]:
        """Caller's thread, holding ``_tuning``: check and prepare ``design`` (designed from ``model``,
        which becomes the design model; None: the present one), then (loop thread) refuse it while
        tripped (a switch, unless it ``restore``s; a new design model) or when it would make the armed
        loop unstable, apply it, keep the history (controller and design model) and audit it."""
        spec = model or self._plant_spec
        built = self._plant if model is None else build_plant(model.model, plant_params_of(model))
        loop_plant = self._plant_with(built)
        check = self._sampled_check(design, loop_plant)
        judged = check if loop_plant is built else self._sampled_check(design, built)  # and on the new model
        prepared = self._prepare_controller(design)

        def apply() -> dict[str, Any]:
            if not (retune or restore) or model is not None:
                self._refuse_while_tripped("a controller switch" if model is None else "a new design model")
            forced = False
            if self.armed:
                forced = self._refuse_unstable(design, judged, force) or self._refuse_unstable(
                    design, check, force
                )
            old, before = self._controller(), self._snapshot()
            self._apply_controller(design, prepared, retune=retune)
            self.design, self.controller_params = design, design.params.model_dump(mode="json")
            self.stability = check
            if model is not None:
                self._plant_spec, self._plant = spec, built
            if undo is None:
                self.history.changed(before)
            else:
                self.history.moved(undo, before)
            new = self._controller()
            if command == "design_model":
                old, new = before, self._snapshot()
            event = "parameters_changed" if retune else "controller_switched"
            self._event(event, name=design.name, params=self.controller_params)
            return self._accepted(command, who, old, new, forced=forced, history=self.history.counts())

        return self._submit(apply)

    def _plant_with(self, model: PlantModel) -> PlantModel:
        """The plant the loop runs (what the sampled check judges) when ``model`` is the design model:
        ``model`` itself, the model of the real stage (a simulated rig: the plant it simulates)."""
        return model

    def _snapshot(self) -> dict[str, Any]:
        """The controller and the design model's parameters (a history entry)."""
        return {**self._controller(), "model": dict(self._plant_spec.params)}

    def set_design_model(self, params: dict[str, Any], who: str, force: bool = False) -> dict[str, Any]:
        """Design from a plant model with ``params`` laid over the present design model's (the measured
        model of an identification, SI units): the active controller is redesigned from it (reference
        model, shaper of the plant) and swapped in at the next sample, bumpless. Refused naming the
        parameter (422) when the plant's model refuses it; while tripped; and (unless ``force``) when
        the redesigned controller makes the armed loop unstable at the rig's rate (409 naming
        ``controller``). Audited (``design_model``), undone and redone with the controller history.
        The simulated plant of a simulated rig is not changed."""
        with self._tuning:
            spec = self._plant_spec.model_copy(update={"params": {**self._plant_spec.params, **params}})
            plant_params_of(spec)
            design = design_for(spec, self.design.name, self.controller_params, self.rate)
            return self._change_controller(
                "design_model", design, who, force, retune=True, undo=None, model=spec
            )

    def set_controller(
        self, name: str, params: dict[str, Any], who: str, force: bool = False, *, restore: bool = False
    ) -> dict[str, Any]:
        """Switch controller (bumpless) at the next sample; parameters are validated first. Refused
        while tripped, and (unless ``force``) when the armed loop would be unstable at the rig's rate.
        A ``restore`` (the service's return to the controller an experiment replaced) is taken while
        tripped too: it moves nothing, the outputs stay safe until an arm."""
        with self._tuning:
            design = self._design(name, params)
            return self._change_controller(
                "controller", design, who, force, retune=False, undo=None, restore=restore
            )

    def patch_params(self, params: dict[str, Any], who: str, force: bool = False) -> dict[str, Any]:
        """Retune the active controller at the next sample; invalid values leave the old ones in place
        (the refusal names the field changed), and so does (unless ``force``) a retune that would make
        the armed loop unstable at the rig's rate. Concurrent retunes apply one after the other."""
        with self._tuning:
            name = self.design.name
            try:
                design = self._design(name, {**self.controller_params, **params})
            except CommandError as e:
                changed = [f"params.{key}" for key in params]
                if not changed or any(e.field == c or e.field.startswith(f"{c}.") for c in changed):
                    raise
                values = ", ".join(f"{key} = {value}" for key, value in params.items())
                reason = e.detail if e.field == "params" else f"{e.field.removeprefix('params.')}: {e.detail}"
                raise CommandError(changed[0], f"{values} refused: {reason}") from None
            return self._change_controller("parameters", design, who, force, retune=True, undo=None)

    def step_history(self, direction: Direction, who: str) -> dict[str, Any]:
        """Undo (or redo) the last controller change: 409 naming ``history`` when there is none; like a
        retune (or a switch, to another controller) it is refused when it would make the armed loop
        unstable at the rig's rate."""
        with self._tuning:
            entry = self.history.peek(direction)
            if entry is None:
                raise CommandError("history", f"there is nothing to {direction}", kind="conflict")
            model = None
            if entry["model"] != self._plant_spec.params:
                model = self._plant_spec.model_copy(update={"params": entry["model"]})
            design = design_for(model or self._plant_spec, entry["name"], entry["params"], self.rate)
            retune = entry["name"] == self.design.name
            return self._change_controller(
                direction, design, who, False, retune=retune, undo=direction, model=model
            )

    def undo_params(self, who: str) -> dict[str, Any]:
        """Return to the controller before the last change (multi-level; see :meth:`step_history`)."""
        return self.step_history("undo", who)

    def redo_params(self, who: str) -> dict[str, Any]:
        """Re-apply the change the last undo took back (see :meth:`step_history`)."""
        return self.step_history("redo", who)

    def _persisting(self) -> tuple[str, str] | None:
        """Loop thread: the cause (and why) that refuses an arm now, None when arming is allowed (a rig
        whose interlocks refuse in ``_apply_arm`` needs none)."""
        return None

    def arm(self, who: str, force: bool = False) -> dict[str, Any]:
        """Arm without moving the stage: the set point is reset to the measured position and the
        controller takes over from the measured state (clears a latched trip). Refused (``trip``, naming
        the cause) while a trip's cause persists, and (``controller``) unless ``force`` when the design
        is unstable at the rig's rate."""

        def apply() -> dict[str, Any]:
            persisting = self._persisting()
            if persisting is not None:
                cause, why = persisting
                raise CommandError(
                    "trip",
                    f"arm refused while the cause persists: {cause}: {why}",
                    kind="conflict",
                    cause=cause,
                )
            forced = self._refuse_unstable(self.design, self.stability, force)
            measured = self._position()
            if not math.isfinite(measured):
                raise CommandError("trip", "arm refused: the position is not measured", kind="conflict")
            old = {"armed": self.armed, "trip": self.trip, "setpoint": self.setpoint}
            self._apply_setpoint(measured)
            self.setpoint = measured
            self._apply_arm()
            self.trip = None
            self.armed = True
            self._event("armed")
            return self._accepted("arm", who, old, {"armed": True, "setpoint": measured}, forced=forced)

        return self._submit(apply)

    def disarm(self, who: str) -> dict[str, Any]:
        """Disarm: outputs go to their safe values at the next sample."""

        def apply() -> dict[str, Any]:
            old = self.armed
            self._apply_disarm()
            self.armed = False
            if self._playback is not None:
                self._playback.end("disarmed", f"disarmed by {who}")
            self._event("disarmed")
            return self._accepted("disarm", who, old, False)

        return self._submit(apply)

    def estop(self, who: str) -> dict[str, Any]:
        """Emergency stop: safe outputs at the next sample, latched until an explicit arm."""

        def apply() -> dict[str, Any]:
            old = self.armed
            self._apply_estop()
            self._trip("e-stop", self.samples, cause="estop")
            return self._accepted("estop", who, old, False)

        return self._submit(apply)

    def excite(self, excitation: Signal, who: str) -> dict[str, Any]:
        """Play ``excitation`` (an identification's) from the next sample on, recording the raw
        set point, the plant's inputs and the measured position of every sample (:meth:`excitation_record`).
        Refused (``rig``, unavailable) by a rig whose loop cannot play one; when it cannot fit the
        travel, the clamps or the slew limits at the operating point (naming ``excitation.amplitude``);
        while tripped, disarmed, or while another excitation plays. A trip or a disarm ends it early."""
        if not self.plays_excitation:
            raise CommandError(
                "rig", f"rig {self.id} cannot play an excitation (simulated rigs can)", kind="unavailable"
            )
        if excitation.sample_rate != self.rate:
            raise CommandError(
                "excitation", f"generated at {excitation.sample_rate:.6g} Hz for a rig at {self.rate:.6g} Hz"
            )
        try:
            check(excitation, self._excitation_limits())
        except ScenarioError as e:
            raise CommandError(e.field, e.detail) from None
        params = excitation.params

        def apply() -> dict[str, Any]:
            self._refuse_while_tripped("an excitation")
            if not self.armed:
                raise CommandError("armed", "an excitation needs an armed rig: arm it first", kind="conflict")
            if self._playback is not None:
                raise CommandError("excitation", "an excitation is already playing", kind="conflict")
            self._playback = Playback(excitation, self.samples, self.setpoint, len(self.plant.inputs))
            self._event("excitation_started", **self._playback.summary())
            new = {
                "kind": params.kind,
                "injection": params.injection,
                "amplitude": params.amplitude,
                "band": [params.f_min, params.f_max],
                "duration": excitation.values.size / self.rate,
            }
            return self._accepted("excite", who, None, new, start=self.samples)

        return self._submit(apply)

    def stop_excitation(self, who: str) -> dict[str, Any]:
        """End the excitation that plays at the next sample (409 naming ``excitation`` if none does);
        what it recorded is kept."""

        def apply() -> dict[str, Any]:
            playback = self._playback
            if playback is None or playback.outcome is not None:
                raise CommandError("excitation", "no excitation is playing", kind="conflict")
            playback.end("stopped", f"stopped by {who}")
            return self._accepted("excitation_stop", who, None, playback.summary())

        return self._submit(apply)

    def excitation_record(self) -> dict[str, Any]:
        """The playing (or last played) excitation's record: :meth:`Playback.recorded` (409 naming
        ``excitation`` before any)."""

        def apply() -> dict[str, Any]:
            playback = self._playback or self._played
            if playback is None:
                raise CommandError("excitation", "no excitation has been played", kind="conflict")
            return playback.recorded()

        return self._submit(apply)

    def inject_fault(self, kind: str, duration: float, who: str) -> dict[str, Any]:
        """Inject a fault of ``kind`` for ``duration`` s (a simulated rig; others refuse)."""
        raise NotImplementedError

    def set_disturbance(self, changes: dict[str, Any], who: str) -> dict[str, Any]:
        """Change the plant's parameters or the sensor noise (a simulated rig; others refuse)."""
        raise NotImplementedError

    def set_time_scale(self, scale: float, who: str) -> dict[str, Any]:
        """Run ``scale`` times slower than real time (a simulated rig; others refuse)."""
        raise NotImplementedError

    def reset_stats(self, who: str) -> dict[str, Any]:
        """Start the loop timing statistics (blocks, overruns, lateness, compute, CPU share) afresh."""

        def apply() -> dict[str, Any]:
            old, self.stats = self.stats.as_dict(), LoopStats(since_cpu=time.thread_time())
            return self._accepted("reset_stats", who, old, self.stats.as_dict())

        return self._submit(apply)

    # ---- status ------------------------------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        """Everything a front panel shows at a glance (JSON-ready, SI units)."""
        samples = self.samples
        return {
            "id": self.id,
            "title": self.config.title,
            "plant": self.plant.name,
            "simulated": self.simulated,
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
            "param_history": self.history.counts(),
            "setpoint": self.setpoint,
            "position": finite(self._position()),
            "samples": samples,
            "time": samples / self.rate,
            "outputs": [finite(v) for v in self._outputs()],
            "inputs": list(self.plant.inputs),
            "input_units": list(self.plant.input_units),
            "channels": list(self.channels),
            "travel": list(self.config.travel),
            "display_unit": self.config.display_unit,
            "faults": [],
            "plant_params": self.plant.params.model_dump(mode="json"),
            "model_params": plant_params_of(self._plant_spec).model_dump(mode="json"),
            "noise_std": None,
            "loop": {**self.stats.as_dict(), "realtime": self.realtime, "process": os.getpid()},
            "pacing": self.pacing,
            "controllers": sorted(CONTROLLERS[self.plant.name]),
            "trigger": None if self._trigger is None else self._trigger.status(),
        }


class Subscribers:
    """The callbacks a rig's blocks go to (added and removed from any thread)."""

    def __init__(self, rig: str) -> None:
        self.rig = rig
        self._callbacks: list[Callable[[BlockData], None]] = []
        self._lock = threading.Lock()

    def add(self, callback: Callable[[BlockData], None]) -> Callable[[], None]:
        """Add ``callback``; returns the function that removes it."""
        with self._lock:
            self._callbacks.append(callback)

        def remove() -> None:
            with self._lock:
                if callback in self._callbacks:
                    self._callbacks.remove(callback)

        return remove

    def publish(self, block: BlockData) -> None:
        """Call every callback with ``block``; one that raises is logged, the others still run."""
        with self._lock:
            callbacks = list(self._callbacks)
        for callback in callbacks:
            try:
                callback(block)
            except Exception:  # a subscriber's bug must not end the thread that publishes
                log.exception("rig %s: a subscriber failed on the block at sample %d", self.rig, block.first)


def design_for(plant: PlantSpec, name: str, params: dict[str, Any], rate: float) -> ControllerDesign:
    """``name`` with ``params`` designed for ``plant`` and a loop at ``rate`` Hz; CommandError names a bad
    parameter (``params.k``, ``params.filters.0.frequency``)."""
    try:
        _, design = resolve(plant, ControllerChoice(name=name, params=params))
        check_rate(design, rate)
    except ScenarioError as e:
        raise CommandError(e.field.removeprefix("controller."), e.detail) from None
    return design


def plant_params_of(spec: PlantSpec) -> Params:
    """The validated parameters of ``spec``; CommandError naming the refused one (``params.zeta_1``)."""
    try:
        return PLANTS[spec.model][0].model_validate(spec.params)
    except ValidationError as e:
        first = e.errors()[0]
        raise CommandError("params." + ".".join(str(p) for p in first["loc"]), str(first["msg"])) from None


def finite(value: float) -> float | None:
    """``value`` as a float, None when not finite (JSON has no NaN)."""
    return float(value) if math.isfinite(value) else None


def channel_block(
    position: FloatArray,
    command: FloatArray,
    model: FloatArray,
    control: FloatArray,
    internals: FloatArray | None = None,
) -> FloatArray:
    """Samples x channels in the live rigs' layout: position, command (the shaped set point the
    controller follows), model position (the command without a reference model), error (command -
    position), the controls (samples x inputs), then the controller's internals if given (samples x
    :data:`INTERNALS`); non-finite values become 0."""
    n, inputs = position.shape[0], control.shape[1]
    extra = np.zeros((n, 0)) if internals is None else internals
    data = np.empty((n, 4 + inputs + extra.shape[1]))
    data[:, 0] = position
    data[:, 1] = command
    data[:, 2] = np.where(np.isfinite(model), model, command)
    data[:, 3] = command - position
    data[:, 4 : 4 + inputs] = control
    data[:, 4 + inputs :] = extra
    return np.where(np.isfinite(data), data, 0.0)
