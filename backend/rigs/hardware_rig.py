"""What the service's rigs of the hardware layer share: a rig file, its plant model and default
controller, interlock trips reported with their cause, an e-stop that acts at once, and the refusal of
simulation-only commands (faults, disturbances, time scale: HTTP 409 naming the field)."""

from __future__ import annotations

from typing import Any

from backend.rigs.config import HardwareRigConfig
from backend.rigs.rig import CommandError, Rig
from hardware.build import channel_map, resolve_rig
from hardware.interlocks import ArmRefusedError, Trip


class HardwareRig(Rig):
    """A rig of the hardware layer at ``rate`` Hz (see the module docstring)."""

    config: HardwareRigConfig

    def __init__(self, config: HardwareRigConfig, rate: float) -> None:
        rig = config.rig
        plant, design = resolve_rig(rig)
        super().__init__(config, plant, rig.plant, design, rate)
        self.rig_file = rig
        self.channel_map = channel_map(rig)
        self.simulated = rig.io.kind == "simulated"

    def _latch(self, trip: Trip, sample: int) -> None:
        """Latch an interlock or link trip (any thread), with its cause, channel and value."""
        d = trip.as_dict()
        self._trip(trip.detail, sample, cause=d["cause"], channel=d["channel"], value=d["value"])

    @staticmethod
    def _refused(e: ArmRefusedError) -> CommandError:
        cause = e.cause.name.lower()
        return CommandError(
            "trip", f"arm refused while the cause persists: {cause}: {e.detail}", kind="conflict", cause=cause
        )

    def estop(self, who: str) -> dict[str, Any]:
        """Emergency stop at once, from the caller's thread (the safe outputs do not wait for the next
        block), latched until an explicit arm."""
        old = self.armed
        self._apply_estop()
        if self.trip is None:
            self._trip("emergency stop", self.samples, cause="estop")
        return self._submit(lambda: self._accepted("estop", who, old, False))

    def _simulation_only(self, field: str, what: str) -> CommandError:
        io = "the simulated stage" if self.simulated else f"real I/O ({self.rig_file.io.kind})"
        return CommandError(
            field,
            f"{what} only on rigs of the simulation library; {self.id} runs the rig file "
            f"{self.config.file} of the hardware layer on {io}",
            kind="conflict",
        )

    def inject_fault(self, kind: str, duration: float, who: str) -> dict[str, Any]:
        """Refused: faults are injected into the simulation library's rigs only."""
        raise self._simulation_only("kind", "faults are injected")

    def set_disturbance(self, changes: dict[str, Any], who: str) -> dict[str, Any]:
        """Refused: the plant of a hardware rig is not the service's to change."""
        raise self._simulation_only(next(iter(changes), "plant"), "disturbances are changed")

    def set_time_scale(self, scale: float, who: str) -> dict[str, Any]:
        """Refused: a hardware rig runs in real time."""
        raise self._simulation_only("time_scale", "time runs slower")

    def _io_status(self) -> dict[str, Any]:
        rig = self.rig_file
        return {"kind": rig.io.kind, "file": self.config.file, "rate": rig.sample_rate}
