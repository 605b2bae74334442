"""Station: one rig's sample-by-sample pipeline, the same for simulated and real I/O.

Per sample: ``io.wait()`` (the sample clock) -> ``io.read()`` (volts) -> the channel map's calibration
(m) -> the controller (plant units) -> the channel map's drive calibration (volts) -> the interlocks
-> ``io.write()``. Commands (arm, disarm, e-stop, set point, controller) may come from any thread;
arm and e-stop act at once on the interlocks, set points and controllers take effect at the next
block boundary (the shaper's history is per block). A watchdog thread trips the interlocks and writes
the safe outputs when the loop stops feeding it (a blocked thread).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hardware.calibration import ChannelMap
from hardware.control import DiscreteController
from hardware.interlocks import Cause, Interlocks, Watchdog
from hardware.io import FloatArray, Io, IoError
from simulation.compiled import ControllerImage


@dataclass(frozen=True, slots=True)
class Sample:
    """What one sample did: input volts, position (m), shaped set point (m), reference-model position
    (m, NaN without one), written output volts, and the flags after the gate."""

    index: int
    time: float
    inputs: FloatArray
    position: float
    command: float
    model_position: float
    outputs: FloatArray
    armed: bool
    tripped: bool


class Station:
    """A rig: ``io`` + ``channels`` + ``controller`` + ``interlocks`` (see the module docstring).

    Parameters
    ----------
    io : Io
        Simulated or real I/O, volts at the connector.
    channels : ChannelMap
        Calibrations between the connector and SI units.
    interlocks : Interlocks
        The gate in front of every output.
    controller : DiscreteController
        The controller at ``io.sample_rate``.
    setpoint : float
        Initial set point in m.
    block : int
        Samples per block: set points and controller changes apply at block boundaries.
    stall_timeout : float or None
        Seconds without a sample before the watchdog thread trips (None: no watchdog thread).
    """

    def __init__(
        self,
        io: Io,
        channels: ChannelMap,
        interlocks: Interlocks,
        controller: DiscreteController,
        *,
        setpoint: float = 0.0,
        block: int = 1,
        stall_timeout: float | None = None,
    ) -> None:
        self.io = io
        self.channels = channels
        self.interlocks = interlocks
        self.controller = controller
        self.block = max(1, int(block))
        self.setpoint = float(setpoint)
        self._pending_setpoint: float | None = None
        self._pending_controller: DiscreteController | None = None
        self._reset_pending = True
        self._was_armed = False
        self._last_command = math.nan
        self._commands = np.zeros(0)
        self._cmd_pos = 0
        self._io_lock = threading.Lock()
        self._cmd_lock = threading.Lock()
        self.last: Sample | None = None
        self.watchdog: Watchdog | None = None
        if stall_timeout is not None:
            self.watchdog = Watchdog(stall_timeout, self._on_stall)
            watchdog = self.watchdog
            interlocks.add_condition(
                Cause.LOOP_STALL, lambda: "the loop is not running" if watchdog.expired else None
            )

    # ---- lifecycle -------------------------------------------------------------------------------

    def start(self) -> None:
        """Start the I/O (safe outputs, disarmed)."""
        self.interlocks.disarm()
        self.io.start()

    def stop(self) -> None:
        """Disarm and stop the I/O with the safe outputs."""
        self.interlocks.disarm()
        with self._io_lock:
            self.io.stop(safe=True)

    def _on_stall(self, silent: float) -> None:
        self.interlocks.trip_now(
            Cause.LOOP_STALL, f"no sample for {silent * 1e3:.0f} ms: the loop is blocked"
        )
        if self._io_lock.acquire(timeout=0.1):
            try:
                self.io.write(self.interlocks.config.safe)
            except (IoError, OSError, ValueError):
                pass
            finally:
                self._io_lock.release()

    # ---- commands (any thread) -------------------------------------------------------------------

    def arm(self) -> None:
        """Arm now (raises :class:`~hardware.interlocks.ArmRefusedError` while a cause persists); the
        controller starts from the measured position at the next sample (bumpless)."""
        with self._cmd_lock:
            self._reset_pending = True
            self.interlocks.arm()

    def disarm(self) -> None:
        """Safe outputs from the next sample on."""
        self.interlocks.disarm()

    def estop(self) -> None:
        """Trip (latched) and write the safe outputs now."""
        self.interlocks.trip_now(Cause.ESTOP, "emergency stop")
        with self._io_lock:
            self.io.write(self.interlocks.config.safe)

    def set_setpoint(self, position: float) -> None:
        """New set point (m) from the next block on, shaped by the controller's shaper."""
        if not math.isfinite(position):
            raise ValueError("setpoint: must be a finite number of metres")
        with self._cmd_lock:
            self._pending_setpoint = float(position)

    def load(self, controller: DiscreteController | ControllerImage) -> None:
        """Swap in a controller (built off the loop thread) at the next block; it starts from the
        measured position, its integrator preset to continue the present output (bumpless)."""
        if isinstance(controller, ControllerImage):
            c = self.controller
            controller = DiscreteController(controller, c.sample_rate, c.low, c.high)
        with self._cmd_lock:
            self._pending_controller = controller

    # ---- the loop --------------------------------------------------------------------------------

    def _block_boundary(self, y: float) -> None:
        with self._cmd_lock:
            new_controller, self._pending_controller = self._pending_controller, None
            new_setpoint, self._pending_setpoint = self._pending_setpoint, None
        if new_controller is not None:
            self.controller = new_controller
            self._reset_pending = True
        if new_setpoint is not None:
            self.setpoint = new_setpoint
        if self._reset_pending and math.isfinite(y):
            # from rest the shaper starts at the measured position, so the move to the set point is
            # shaped; on a switch while armed it continues from the last shaped command (bumpless)
            start = self._last_command if self._was_armed and math.isfinite(self._last_command) else y
            u_prev = self.channels.plant_inputs(self.interlocks.outputs)
            self.controller.reset(y, start, u_prev)
            self._reset_pending = False
        self._commands = self.controller.command(np.full(self.block, self.setpoint))
        self._cmd_pos = 0

    def step(self, lateness: float = 0.0) -> Sample:
        """Run one sample; ``lateness`` (s) adds an outside lateness (e.g. of a paced block)."""
        tick = self.io.wait()
        try:
            volts = self.io.read()
        except IoError as e:
            self.interlocks.read_failed(f"read failed: {e}")
            with self._io_lock:
                self.io.write(self.interlocks.config.safe)
            raise
        y = self.channels.position_of(volts)
        armed = self.interlocks.armed
        if armed and not self._was_armed:
            self._reset_pending = True
        if self._cmd_pos >= self._commands.shape[0] or self._reset_pending:
            self._block_boundary(y)
        command = float(self._commands[self._cmd_pos])
        self._cmd_pos += 1
        self._last_command = command
        request: FloatArray | None = None
        if armed and not self._reset_pending:
            request = self.channels.drive(self.controller.step(command, y))
        with self._io_lock:
            out = self.interlocks.gate(tick.index, volts, y, request, max(tick.lateness, lateness))
            self.io.write(out)
        if self.watchdog is not None:
            self.watchdog.feed()
        self._was_armed = self.interlocks.armed
        sample = Sample(
            tick.index,
            tick.time,
            volts,
            y,
            command,
            self.controller.model_position(),
            out,
            self.interlocks.armed,
            self.interlocks.tripped,
        )
        self.last = sample
        return sample

    def run(self, n: int, on_sample: Callable[[Sample], None] | None = None) -> list[Sample]:
        """Run ``n`` samples and return them."""
        samples = []
        for _ in range(n):
            s = self.step()
            if on_sample is not None:
                on_sample(s)
            samples.append(s)
        return samples

    def run_until(self, stop: threading.Event, on_sample: Callable[[Sample], None] | None = None) -> None:
        """Run samples until ``stop`` is set: the loop thread of a live rig, watched by the watchdog
        thread (when ``stall_timeout`` is set) from the first sample on."""
        watching = False
        try:
            while not stop.is_set():
                s = self.step()
                if self.watchdog is not None and not watching:
                    self.watchdog.start()
                    watching = True
                if on_sample is not None:
                    on_sample(s)
        finally:
            if self.watchdog is not None and watching:
                self.watchdog.stop()
