"""Long recordings of a live rig at the full loop rate, streamed to Parquet (docs/recorder.md).

A :class:`Recording` subscribes to a rig's blocks: its callback (the thread that publishes the blocks:
the loop thread, or the service's event loop for a rig in a loop process) only takes the chosen
columns and queues them; its writer thread gathers ``part_duration`` s of samples and writes them as
one Parquet file, ``part-NNNNNN.parquet``, in the recording's folder (to a temporary name, then
renamed: a part is whole or absent). The folder is a Parquet dataset (``pyarrow.parquet.read_table``
reads it whole, while the recording runs and after a crash); every part is complete, so a crash loses
at most the part being gathered. Columns: ``sample`` (int64, the rig's sample index), ``t`` (s since
the rig's start) and one float64 column per channel, each field's metadata holding its ``unit``.

Every part's key-value metadata holds ``stagelab.recording`` (JSON: :data:`METADATA_KEYS`) and
``stagelab.part`` (its first sample, samples, and the gaps and events so far). The samples are
consecutive unless the service lost some (a loop process whose service did not read for minutes
sends blocks without samples; a restarted loop process counts its samples from 0 again): each lost
range is a gap ``[first, stop)`` in the metadata, the status and the database row, never silent. A trip
does not end a recording: it is one of its events.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import os
import queue
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray
from pydantic import Field

from backend.records.export import csv_header
from backend.records.models import RecordingRow, utcnow
from backend.records.recorder import rig_units
from backend.records.store import Store, Trace, jsonable
from backend.rigs.commands import CommandError
from backend.rigs.live import LiveRig
from backend.rigs.rig import BlockData
from simulation.params import Params, quantity

METADATA_KEY = b"stagelab.recording"
MAT_SAMPLES = 3_000_000
"""Samples a recording's .mat export holds at most (5 min at 10 kHz; built in memory): a longer one
offers no .mat link."""
PART_KEY = b"stagelab.part"
METADATA_KEYS = (
    "id",
    "rig",
    "who",
    "created",
    "sample_rate",
    "channels",
    "units",
    "rig_config",
    "plant",
    "plant_params",
    "controller",
    "spec",
)
"""What ``stagelab.recording`` holds: the recording's id, rig, operator and UTC start; the sample rate
(Hz), the channels and their units; the rig's configuration, plant name and parameters, controller
(name, params) at the start; the recording as asked."""
RECORDED_EVENTS = frozenset(
    {"trip", "armed", "disarmed", "controller_switched", "parameters_changed", "loop_answering"}
)
"""The rig events a recording keeps (with the sample they happened at)."""

log = logging.getLogger(__name__)


class RecordingSpec(Params):
    """A recording to start: which channels, how long at most, how large at most, how often a part."""

    channels: list[str] | None = Field(
        None, description="Channels to record (default: every channel of the rig)", max_length=64
    )
    max_duration: float = quantity(600.0, "s", "Stop after this much rig time", gt=0.0, le=86400.0)
    max_bytes: int = quantity(
        2_000_000_000, "B", "Stop once the parts hold this many bytes (checked after each part)", gt=0
    )
    part_duration: float = quantity(
        1.0, "s", "Rig time per Parquet part (what a crash may lose)", gt=0.0, le=60.0
    )


class Recording:
    """One recording of ``rig`` under way (see the module docstring); its row is ``row``."""

    def __init__(self, store: Store, rig: LiveRig, row: RecordingRow, spec: RecordingSpec) -> None:
        self.store = store
        self.rig = rig
        self.row = row
        self.spec = spec
        self.folder = Path(row.path)
        self._layout: tuple[tuple[str, ...], list[int] | None] = ((), None)
        """The channels of the blocks last seen, and where the recorded ones are in them (None: one is
        missing). The channels are found by name in every block: a rig whose channels change while it
        records (a controller with other internals) keeps each in its column."""
        self.rate = row.sample_rate
        self._max_samples = max(1, round(spec.max_duration * self.rate))
        self._part_samples = max(1, round(spec.part_duration * self.rate))
        self._queue: queue.SimpleQueue[tuple[int, NDArray[np.float64], list[dict[str, Any]]] | str] = (
            queue.SimpleQueue()
        )
        self._schema = pa.schema(
            [
                pa.field("sample", pa.int64(), metadata={"unit": ""}),
                pa.field("t", pa.float64(), metadata={"unit": "s"}),
                *(
                    pa.field(c, pa.float64(), metadata={"unit": u})
                    for c, u in zip(row.channels, row.units, strict=True)
                ),
            ],
            metadata={METADATA_KEY: json.dumps(row.metadata_)},
        )
        self.start_sample: int | None = None
        self.samples = 0
        self.parts = 0
        self.size_bytes = 0
        self.gaps: list[list[int]] = []
        self.events: list[dict[str, Any]] = []
        self.status = "running"
        self.message: str | None = None
        self._expected: int | None = None
        self._stop_reason: str | None = None
        self._buffer: list[tuple[int, NDArray[np.float64]]] = []
        self._buffered = 0
        self.done = threading.Event()
        self._unsubscribe: Callable[[], None] = lambda: None
        self._thread = threading.Thread(target=self._write, name=f"recording-{row.id}", daemon=True)

    def start(self) -> None:
        """Create the folder (its owner's only, as the records database), start the writer and
        subscribe (from the next block on)."""
        self.folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        self._thread.start()
        self._unsubscribe = self.rig.subscribe(self._on_block)

    def stop(self, reason: str) -> None:
        """End the recording after the blocks queued so far (``reason`` becomes its message)."""
        self._unsubscribe()
        self._queue.put(reason)

    # ---- the publishing thread: take the columns, queue them --------------------------------------

    def _on_block(self, block: BlockData) -> None:
        events = [e for e in block.events if e.get("type") in RECORDED_EVENTS]
        if block.channels != self._layout[0]:
            names = block.channels
            found = [names.index(c) if c in names else -1 for c in self.row.channels]
            self._layout = (names, None if -1 in found else found)
            if -1 in found:
                events.append({"type": "channels_missing", "sample": block.first, "channels": list(names)})
        self._queue.put((block.first, self._columns(block), events))

    def _columns(self, block: BlockData) -> NDArray[np.float64]:
        """The recorded channels of ``block``, found by name (NaN for one the block lacks)."""
        columns = self._layout[1]
        if columns is not None:
            return block.data[:, columns]
        out = np.full((block.data.shape[0], len(self.row.channels)), np.nan)
        for i, c in enumerate(self.row.channels):
            if c in block.channels:
                out[:, i] = block.data[:, block.channels.index(c)]
        return out

    # ---- the writer thread ---------------------------------------------------------------------------

    def _write(self) -> None:
        try:
            while True:
                item = self._queue.get()
                if isinstance(item, str):
                    self._end("completed", item)
                    return
                self._take(*item)
                if self._stop_reason is not None:
                    self._unsubscribe()
                    self._end("completed", self._stop_reason)
                    self.rig.announce(
                        "command", **self.command_record("record_stop", f"service ({self._stop_reason})")
                    )
                    return
        except Exception as e:
            log.exception("recording %d failed", self.row.id)
            self._unsubscribe()
            with contextlib.suppress(Exception):
                self._end("failed", f"{type(e).__name__}: {e}")
            self.done.set()

    def _take(self, first: int, data: NDArray[np.float64], events: list[dict[str, Any]]) -> None:
        for event in events:
            self.events.append(jsonable(event))
        n = data.shape[0]
        if self._expected is not None and first != self._expected and (n or first > self._expected):
            self.gaps.append([self._expected, first])  # first < expected: a restarted loop's count
        if n == 0:  # a block without samples: the loop's heartbeat, or samples the service lost
            if self._expected is not None and first > self._expected:
                self._expected = first
            return
        if self.start_sample is None:
            self.start_sample = first
        room = self._max_samples - self.samples - self._buffered
        if n >= room:
            data, n = data[:room], room
            self._stop_reason = "max_duration"
        self._buffer.append((first, data))
        self._buffered += n
        self._expected = first + n
        if self._buffered >= self._part_samples or self._stop_reason is not None:
            self._flush()

    def _flush(self) -> None:
        if not self._buffered:
            return
        sample = np.concatenate([np.arange(f, f + d.shape[0], dtype=np.int64) for f, d in self._buffer])
        data = np.concatenate([d for _, d in self._buffer])
        self._buffer, self._buffered = [], 0
        part = {
            "first_sample": int(sample[0]),
            "samples": int(sample.size),
            "gaps": self.gaps,
            "events": self.events,
        }
        schema = self._schema.with_metadata({**self._schema.metadata, PART_KEY: json.dumps(part)})
        arrays = [
            pa.array(sample),
            pa.array(sample / self.rate),
            *(pa.array(data[:, i]) for i in range(data.shape[1])),
        ]
        path = self.folder / f"part-{self.parts:06d}.parquet"
        partial = path.with_suffix(".partial")
        pq.write_table(pa.Table.from_arrays(arrays, schema=schema), partial)
        os.replace(partial, path)
        self.parts += 1
        self.samples += int(sample.size)
        self.size_bytes += path.stat().st_size
        if self.size_bytes >= self.spec.max_bytes and self._stop_reason is None:
            self._stop_reason = "max_bytes"
        self.store.update_recording(self.row.id, **self.counts())

    def _end(self, status: str, message: str) -> None:
        if status == "completed":
            self._flush()
        self.status, self.message = status, message
        self.store.update_recording(
            self.row.id, status=status, message=message, finished=utcnow(), **self.counts()
        )
        self.done.set()

    def counts(self) -> dict[str, Any]:
        """Where it is: its first sample, samples and parts written, their bytes, its gaps and events."""
        return {
            "start_sample": self.start_sample,
            "samples": self.samples,
            "parts": self.parts,
            "size_bytes": self.size_bytes,
            "gaps": self.gaps,
            "events": self.events,
        }

    def command_record(self, command: str, who: str) -> dict[str, Any]:
        """The audit record of starting (``record``) or ending (``record_stop``) it, as a rig command's."""
        samples = self.rig.samples
        new = {"recording": self.row.id, "samples": self.samples, "gaps": len(self.gaps)}
        return {
            "command": command,
            "who": who,
            "old": None,
            "new": new,
            "sample": samples,
            "time": samples / self.rate,
        }


class RecordingManager:
    """The recordings of a service: at most one under way per rig, written under ``folder``."""

    def __init__(self, store: Store, rigs: dict[str, LiveRig], folder: Path) -> None:
        self.store = store
        self.rigs = rigs
        self.folder = folder
        self.active: dict[int, Recording] = {}
        self._lock = threading.Lock()

    def start(self, rig: LiveRig, spec: RecordingSpec, who: str) -> RecordingRow:
        """Start recording ``rig``; CommandError names ``channels.<i>`` for a channel the rig lacks and
        ``recording`` (conflict) while one is under way on it."""
        channels = list(rig.channels) if spec.channels is None else list(spec.channels)
        for i, channel in enumerate(channels):
            if channel not in rig.channels:
                raise CommandError(
                    f"channels.{i}", f"the rig has no channel {channel!r}: {', '.join(rig.channels)}"
                )
        if not channels:
            raise CommandError("channels", "name at least one channel (or leave it out: every channel)")
        if len(set(channels)) != len(channels):
            raise CommandError("channels", "each channel at most once")
        status = rig.status()
        created = utcnow()
        with self._lock:
            if any(r.rig is rig and not r.done.is_set() for r in self.active.values()):
                raise CommandError("recording", f"rig {rig.id} is already recording", kind="conflict")
            row = RecordingRow(
                rig=rig.id,
                who=who,
                spec=spec.model_dump(mode="json"),
                status="running",
                created=created,
                path="",
                sample_rate=rig.rate,
                channels=channels,
                units=rig_units(rig, channels),
                metadata_={},
            )
            self.store.add_recording(row)
            row.path = str(self.folder / f"recording-{row.id:06d}")
            row.metadata_ = jsonable(
                {
                    "id": row.id,
                    "rig": rig.id,
                    "who": who,
                    "created": created.isoformat(),
                    "sample_rate": rig.rate,
                    "channels": channels,
                    "units": row.units,
                    "rig_config": rig.config.model_dump(mode="json"),
                    "plant": status.get("plant"),
                    "plant_params": status.get("plant_params"),
                    "controller": status.get("controller"),
                    "spec": row.spec,
                }
            )
            self.store.update_recording(row.id, path=row.path, metadata_=row.metadata_)
            recording = Recording(self.store, rig, row, spec)
            self.active = {k: r for k, r in self.active.items() if not r.done.is_set()}
            self.active[row.id] = recording
        recording.start()
        rig.announce("command", **recording.command_record("record", who))
        return row

    def stop(self, recording_id: int, who: str, timeout: float = 30.0) -> None:
        """End a recording under way (its last part is written before this returns); CommandError names
        ``recording`` (conflict) when it is not under way."""
        recording = self.active.get(recording_id)
        if recording is None or recording.done.is_set():
            raise CommandError("recording", f"recording {recording_id} is not under way", kind="conflict")
        recording.stop(f"stopped by {who}")
        recording.done.wait(timeout)
        recording.rig.announce("command", **recording.command_record("record_stop", who))

    def stop_all(self) -> None:
        """The service stops: end every recording (its parts are complete)."""
        for recording in list(self.active.values()):
            if not recording.done.is_set():
                recording.stop("the service stopped")
                recording.done.wait(30.0)


def part_files(folder: Path) -> list[Path]:
    """A recording's complete parts, in order."""
    return sorted(folder.glob("part-*.parquet"))


def read_recording(folder: Path) -> pa.Table:
    """Every complete part of a recording as one table (its schema's metadata: the first part's)."""
    parts = part_files(folder)
    if not parts:
        raise FileNotFoundError(f"no part in {folder}")
    return pa.concat_tables([pq.read_table(p) for p in parts])


def merge_parquet(row: RecordingRow, out: Path) -> None:
    """Write a recording's parts to one Parquet file ``out`` (one row group per part), its metadata the
    recording's with ``stagelab.status``: the row's status, message, samples and gaps and events."""
    parts = part_files(Path(row.path))
    schema = pq.read_schema(parts[0])
    final = {
        "status": row.status,
        "message": row.message,
        "samples": row.samples,
        "gaps": row.gaps,
        "events": row.events,
    }
    metadata = {k: v for k, v in (schema.metadata or {}).items() if k != PART_KEY}
    schema = schema.with_metadata({**metadata, b"stagelab.status": json.dumps(jsonable(final))})
    with pq.ParquetWriter(out, schema) as writer:
        for part in parts:
            writer.write_table(pq.read_table(part).cast(schema))


def recording_csv_lines(row: RecordingRow) -> Iterator[str]:
    """A recording as CSV, part after part (the whole never in memory): the header of
    :func:`backend.records.export.trace_csv` with ``sample`` (the rig's index) first, ``t`` counting
    from the first sample recorded, 9 significant digits."""
    yield csv_header(["sample", *row.channels], ["", *row.units])
    done = 0
    formats = ["%.9g", "%d", *("%.9g" for _ in row.channels)]
    for part in part_files(Path(row.path)):
        table = pq.read_table(part)
        n = table.num_rows
        t = (np.arange(n) + done) / row.sample_rate
        columns = [t, table.column("sample").to_numpy(), *(table.column(c).to_numpy() for c in row.channels)]
        out = io.StringIO()
        np.savetxt(out, np.column_stack(columns), fmt=formats, delimiter=",")
        yield out.getvalue()
        done += n


def recording_trace(row: RecordingRow) -> Trace:
    """A recording's samples as a :class:`Trace` for the CSV and .mat exports: ``t`` counts from its first
    sample; the first column, ``sample``, is the rig's sample index (where a gap shows)."""
    table = read_recording(Path(row.path))
    sample = table.column("sample").to_numpy()
    data = np.column_stack([sample.astype(np.float64), *(table.column(c).to_numpy() for c in row.channels)])
    first = int(sample[0])
    keep = ("who", "created", "rig_config", "plant", "plant_params", "controller", "spec")
    metadata = {
        **{k: row.metadata_.get(k) for k in keep},
        "status": row.status,
        "message": row.message,
        "gaps": row.gaps,
        "events": row.events,
    }
    channels, units = ["sample", *row.channels], ["", *row.units]
    return Trace("recording", row.id, row.rig, row.sample_rate, first, first, channels, units, data, metadata)


def recording_summary(row: RecordingRow, active: Recording | None) -> dict[str, Any]:
    """A recording's row as the API answers it (the live counts of one under way)."""
    live = active is not None and not active.done.is_set()
    counts = active.counts() if live and active is not None else {}
    samples = counts.get("samples", row.samples)
    return {
        "id": row.id,
        "rig": row.rig,
        "who": row.who,
        "status": row.status,
        "message": row.message,
        "created": row.created,
        "finished": row.finished,
        "sample_rate": row.sample_rate,
        "channels": list(row.channels),
        "units": list(row.units),
        "start_sample": counts.get("start_sample", row.start_sample),
        "samples": samples,
        "duration": samples / row.sample_rate,
        "parts": counts.get("parts", row.parts),
        "size_bytes": counts.get("size_bytes", row.size_bytes),
        "gaps": counts.get("gaps", row.gaps or []),
        "lost_samples": sum(b - a for a, b in counts.get("gaps", row.gaps or []) if b > a),
        "events": counts.get("events", row.events or []),
        "metadata": row.metadata_,
        "spec": row.spec,
        "links": {
            "self": f"/api/recordings/{row.id}",
            "parquet": f"/api/recordings/{row.id}/data.parquet",
            "csv": f"/api/recordings/{row.id}/data.csv",
            **({"mat": f"/api/recordings/{row.id}/data.mat"} if samples <= MAT_SAMPLES else {}),
        },
    }
