"""The target-link wire format: CRC, COBS framing, sequence numbers, payloads (docs/target-link.md)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware.link import protocol as p
from simulation import kernel
from simulation.catalog import ControllerChoice, PlantSpec, resolve
from simulation.compiled import ControllerImage


def test_crc_is_ccitt_false() -> None:
    assert p.crc16(b"123456789") == 0x29B1


def test_a_frame_byte_by_byte() -> None:
    # SETPOINT seq 0x0102 carrying 1e-6 m: header 01 04 02 01, f64 LE, CRC LE, COBS, then 0x00
    body = bytes([1, 0x04, 0x02, 0x01]) + p.SETPOINT.pack(1e-6)
    wire = p.encode_frame(p.Frame(p.MsgType.SETPOINT, 0x0102, p.SETPOINT.pack(1e-6)))
    assert wire[-1] == 0 and 0 not in wire[:-1]
    assert p.cobs_decode(wire[:-1]) == body + p.CRC.pack(p.crc16(body))
    assert p.decode_body(wire[:-1]) == p.Frame(p.MsgType.SETPOINT, 0x0102, p.SETPOINT.pack(1e-6))


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=700))
def test_cobs_round_trips_and_never_emits_zero(data: bytes) -> None:
    enc = p.cobs_encode(data)
    assert 0 not in enc
    assert p.cobs_decode(enc) == data


@settings(max_examples=200, deadline=None)
@given(
    frames=st.lists(
        st.tuples(st.integers(0, 255), st.integers(0, 0xFFFF), st.binary(max_size=300)), max_size=8
    ),
    cuts=st.lists(st.integers(1, 50), max_size=20),
)
def test_decoder_reassembles_frames_split_anywhere(
    frames: list[tuple[int, int, bytes]], cuts: list[int]
) -> None:
    wire = b"".join(p.encode_frame(p.Frame(t, s, b)) for t, s, b in frames)
    dec = p.Decoder()
    got: list[p.Frame] = []
    pos = 0
    for c in cuts:
        got += dec.feed(wire[pos : pos + c])
        pos += c
    got += dec.feed(wire[pos:])
    assert [(f.type, f.seq, f.payload) for f in got] == frames
    assert dec.crc_errors == dec.malformed == 0


@settings(max_examples=200, deadline=None)
@given(payload=st.binary(min_size=1, max_size=200), where=st.integers(0, 10_000), flip=st.integers(1, 255))
def test_any_corruption_is_rejected_and_the_next_frame_survives(
    payload: bytes, where: int, flip: int
) -> None:
    good = p.encode_frame(p.Frame(p.MsgType.TELEMETRY, 7, payload))
    i = where % (len(good) - 1)
    bad = bytearray(good)
    bad[i] ^= flip
    dec = p.Decoder()
    frames = dec.feed(bytes(bad) + good)
    assert frames[-1] == p.Frame(p.MsgType.TELEMETRY, 7, payload)
    assert all(f == frames[-1] for f in frames)  # a corrupted frame is never delivered
    assert dec.crc_errors + dec.malformed >= 1 or bad.count(0) > good.count(0)


def test_garbage_without_delimiters_is_dropped() -> None:
    dec = p.Decoder()
    assert dec.feed(b"\x55" * 5000) == []
    assert dec.overruns == 1
    assert dec.feed(p.encode_frame(p.Frame(2, 1))) == [p.Frame(2, 1)]


def test_sequence_tracker_counts_gaps_and_drops_stale_frames() -> None:
    t = p.SeqTracker()
    assert [t.accept(s) for s in (10, 11, 14, 13, 14, 15)] == [True, True, True, False, False, True]
    assert t.gaps == 2 and t.stale == 2
    t = p.SeqTracker()
    assert [t.accept(s) for s in (0xFFFE, 0xFFFF, 0, 2)] == [True, True, True, True]  # wraps
    assert t.gaps == 1


def test_payloads_round_trip() -> None:
    info = p.TargetInfo(1, 1, 2, 0, 10_000.0, 250, 10, 10, 10, "thesis-piezo")
    assert p.TargetInfo.decode(info.encode()) == info
    ack = p.Ack(513, p.AckStatus.REFUSED, 5, "outside the travel")
    assert p.Ack.decode(ack.encode()) == ack
    rec = np.arange(12, dtype=np.float64).reshape(2, 6) * 0.25
    tel = p.Telemetry(123456, 10, p.FLAG_ARMED, 0, rec)
    back = p.Telemetry.decode(tel.encode())
    assert back.first == 123456 and np.array_equal(back.records, rec)
    ev = p.Event(99, p.EventCode.TRIP, 2, 0, 1.5, "fotonic read nan")
    assert p.Event.decode(ev.encode()) == ev
    s = p.Status(1, 2, 3, 4, 5, 6, 7, 8, 9, 10)
    assert p.Status.decode(s.encode()) == s
    with pytest.raises(ValueError, match="telemetry"):
        p.Telemetry.decode(tel.encode()[:-1])


def test_a_controller_image_round_trips_exactly() -> None:
    _, design = resolve(
        PlantSpec(model="piezo_cruciform", params={"zeta_2": 0.05}), ControllerChoice(name="mrzv")
    )
    image = ControllerImage.from_design(design, 10_000.0)
    payload = p.encode_image(image)
    assert len(p.encode_frame(p.Frame(p.MsgType.LOAD, 0, payload))) <= p.MAX_FRAME + 8
    back = p.decode_image(payload)
    assert back.name == "mrzv" and back.kind == image.kind
    for a in ("cp", "times", "amplitudes", "ad", "bd", "cm"):
        assert np.array_equal(getattr(back, a), getattr(image, a))


def test_a_controller_image_carries_its_filter_stages_and_malformed_ones_are_refused() -> None:
    stages = [
        {"kind": "notch", "frequency": 1582.6, "depth": 20.0},
        {"kind": "lead_lag", "zero": 1e3, "pole": 2e3},
    ]
    _, design = resolve(
        PlantSpec(model="piezo_cruciform"), ControllerChoice(name="pi", params={"filters": stages})
    )
    image = ControllerImage.from_design(design, 10_000.0)
    back = p.decode_image(p.encode_image(image))
    assert back.stages == 2 and np.array_equal(back.sos, image.sos)
    for count in (3.0, 2.5, -1.0, 1e12):
        cp = image.cp.copy()
        cp[kernel.LINEAR_SIZE] = count
        with pytest.raises(ValueError, match="filter stages"):
            p.decode_image(p.encode_image(dataclasses.replace(image, cp=cp)))


def test_malformed_controller_images_are_refused() -> None:
    good = p.encode_image(ControllerImage.hold([1.0]))
    with pytest.raises(ValueError, match="bytes of arrays"):
        p.decode_image(good[:-1])
    nan = ControllerImage.hold([math.nan])
    with pytest.raises(ValueError, match="non-finite"):
        p.decode_image(p.encode_image(nan))
    bad = ControllerImage(
        "x",
        0,
        np.zeros(6),
        np.array([0.0, 1e-3]),
        np.array([0.7, 0.7]),
        np.zeros((0, 0)),
        np.zeros(0),
        np.zeros(0),
    )
    with pytest.raises(ValueError, match="sum to 1"):
        p.decode_image(p.encode_image(bad))
