"""The rigs of a running service."""

from __future__ import annotations

import time

from fastapi import HTTPException, status

from backend.rigs.config import RigConfig
from backend.rigs.rig import Rig


class RigManager:
    """Owns the rigs: builds them from configuration, starts and stops their loops."""

    def __init__(self, configs: list[RigConfig]) -> None:
        self.rigs = {c.id: Rig(c) for c in configs}

    def start(self) -> None:
        """Start every rig's loop thread, their block schedules spread evenly over a block period."""
        epoch = time.monotonic()
        for i, rig in enumerate(self.rigs.values()):
            rig.start(epoch, phase=i / len(self.rigs))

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
