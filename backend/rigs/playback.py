"""An excitation a live rig's loop plays sample by sample, and what the loop recorded while it played.

The loop thread asks :meth:`Playback.take` for the next block's excitation values (zeros after the
end), runs the block with them (added to the set point, or to the controller's output at the plant
input) and hands back what it ran with :meth:`Playback.record`: the raw set point, the plant's inputs
and the measured position of every sample, at the loop rate, SI units. A playback ends ``completed``
after its last sample, or early (``stopped``, ``tripped``, ``disarmed``); what was recorded is kept.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from simulation.identify.excitation import Signal
from simulation.plants.base import FloatArray

OUTCOMES = ("completed", "stopped", "tripped", "disarmed")


@dataclass
class Playback:
    """One excitation on a rig: ``signal`` from sample ``start`` on, about the set point ``setpoint`` (m)."""

    signal: Signal
    start: int
    setpoint: float
    inputs: int
    played: int = 0
    outcome: str | None = None
    """None while it plays; then one of :data:`OUTCOMES`."""
    reason: str | None = None
    setpoints: FloatArray = field(init=False)
    control: FloatArray = field(init=False)
    measured: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        n = self.signal.values.size
        self.setpoints = np.empty(n)
        self.control = np.empty((n, self.inputs))
        self.measured = np.empty(n)

    @property
    def total(self) -> int:
        """Samples of the whole excitation."""
        return int(self.signal.values.size)

    def take(self, n: int) -> FloatArray:
        """The excitation values of the next ``n`` samples (zero after the end)."""
        out = np.zeros(n)
        if self.outcome is None:
            part = self.signal.values[self.played : self.played + n]
            out[: part.size] = part
        return out

    def record(self, setpoints: FloatArray, control: FloatArray, measured: FloatArray) -> None:
        """The samples the loop ran with the last :meth:`take` (only those it ran: a trip cuts a block)."""
        if self.outcome is not None:
            return
        k = min(setpoints.size, self.total - self.played)
        end = self.played + k
        self.setpoints[self.played : end] = setpoints[:k]
        self.control[self.played : end] = control[:k]
        self.measured[self.played : end] = measured[:k]
        self.played = end
        if self.played == self.total:
            self.outcome = "completed"

    def end(self, outcome: str, reason: str | None = None) -> None:
        """End early (the samples recorded so far are kept)."""
        if self.outcome is None:
            self.outcome, self.reason = outcome, reason

    def summary(self) -> dict[str, Any]:
        """Where it is: start sample, samples played of the total, outcome (JSON-ready)."""
        return {
            "start": self.start,
            "played": self.played,
            "total": self.total,
            "outcome": self.outcome,
            "reason": self.reason,
            "injection": self.signal.params.injection,
        }

    def recorded(self) -> dict[str, Any]:
        """What was recorded: the summary with the set point, plant inputs and measured position of the
        samples played (m; the plant's input units; m)."""
        k = self.played
        return {
            **self.summary(),
            "setpoint": self.setpoints[:k].copy(),
            "control": self.control[:k].copy(),
            "measured": self.measured[:k].copy(),
        }
