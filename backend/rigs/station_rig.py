"""A service rig that runs a hardware :class:`~hardware.station.Station` (simulated or NI-DAQmx I/O).

The loop thread runs the Station sample by sample (wait -> read -> calibrate -> controller ->
interlocks -> write) and publishes blocks of ``block_samples`` samples. On a SimulatedDaq with its
virtual clock the blocks are paced to the wall clock like the simulated rigs' (a simulated stage's
time is virtual, so no sample is late); on any other I/O its own sample clock (``io.wait``) paces
every sample and the interlocks see its lateness. The interlocks' trips latch and carry their cause.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from backend.rigs.config import HardwareRigConfig
from backend.rigs.hardware_rig import HardwareRig
from backend.rigs.rig import FloatArray, channel_block
from hardware.build import build_controller, build_station
from hardware.control import DiscreteController
from hardware.interlocks import ArmRefusedError, Cause
from hardware.io import IoError, VirtualClock
from hardware.simdaq import SimulatedDaq
from simulation.controllers import ControllerDesign


class StationRig(HardwareRig):
    """A Station behind the live-rig interface (see the module docstring)."""

    def __init__(self, config: HardwareRigConfig) -> None:
        super().__init__(config, config.rig.sample_rate)
        self._n = 0
        self.station = build_station(config.rig, kind=config.io_kind)
        self.station.interlocks.on_trip = lambda trip: self._latch(trip, self._n)
        io = self.station.io
        self._virtual = isinstance(io, SimulatedDaq) and isinstance(io.clock, VirtualClock)
        self._watching = False
        self._started = False

    @property
    def samples(self) -> int:
        """Index of the next sample."""
        return self._n

    @property
    def _paced_by_io(self) -> bool:
        return not self._virtual

    def _position(self) -> float:
        last = self.station.last
        return last.position if last is not None else float("nan")

    def _outputs(self) -> list[float]:
        return [float(v) for v in self.channel_map.plant_inputs(self.station.interlocks.outputs)]

    def _open(self) -> None:
        self.station.start()
        self._started = True

    def _paced(self) -> None:
        watchdog = self.station.watchdog
        if watchdog is not None and self._started:
            watchdog.start()  # from the paced loop on: compiling the kernels would look like a stall
            self._watching = True

    def _close(self) -> None:
        watchdog = self.station.watchdog
        if watchdog is not None and self._watching:
            watchdog.stop()
            self._watching = False
        if self._started:
            self.station.stop()
            self._started = False

    def _run_block(self) -> tuple[int, FloatArray]:
        first = self._n
        n = self.block_samples if self._started else 0
        position, command, model = np.empty(n), np.empty(n), np.empty(n)
        volts = np.empty((n, len(self.station.io.outputs)))
        done = 0
        for i in range(n):
            try:
                s = self.station.step()  # a failed read trips (IO_ERROR, safe written) and raises
            except IoError:
                break
            position[i], command[i], model[i], volts[i] = s.position, s.command, s.model_position, s.outputs
            self._n += 1
            done += 1
        self.armed = self.station.interlocks.armed
        control = np.array([self.channel_map.plant_inputs(v) for v in volts[:done]]).reshape(
            done, self.plant.n_inputs
        )
        return first, channel_block(position[:done], command[:done], model[:done], control)

    # ---- command hooks (loop thread; the e-stop's from the caller's) ----------------------------------

    def _apply_setpoint(self, position: float) -> None:
        self.station.set_setpoint(position)

    def _prepare_controller(self, design: ControllerDesign) -> DiscreteController:
        return build_controller(self.rig_file, design, self.plant)

    def _apply_controller(self, design: ControllerDesign, prepared: Any, *, retune: bool) -> None:
        self.station.load(prepared)

    def _persisting(self) -> tuple[str, str] | None:
        """What the interlocks would refuse an arm for now (its cause and why)."""
        blocking = self.station.interlocks.persisting()
        return None if blocking is None else (blocking[0].name.lower(), blocking[1])

    def _apply_arm(self) -> None:
        try:
            self.station.arm()
        except ArmRefusedError as e:
            raise self._refused(e) from None

    def _apply_disarm(self) -> None:
        self.station.disarm()

    def _apply_estop(self) -> None:
        if self._started:
            self.station.estop()  # writes the safe outputs now; the trip reaches the rig via ``on_trip``
        else:
            self.station.interlocks.trip_now(Cause.ESTOP, "emergency stop")

    # ---- status ------------------------------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        """The common status, with the interlocks (latched trip, what refuses an arm) and the watchdog."""
        status = super().status()
        il = self.station.interlocks
        persisting = il.persisting()
        watchdog = self.station.watchdog
        status["loop"]["watchdog"] = (
            None
            if watchdog is None
            else {"timeout": watchdog.timeout, "running": self._watching, "expired": watchdog.expired}
        )
        status["interlocks"] = {
            "armed": il.armed,
            "tripped": il.tripped,
            "trip": None if il.trip is None else il.trip.as_dict(),
            "arm_refused_by": None
            if persisting is None
            else {"cause": persisting[0].name.lower(), "detail": persisting[1]},
            "limited_samples": il.limited,
            "heat": list(il.heat),
        }
        status["io"] = self._io_status()
        return status
