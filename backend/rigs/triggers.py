"""A rig's channel trigger, as an oscilloscope's: a level crossing on any channel fires a capture.

:class:`TriggerConfig` says what fires it: the ``channel`` (any of the rig's), the ``level`` (in that
channel's unit), the ``edge`` (rising: from below the level to at or above it; falling: from above to
at or below; either), the window (``pre`` s before and ``post`` s from the trigger sample) and the
``mode``: ``single`` fires once and then waits to be configured again; ``normal`` fires on every
crossing at least a window (plus ``holdoff``) after the last; ``auto`` also fires ``auto_timeout`` s
after the last firing (or the start) without a crossing. A crossing is only taken once ``pre`` s of
samples exist since the trigger was set, so each window is whole.

:class:`Trigger` runs it in the loop thread: :meth:`Trigger.push` takes each block (vectorised numpy,
a few microseconds per block) and returns the windows that are complete.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from backend.rigs.ring import SampleRing
from simulation.params import Params, quantity

WINDOW_MAX = 2.0
"""s: the longest trigger window (``pre + post``) a rig's trigger ring holds: a firing copies the window
and sends it to the service from the loop thread (docs/recorder.md: about 1 ms per s of a 10 kHz rig's
window); longer stretches are what recordings are for."""

Edge = Literal["rising", "falling", "either"]
Mode = Literal["single", "normal", "auto"]


class TriggerConfig(Params):
    """A channel trigger: which channel crosses which level in which direction, the window, the mode."""

    channel: str = quantity(
        ..., "", "The channel watched: any of the rig's channels (its status lists them)", max_length=64
    )
    level: float = quantity(..., "channel", "Level, in the channel's unit (m for positions and errors)")
    edge: Edge = quantity("rising", "", "rising, falling or either")
    pre: float = quantity(0.01, "s", "Window before the trigger sample", ge=0.0, le=WINDOW_MAX)
    post: float = quantity(0.05, "s", "Window from the trigger sample on", gt=0.0, le=WINDOW_MAX)
    mode: Mode = quantity(
        "normal", "", "single (fires once), normal (every crossing), auto (also on timeout)"
    )
    holdoff: float = quantity(
        0.0, "s", "Wait after a window's end before the next crossing", ge=0.0, le=3600.0
    )
    auto_timeout: float = quantity(
        0.5, "s", "auto mode: fire this long after the last firing without a crossing", gt=0.0, le=3600.0
    )


@dataclass(frozen=True)
class Fired:
    """A complete triggered window: the trigger sample, its first sample, samples x channels, why."""

    trigger: int
    start: int
    data: NDArray[np.float64]
    cause: Literal["level", "timeout"]
    number: int
    """1 for the trigger's first firing, then 2, ..."""


class Trigger:
    """A :class:`TriggerConfig` at work on a rig of ``channels`` at ``rate`` Hz in blocks of ``block``
    samples (at most), set at sample ``since``."""

    def __init__(
        self, config: TriggerConfig, channels: tuple[str, ...], rate: float, block: int, since: int
    ) -> None:
        self.config = config
        self._column = channels.index(config.channel)
        self._pre = round(config.pre * rate)
        self._post = max(1, round(config.post * rate))
        self._holdoff = round(config.holdoff * rate)
        self._timeout = max(1, round(config.auto_timeout * rate))
        self._ring = SampleRing(self._pre + self._post + 2 * block, len(channels))
        self.since = since
        self._ready = since + self._pre  # the first sample that may trigger (a whole pre-trigger window)
        self._last = np.nan  # the channel's value before the next block
        self._pending: list[tuple[int, Literal["level", "timeout"]]] = []
        self._auto_from = since
        self.fired = 0
        self.last_trigger: int | None = None
        self.done = False
        """True once a single trigger has fired (it waits to be configured again)."""

    def push(self, first: int, data: NDArray[np.float64]) -> list[Fired]:
        """Take the block of samples ``first, first + 1, ...`` (samples x channels); the windows it
        completes, oldest first."""
        n = data.shape[0]
        if n == 0:
            return []
        self._ring.push(first, data)
        if not self.done:
            self._detect(first, data[:, self._column])
        out: list[Fired] = []
        end = first + n
        while self._pending and self._pending[0][0] + self._post <= end:
            trigger, cause = self._pending.pop(0)
            start, window = self._ring.window(trigger - self._pre, trigger + self._post)
            self.fired += 1
            out.append(Fired(trigger, start, window, cause, self.fired))
        return out

    def _detect(self, first: int, x: NDArray[np.float64]) -> None:
        level = self.config.level
        before = np.empty(x.size)
        before[0] = self._last
        before[1:] = x[:-1]
        self._last = float(x[-1])
        edge = self.config.edge
        rising = (before < level) & (x >= level)
        falling = (before > level) & (x <= level)
        hits = first + np.flatnonzero(
            rising if edge == "rising" else falling if edge == "falling" else rising | falling
        )
        end = first + x.size
        while True:
            candidates = hits[hits >= self._ready]
            level_at = int(candidates[0]) if candidates.size else None
            timeout_at = None
            if self.config.mode == "auto":
                due = max(self._auto_from + self._timeout, self._ready, first)
                timeout_at = due if due < end else None
            if level_at is None and timeout_at is None:
                return
            if timeout_at is not None and (level_at is None or timeout_at < level_at):
                self._fire(timeout_at, "timeout")
            else:
                assert level_at is not None
                self._fire(level_at, "level")
            if self.done:
                return

    def _fire(self, sample: int, cause: Literal["level", "timeout"]) -> None:
        self._pending.append((sample, cause))
        self.last_trigger = sample
        self._ready = sample + self._pre + self._post + self._holdoff  # the hold-off: a whole window at least
        self._auto_from = sample
        if self.config.mode == "single":
            self.done = True

    def status(self) -> dict[str, Any]:
        """The configuration and where it is: ``state`` (waiting, or done: a single trigger that fired),
        firings so far, the last trigger sample, since which sample it runs (JSON-ready)."""
        return {
            **self.config.model_dump(mode="json"),
            "state": "done" if self.done else "waiting",
            "fired": self.fired,
            "last_trigger": self.last_trigger,
            "since": self.since,
        }
