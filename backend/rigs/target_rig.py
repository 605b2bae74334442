"""A service rig whose loop runs on a real-time target behind the target link (docs/target-link.md).

The target (the C6416 DSP, a microcontroller, or ``stagelab emulate-target``) runs the rig file's loop
at its own rate; the host sends controller images, set points and arm/disarm, and receives decimated
telemetry. The service rig's samples are the telemetry records, at ``sample_rate / decimation`` Hz;
its loop thread publishes the records that arrived every block period. A closed or silent link trips
the rig (``link_closed``, ``link_timeout``), as does a trip the target reports; arming is refused
while the link is down or the target refuses.
"""

from __future__ import annotations

import collections
import itertools
import logging
from typing import Any

import numpy as np

from backend.rigs.config import HardwareRigConfig
from backend.rigs.hardware_rig import HardwareRig
from backend.rigs.rig import CommandError, FloatArray, channel_block, finite
from hardware.build import build_link
from hardware.interlocks import ArmRefusedError, Cause, Trip
from hardware.link import protocol as p
from hardware.link.host import LinkError, Record, RefusedError
from simulation.compiled import ControllerImage
from simulation.controllers import ControllerDesign

log = logging.getLogger(__name__)


class TargetRig(HardwareRig):
    """A target behind the live-rig interface (see the module docstring)."""

    def __init__(self, config: HardwareRigConfig) -> None:
        target = config.rig.io.target
        super().__init__(config, config.rig.sample_rate / target.decimation)
        self.decimation = target.decimation
        self.link = build_link(config.rig)
        self.link.on_record = self._on_record
        self.link.on_trip = lambda trip: self._latch(trip, self.samples)
        self._received: collections.deque[tuple[int, Record]] = collections.deque()
        self._count = itertools.count(1)
        self._flags_from = 0  # records received before this ordinal predate the last arm/disarm/e-stop
        self._newest: Record | None = None
        self._connected = False

    @property
    def samples(self) -> int:
        """Index of the record after the newest received: the target's present, which the published
        blocks follow within a block (or catch up with after a backlog)."""
        return 0 if self._newest is None else self._newest.sample // self.decimation + 1

    def _position(self) -> float:
        return self._newest.position if self._newest is not None else float("nan")

    def _outputs(self) -> list[float]:
        if self._newest is None:
            return [float("nan")] * self.plant.n_inputs
        return [float(v) for v in self.channel_map.plant_inputs(self._newest.outputs)]

    def _on_record(self, record: Record) -> None:
        """The link's reader thread: queue the record for the next block."""
        self._received.append((next(self._count), record))
        self._newest = record

    # ---- the loop ----------------------------------------------------------------------------------

    def _open(self) -> None:
        """Connect, configure the telemetry, load the default controller and hold the set point."""
        t = self.rig_file.io.target
        try:
            self.link.start()
            self.link.configure_telemetry(t.decimation, t.records)
            self.link.disarm()
            self.link.load(ControllerImage.from_design(self.design, self.rig_file.sample_rate))
            self.link.set_setpoint(self.setpoint)
        except (LinkError, OSError) as e:
            self.link.close()
            self._latch(Trip(Cause.LINK_CLOSED, f"cannot reach the target at {t.address}: {e}", 0), 0)
            return
        self._connected = True

    def _close(self) -> None:
        if self._connected:
            self.link.stop(safe=True)
            self._connected = False

    def _run_block(self) -> tuple[int, FloatArray]:
        """The records that arrived since the last block, up to the first gap (lost telemetry) and at
        most two blocks' worth: a backlog (the loop waited for an ACK) is caught up at twice the rate,
        so that the sample ring always holds a capture's window."""
        rows: list[Record] = []
        flagged: Record | None = None  # the newest record whose flags postdate the last command
        while self._received and len(rows) < 2 * self.block_samples:
            ordinal, record = self._received[0]
            if rows and record.sample != rows[-1].sample + self.decimation:
                break  # the next block starts after the gap
            self._received.popleft()
            rows.append(record)
            if ordinal >= self._flags_from:
                flagged = record
        if flagged is not None:
            self._target_flags(flagged)
        first = rows[0].sample // self.decimation if rows else self.samples
        n = len(rows)
        control = np.array([self.channel_map.plant_inputs(r.outputs) for r in rows]).reshape(
            n, self.plant.n_inputs
        )
        return first, channel_block(
            np.array([r.position for r in rows]),
            np.array([r.command for r in rows]),
            np.array([r.model_position for r in rows]),
            control,
        )

    def _target_flags(self, record: Record) -> None:
        """Follow the target's armed flag and latch a trip it reports, with its event's sentence."""
        if record.flags & p.FLAG_TRIPPED and record.cause and self.trip is None:
            cause = Cause(record.cause) if record.cause in Cause._value2member_map_ else Cause.NONE
            detail = next(
                (e.text for e in reversed(self.link.events) if e.code == p.EventCode.TRIP and e.text),
                "the target tripped",
            )
            self._latch(Trip(cause, detail, record.sample), record.sample // self.decimation)
        self.armed = bool(record.flags & p.FLAG_ARMED) and self.trip is None

    # ---- command hooks (loop thread) -----------------------------------------------------------------

    def _link_call(self, field: str, call: Any, *args: Any) -> None:
        try:
            call(*args)
        except ArmRefusedError as e:
            raise self._refused(e) from None
        except RefusedError as e:
            raise CommandError(field, f"the target refused: {e.cause.name.lower()}: {e.detail}") from None
        except LinkError as e:
            raise CommandError("link", f"the target link is down: {e}", kind="unavailable") from None

    def _mark(self) -> None:
        """Flags of the records received so far predate this command."""
        self._flags_from = next(self._count)

    def _apply_setpoint(self, position: float) -> None:
        self._link_call("position", self.link.set_setpoint, position)

    def _prepare_controller(self, design: ControllerDesign) -> ControllerImage:
        return ControllerImage.from_design(design, self.rig_file.sample_rate)

    def _apply_controller(self, design: ControllerDesign, prepared: Any, *, retune: bool) -> None:
        self._link_call("name", self.link.load, prepared)

    def _apply_arm(self) -> None:
        self._link_call("trip", self.link.arm)
        self._mark()

    def _apply_disarm(self) -> None:
        self._link_call("link", self.link.disarm)
        self._mark()

    def _apply_estop(self) -> None:
        try:
            self.link.estop()
        except LinkError:
            log.warning("rig %s: e-stop not acknowledged: the target's own watchdog makes it safe", self.id)
        self._mark()

    # ---- status ------------------------------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        """The common status, with the link (address, alive, counters, the host's latched trip)."""
        status = super().status()
        link = self.link
        status["io"] = {
            **self._io_status(),
            "address": self.rig_file.io.target.address,
            "decimation": self.decimation,
        }
        status["link"] = {
            "alive": link.alive,
            "trip": None if link.trip is None else link.trip.as_dict(),
            **{k: finite(v) for k, v in link.stats.as_dict().items()},
        }
        return status
