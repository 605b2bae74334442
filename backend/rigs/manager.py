"""The rigs of a running service."""

from __future__ import annotations

import gc
import threading
import time

from fastapi import HTTPException, status

from backend.rigs.config import HardwareRigConfig, LiveRigConfig, RigConfig
from backend.rigs.rig import Rig
from backend.rigs.simulated import SimulatedRig
from backend.rigs.station_rig import StationRig
from backend.rigs.target_rig import TargetRig


def build_rig(config: LiveRigConfig) -> Rig:
    """The live rig a configuration entry describes: simulated, a Station, or a target."""
    if isinstance(config, RigConfig):
        return SimulatedRig(config)
    assert isinstance(config, HardwareRigConfig)
    return TargetRig(config) if config.io_kind == "target" else StationRig(config)


class RigManager:
    """Owns the rigs: builds them from configuration, starts and stops their loops."""

    def __init__(self, configs: list[LiveRigConfig], loop_priority: int = 0) -> None:
        self.rigs = {c.id: build_rig(c) for c in configs}
        self.loop_priority = loop_priority
        """Real-time priority of the paced loops (0: the normal scheduler)."""

    def start(self) -> None:
        """Start every rig's loop thread, their block schedules spread evenly over a block period, paced
        once every rig has compiled its kernels, at ``loop_priority``."""
        epoch = time.monotonic()
        # once every kernel is compiled, the heap built so far (hundreds of thousands of objects) leaves
        # the cyclic collector's scans: a full collection of it would stop every loop for tens of ms
        warmed = threading.Barrier(len(self.rigs), action=gc.freeze)
        for i, rig in enumerate(self.rigs.values()):
            rig.start(epoch, phase=i / len(self.rigs), warmed=warmed, priority=self.loop_priority)

    def stop(self) -> None:
        """Stop every loop; outputs stay safe."""
        for rig in self.rigs.values():
            rig.stop()

    def get(self, rig_id: str) -> Rig:
        """The rig ``rig_id`` or a 404."""
        try:
            return self.rigs[rig_id]
        except KeyError:
            raise HTTPException(status.HTTP_404_NOT_FOUND, f"no rig {rig_id!r}") from None
