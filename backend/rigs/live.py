"""What the service's parts (routes, stream, recorder, experiments, 3D view) use of a live rig.

Two things provide it: :class:`backend.rigs.rig.Rig`, whose loop is a thread of the calling process,
and :class:`backend.rigs.process.RigProcess`, whose rig runs in a process of its own.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable
from typing import Any, Protocol

from backend.rigs.commands import Exclusive
from backend.rigs.config import LiveRigConfig
from backend.rigs.rig import BlockData, Capture
from backend.rigs.triggers import TriggerConfig
from simulation.catalog import PlantSpec
from simulation.identify.excitation import Signal
from simulation.plants.base import PlantModel


class LiveRig(Protocol):
    """A live rig: its description, the state a caller reads, its commands and its blocks."""

    @property
    def config(self) -> LiveRigConfig: ...
    @property
    def id(self) -> str: ...
    @property
    def rate(self) -> float:
        """Sample rate, Hz."""

    @property
    def block_samples(self) -> int: ...
    @property
    def channels(self) -> tuple[str, ...]: ...
    @property
    def plant(self) -> PlantModel:
        """The plant model, with its current parameters."""

    @property
    def design_model(self) -> PlantSpec:
        """The plant model the rig's controllers are designed from (:meth:`set_design_model`)."""

    @property
    def samples(self) -> int:
        """Index of the next sample."""

    @property
    def setpoint(self) -> float:
        """The set point, m."""

    @property
    def armed(self) -> bool: ...
    @property
    def trip(self) -> dict[str, Any] | None:
        """The latched trip, None when clear."""

    @property
    def previous_params(self) -> dict[str, Any] | None: ...
    @property
    def captures(self) -> Iterable[Capture]: ...
    @property
    def ready(self) -> threading.Event:
        """Set once the loop runs paced."""

    @property
    def running(self) -> bool: ...
    @property
    def answering(self) -> bool:
        """False while the loop does not answer (a loop process the watchdog found silent)."""

    @property
    def restarts(self) -> int:
        """Times the loop was restarted after its process died."""

    @property
    def exclusive(self) -> Exclusive:
        """Which experiment holds the rig (every command is checked against it)."""

    def subscribe(self, callback: Callable[[BlockData], None]) -> Callable[[], None]: ...
    def announce(self, event_type: str, **fields: Any) -> None: ...
    def capture(self, capture_id: int) -> Capture: ...
    def status(self) -> dict[str, Any]: ...
    def set_setpoint(self, position: float, who: str) -> dict[str, Any]: ...
    def trigger(self, who: str) -> dict[str, Any]: ...
    def set_trigger(self, config: TriggerConfig | None, who: str) -> dict[str, Any]: ...
    def set_controller(
        self, name: str, params: dict[str, Any], who: str, force: bool = False, *, restore: bool = False
    ) -> dict[str, Any]: ...
    def patch_params(self, params: dict[str, Any], who: str, force: bool = False) -> dict[str, Any]: ...
    def set_design_model(self, params: dict[str, Any], who: str, force: bool = False) -> dict[str, Any]: ...
    def undo_params(self, who: str) -> dict[str, Any]: ...
    def redo_params(self, who: str) -> dict[str, Any]: ...
    def arm(self, who: str, force: bool = False) -> dict[str, Any]: ...
    def disarm(self, who: str) -> dict[str, Any]: ...
    def estop(self, who: str) -> dict[str, Any]: ...
    def inject_fault(self, kind: str, duration: float, who: str) -> dict[str, Any]: ...
    def set_disturbance(self, changes: dict[str, Any], who: str) -> dict[str, Any]: ...
    def set_time_scale(self, scale: float, who: str) -> dict[str, Any]: ...
    def reset_stats(self, who: str) -> dict[str, Any]: ...
    def excite(self, excitation: Signal, who: str) -> dict[str, Any]: ...
    def stop_excitation(self, who: str) -> dict[str, Any]: ...
    def excitation_record(self) -> dict[str, Any]: ...
    def stop(self) -> None: ...
