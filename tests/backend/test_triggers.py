"""The channel trigger's detection (:class:`backend.rigs.triggers.Trigger`) on known signals, the trigger in
a rig's loop (a simulated rig stepped block by block), and a recording's account of a block it never got."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from backend.records.recording import RecordingManager, RecordingSpec, merge_parquet, read_recording
from backend.records.store import Store
from backend.rigs.config import load_rigs
from backend.rigs.rig import BlockData, CommandError
from backend.rigs.simulated import SimulatedRig
from backend.rigs.triggers import Fired, Trigger, TriggerConfig

RATE = 10000.0
BLOCK = 100
CHANNELS = ("a", "b")


def run(config: TriggerConfig, signal: np.ndarray, block: int = BLOCK) -> list[Fired]:
    """Every window ``config`` fires on ``signal`` (channel ``b``; ``a`` is its negative), in blocks."""
    data = np.column_stack([-signal, signal])
    trigger = Trigger(config, CHANNELS, RATE, block, 0)
    fired: list[Fired] = []
    for k in range(0, signal.size, block):
        fired += trigger.push(k, data[k : k + block])
    return fired


SINE = np.sin(2 * np.pi * 5.0 * np.arange(20000) / RATE)  # 5 Hz: a period of 2000 samples, 2 s


@pytest.mark.parametrize("edge", ["rising", "falling", "either"])
def test_every_crossing_in_its_direction_is_found_at_its_first_sample(edge: str) -> None:
    config = TriggerConfig(channel="b", level=0.5, edge=edge, pre=0.01, post=0.02)
    fired = run(config, SINE)
    above = SINE >= 0.5
    rising = np.flatnonzero(~above[:-1] & above[1:]) + 1
    falling = np.flatnonzero((SINE[:-1] > 0.5) & (SINE[1:] <= 0.5)) + 1
    expected = {"rising": rising, "falling": falling, "either": np.sort(np.r_[rising, falling])}[edge]
    assert [f.trigger for f in fired] == list(expected)
    for f in fired:
        i = f.trigger - f.start
        assert f.data.shape == (300, 2) and i == 100 and f.cause == "level"
        b = f.data[:, 1]
        if edge == "rising" or (edge == "either" and b[i] >= 0.5 > b[i - 1]):
            assert np.all(b[:i] < 0.5) and b[i] >= 0.5
        else:
            assert np.all(b[:i] > 0.5) and b[i] <= 0.5
        assert np.array_equal(f.data[:, 0], -b)  # every channel, aligned
    assert [f.number for f in fired] == list(range(1, len(fired) + 1))


def test_single_fires_once_and_the_hold_off_keeps_windows_apart() -> None:
    assert [f.trigger for f in run(TriggerConfig(channel="b", level=0.5, mode="single"), SINE)] == [167]
    square = np.where((np.arange(20000) // 50) % 2 == 1, 1.0, 0.0)  # a rising edge every 100 samples
    fired = run(TriggerConfig(channel="b", level=0.5, pre=0.01, post=0.02, holdoff=0.005), square)
    triggers = np.array([f.trigger for f in fired])
    assert triggers[0] == 150 and np.all(np.diff(triggers) == 400)  # 350 samples of window + hold-off


def test_auto_fires_on_its_timeout_and_on_crossings() -> None:
    quiet = np.zeros(10000)
    fired = run(
        TriggerConfig(channel="b", level=0.5, mode="auto", auto_timeout=0.1, pre=0.01, post=0.02), quiet
    )
    assert [f.trigger for f in fired][:3] == [1000, 2000, 3000] and {f.cause for f in fired} == {"timeout"}
    blip = quiet.copy()
    blip[1500:1600] = 1.0
    fired = run(
        TriggerConfig(channel="b", level=0.5, mode="auto", auto_timeout=0.1, pre=0.01, post=0.02), blip
    )
    assert [(f.trigger, f.cause) for f in fired][:3] == [
        (1000, "timeout"),
        (1500, "level"),
        (2500, "timeout"),
    ]


def test_no_trigger_before_a_whole_pre_trigger_window() -> None:
    step = np.r_[np.zeros(50), np.ones(5000)]  # crosses at sample 50, before 0.01 s of samples exist
    assert run(TriggerConfig(channel="b", level=0.5, pre=0.01), step) == []
    assert [f.trigger for f in run(TriggerConfig(channel="b", level=0.5, pre=0.004), step)] == [50]


def piezo() -> SimulatedRig:
    return SimulatedRig(next(c for c in load_rigs() if c.id == "piezo-x"))


def test_a_rig_captures_its_channel_trigger_beside_its_steps() -> None:
    rig = piezo()
    for _ in range(3):
        rig.step_block()
    rig.arm("test")
    with pytest.raises(CommandError) as bad:
        rig.set_trigger(TriggerConfig(channel="nope", level=0.0), "test")
    assert bad.value.field == "channel"
    with pytest.raises(CommandError) as long:
        rig.set_trigger(TriggerConfig(channel="error", level=0.0, pre=1.5, post=1.0), "test")
    assert long.value.field == "post"
    record = rig.set_trigger(TriggerConfig(channel="error", level=1e-7, mode="single", post=0.02), "test")
    assert record["command"] == "trigger_config" and record["old"] is None
    for _ in range(2):
        rig.step_block()
    moved = rig.set_setpoint(1e-6, "test")["sample"]
    blocks = round((rig.config.capture_post + 0.05) * rig.rate / rig.block_samples)
    events = [e for _ in range(blocks) for e in rig.step_block().events if e["type"] == "capture"]
    sources = sorted(e["source"] for e in events)
    assert sources == ["step", "trigger"]
    triggered = next(e for e in events if e["source"] == "trigger")
    assert triggered["trigger"] == moved and triggered["trigger_config"]["channel"] == "error"
    capture = rig.capture(triggered["id"])
    error = capture.data[:, rig.channels.index("error")]
    i = capture.trigger - capture.start
    assert np.all(error[:i] < 1e-7) and error[i] >= 1e-7
    assert rig.status()["trigger"]["state"] == "done"


def test_a_recording_records_a_block_it_missed_as_a_gap(tmp_path: Path) -> None:
    rig = piezo()
    store = Store(f"sqlite:///{tmp_path / 'records.db'}")
    manager = RecordingManager(store, {rig.id: rig}, tmp_path / "recordings")
    row = manager.start(rig, RecordingSpec(channels=["position", "control_u"], part_duration=0.02), "test")
    recording = manager.active[row.id]
    blocks = [rig.step_block().first for _ in range(4)]
    recording._unsubscribe()  # the next block never reaches the recording, as if the service lost it
    lost = rig.step_block().first
    recording._unsubscribe = rig.subscribe(recording._on_block)
    blocks += [rig.step_block().first for _ in range(4)]
    manager.stop(row.id, "test")
    done = store.recording(row.id)
    assert done is not None and done.status == "completed"
    assert done.gaps == [[lost, lost + rig.block_samples]]
    assert done.samples == 8 * rig.block_samples and done.start_sample == blocks[0]
    table = read_recording(Path(done.path))
    sample = table.column("sample").to_numpy()
    assert np.count_nonzero(np.diff(sample) != 1) == 1 and sample.size == done.samples
    merge_parquet(done, tmp_path / "merged.parquet")
    merged = pq.read_table(tmp_path / "merged.parquet")
    assert json.loads(merged.schema.metadata[b"stagelab.status"])["gaps"] == [
        [lost, lost + rig.block_samples]
    ]
    assert (
        merged.num_rows == done.samples
        and merged.schema.field("control_u").metadata[b"unit"] == rig.plant.input_units[0].encode()
    )
    store.close()


def test_a_recording_finds_its_channels_by_name_in_every_block(tmp_path: Path) -> None:
    rig = piezo()
    store = Store(f"sqlite:///{tmp_path / 'records.db'}")
    manager = RecordingManager(store, {rig.id: rig}, tmp_path / "recordings")
    row = manager.start(rig, RecordingSpec(channels=["error", "position"], part_duration=0.02), "test")
    recording = manager.active[row.id]
    recording._unsubscribe()  # the blocks come from here: a rig whose channels change while it records
    n = rig.block_samples
    values = np.arange(3 * n, dtype=float)
    for k, channels in enumerate(
        (("position", "error"), ("integrator", "error", "position"), ("error", "x"))
    ):
        data = np.column_stack([values[k * n : (k + 1) * n] + 1000 * i for i in range(len(channels))])
        recording._on_block(BlockData(rig.id, k * n, rig.rate, data, channels, [], True, False))
    manager.stop(row.id, "test")
    table = read_recording(Path(tmp_path / "recordings" / f"recording-{row.id:06d}"))
    error, position = table.column("error").to_numpy(), table.column("position").to_numpy()
    assert np.array_equal(error[:n], values[:n] + 1000) and np.array_equal(position[:n], values[:n])
    assert np.array_equal(error[n : 2 * n], values[n : 2 * n] + 1000)
    assert np.array_equal(position[n : 2 * n], values[n : 2 * n] + 2000)
    assert np.array_equal(error[2 * n :], values[2 * n :]) and np.all(np.isnan(position[2 * n :]))
    done = store.recording(row.id)
    assert done is not None and [e["type"] for e in done.events] == ["channels_missing"]
    assert done.events[0]["sample"] == 2 * n and done.gaps == []
    store.close()
