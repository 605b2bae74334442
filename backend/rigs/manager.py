"""The rigs of a running service."""

from __future__ import annotations

import asyncio
import gc
import threading
import time

from backend.rigs.build import build_rig
from backend.rigs.config import LiveRigConfig
from backend.rigs.live import LiveRig
from backend.rigs.process import RigProcess


class UnknownRigError(KeyError):
    """No rig of the id asked for (the web layer answers it with a 404)."""

    def __init__(self, rig_id: str) -> None:
        super().__init__(rig_id)
        self.rig_id = rig_id

    def __str__(self) -> str:
        return f"no rig {self.rig_id!r}"


class RigManager:
    """Owns the rigs: builds them from configuration, starts and stops their loops.

    With ``processes`` (the default) every rig runs in a loop process of its own
    (:class:`backend.rigs.process.RigProcess`), which trips after ``watchdog_blocks`` block periods
    without a block (0: never); otherwise its loop is a thread of this process.
    """

    def __init__(
        self,
        configs: list[LiveRigConfig],
        loop_priority: int = 0,
        processes: bool = True,
        watchdog_blocks: int = 0,
    ) -> None:
        self._processes = [RigProcess(c, watchdog_blocks) for c in configs] if processes else []
        self._threads = [] if processes else [build_rig(c) for c in configs]
        rigs: list[LiveRig] = [*self._processes, *self._threads]
        self.rigs = {r.id: r for r in rigs}
        self.loop_priority = loop_priority
        """Real-time priority of the paced loops (0: the normal scheduler)."""

    def start(self) -> None:
        """Start every rig's loop, their block schedules spread evenly over a block period (so that they
        do not wake together), at ``loop_priority``; returns once every loop process has built its rig.
        Call it from the service's event loop, which reads the loop processes' blocks."""
        epoch = time.monotonic()
        for i, process in enumerate(self._processes):
            process.spawn(epoch, i / len(self._processes), self.loop_priority)
        if self._processes:
            loop = asyncio.get_running_loop()  # RuntimeError outside one: the rigs' blocks arrive there
        for process in self._processes:
            process.connect(loop)
        if self._processes:
            gc.freeze()  # this process's heap as built leaves its cyclic collector's scans
            return
        # once every kernel is compiled, the heap built so far (hundreds of thousands of objects) leaves
        # the cyclic collector's scans: a full collection of it would stop every loop for tens of ms
        warmed = threading.Barrier(len(self._threads), action=gc.freeze)
        for i, rig in enumerate(self._threads):
            rig.start(epoch, phase=i / len(self._threads), warmed=warmed, priority=self.loop_priority)

    def stop(self) -> None:
        """Stop every loop; outputs stay safe."""
        for rig in self.rigs.values():
            rig.stop()

    def get(self, rig_id: str) -> LiveRig:
        """The rig ``rig_id``; :class:`UnknownRigError` if there is none."""
        try:
            return self.rigs[rig_id]
        except KeyError:
            raise UnknownRigError(rig_id) from None
