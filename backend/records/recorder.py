"""The recorder: every accepted command into the audit log, every capture into the captures table.

Rigs call :meth:`Recorder._on_block` from the threads that publish their blocks; it only looks at the
block's events and puts them on a queue (never blocking: the queue is unbounded and holds only events,
not the sample stream). A writer thread drains the queue and commits what it found in one transaction,
so the loop never waits on the database.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable, Iterable
from datetime import datetime
from typing import Any

from backend.records.models import AuditRow, CaptureRow, utcnow
from backend.records.store import Store, jsonable
from backend.records.traces import encode_trace
from backend.rigs.live import LiveRig
from backend.rigs.rig import CHANNELS, INTERNALS, BlockData, Capture
from simulation.loop import internal_units

log = logging.getLogger(__name__)


def channel_units(
    channels: Iterable[str], input_names: Iterable[str], input_units: Iterable[str]
) -> list[str]:
    """The unit of each rig channel: m for positions and errors, the plant's input units for controls,
    m s for the integrators and the first input's unit for the controller's outputs (:data:`INTERNALS`)."""
    units = list(input_units)
    by_name = {f"control_{name}": unit for name, unit in zip(input_names, units, strict=True)}
    by_name |= dict(zip(INTERNALS, internal_units(units[0]), strict=True))
    return ["m" if c in CHANNELS else by_name.get(c, "") for c in channels]


def rig_units(rig: LiveRig, channels: Iterable[str]) -> list[str]:
    """:func:`channel_units` for a rig's plant."""
    return channel_units(channels, rig.plant.inputs, rig.plant.input_units)


class Recorder:
    """Subscribes to rigs and writes their commands and captures to the store from its own thread."""

    def __init__(self, store: Store, rigs: Iterable[LiveRig]) -> None:
        self.store = store
        self.rigs = {rig.id: rig for rig in rigs}
        self._queue: queue.Queue[tuple[str, Any, datetime] | None] = queue.Queue()
        self._unsubscribe: list[Callable[[], None]] = []
        self._thread: threading.Thread | None = None
        self.written = {"audit": 0, "captures": 0}
        self.errors = 0

    def start(self) -> None:
        """Subscribe to every rig and start the writer thread."""
        self._thread = threading.Thread(target=self._write, name="records-writer", daemon=True)
        self._thread.start()
        self._unsubscribe = [rig.subscribe(self._on_block) for rig in self.rigs.values()]

    def stop(self, timeout: float = 10.0) -> None:
        """Unsubscribe, write what is queued and stop the writer."""
        for unsubscribe in self._unsubscribe:
            unsubscribe()
        self._unsubscribe = []
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join(timeout)
            self._thread = None

    def flush(self, timeout: float = 10.0) -> bool:
        """Wait until everything queued so far is committed; False on timeout."""
        done = threading.Event()
        self._queue.put(("flush", done, utcnow()))
        return done.wait(timeout)

    @property
    def pending(self) -> int:
        """Events queued and not yet written."""
        return self._queue.qsize()

    # ---- the rig's publishing thread: look, copy references, queue; nothing else ----------------

    def _on_block(self, block: BlockData) -> None:
        if not block.events:
            return
        now = utcnow()
        for event in block.events:
            kind = event.get("type")
            if kind == "command":
                self._queue.put_nowait(("audit", (block.rig, event), now))
            elif kind == "capture":
                rig = self.rigs.get(block.rig)
                try:
                    capture = rig.capture(int(event["id"])) if rig is not None else None
                except KeyError:
                    capture = None
                if capture is not None:
                    self._queue.put_nowait(("capture", capture, now))

    # ---- writer thread -----------------------------------------------------------------------------

    def _write(self) -> None:
        running = True
        while running:
            batch = [self._queue.get()]
            while True:
                try:
                    batch.append(self._queue.get_nowait())
                except queue.Empty:
                    break
            rows: list[AuditRow | CaptureRow] = []
            flushes: list[threading.Event] = []
            for item in batch:
                if item is None:
                    running = False
                elif item[0] == "flush":
                    flushes.append(item[1])
                else:
                    try:
                        rows.append(self._row(*item))
                    except Exception:
                        self.errors += 1
                        log.exception("records: cannot convert %s event", item[0])
            if rows:
                try:
                    self.store.add_all(rows)
                except Exception:
                    self.errors += 1
                    log.exception("records: cannot write %d rows", len(rows))
                else:
                    for row in rows:
                        self.written["audit" if isinstance(row, AuditRow) else "captures"] += 1
            for done in flushes:
                done.set()

    def _row(self, kind: str, payload: Any, wall_time: datetime) -> AuditRow | CaptureRow:
        if kind == "audit":
            rig_id, event = payload
            return AuditRow(
                rig=rig_id,
                who=str(event.get("who", "")),
                command=str(event.get("command", "")),
                old_value=jsonable(event.get("old")),
                new_value=jsonable(event.get("new")),
                sample=int(event.get("sample", 0)),
                rig_time=float(event.get("time", 0.0)),
                wall_time=wall_time,
                forced=bool(event.get("forced", False)),
            )
        capture: Capture = payload
        rig = self.rigs[capture.rig]
        return CaptureRow(
            rig=capture.rig,
            rig_capture=capture.id,
            trigger_sample=capture.trigger,
            start_sample=capture.start,
            sample_rate=capture.sample_rate,
            samples=int(capture.data.shape[0]),
            channels=list(capture.channels),
            units=rig_units(rig, capture.channels),
            setpoint=capture.setpoint,
            initial=capture.initial,
            metrics=jsonable(capture.metrics),
            controller=jsonable(capture.controller),
            trace=encode_trace(capture.data),
            wall_time=wall_time,
            source=capture.source,
            trigger_config=jsonable(capture.trigger_config),
        )
