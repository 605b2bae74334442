"""The NI-DAQmx driver against a fake of the nidaqmx task API: the exact calls it makes, in order
(PyMeasure-style expected protocol). The test marked ``daq`` runs on a real card (--daq-device)."""

from __future__ import annotations

import sys
from collections.abc import Iterator

import numpy as np
import pytest

from hardware.build import build_station
from hardware.io import InputChannel, IoError, OutputChannel, SoftwareClock
from hardware.nidaq import NiDaqmx
from hardware.rigfile import load_rig

from .fake_nidaqmx import AcquisitionType, FakeNidaqmx

AI = (InputChannel("fotonic", "ai0"),)
AO = (OutputChannel("u1", "ao0"), OutputChannel("u2", "ao1"))


@pytest.fixture
def fake(monkeypatch: pytest.MonkeyPatch) -> Iterator[FakeNidaqmx]:
    f = FakeNidaqmx()
    monkeypatch.setitem(sys.modules, "nidaqmx", f.module)
    monkeypatch.setitem(sys.modules, "nidaqmx.constants", f.constants)
    yield f


class _NoSleep:
    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += dt


def _driver(timing: str = "software") -> NiDaqmx:
    clock = _NoSleep()
    return NiDaqmx("Dev1", AI, AO, 500.0, timing, 0.5, SoftwareClock(500.0, clock.now, clock.sleep))  # type: ignore[arg-type]


START = [
    ("Task", ("stagelab-ai",), {}),
    ("stagelab-ai.ai_channels.add_ai_voltage_chan", ("Dev1/ai0",), {"min_val": -10.0, "max_val": 10.0}),
    ("Task", ("stagelab-ao",), {}),
    ("stagelab-ao.ao_channels.add_ao_voltage_chan", ("Dev1/ao0",), {"min_val": -10.0, "max_val": 10.0}),
    ("stagelab-ao.ao_channels.add_ao_voltage_chan", ("Dev1/ao1",), {"min_val": -10.0, "max_val": 10.0}),
    ("stagelab-ao.start", (), {}),
    ("stagelab-ao.write", ([0.0, 0.0],), {"timeout": 0.5}),
    ("stagelab-ai.start", (), {}),
]
STOP = [
    ("stagelab-ao.write", ([0.0, 0.0],), {"timeout": 0.5}),
    ("stagelab-ai.stop", (), {}),
    ("stagelab-ao.stop", (), {}),
    ("stagelab-ai.close", (), {}),
    ("stagelab-ao.close", (), {}),
]


def test_software_timed_session_makes_exactly_these_calls(fake: FakeNidaqmx) -> None:
    daq = _driver()
    daq.start()
    assert fake.calls == START
    fake.calls.clear()
    fake.readings.extend([2.5, 2.6])
    for reading, volts in ((2.5, [1.0, 2.0]), (2.6, [3.0, 4.0])):
        tick = daq.wait()
        assert daq.read().tolist() == [reading]
        daq.write(np.array(volts))
        assert tick.lateness == 0.0
    assert fake.calls == [
        ("stagelab-ai.read", (), {"timeout": 0.5}),
        ("stagelab-ao.write", ([1.0, 2.0],), {"timeout": 0.5}),
        ("stagelab-ai.read", (), {"timeout": 0.5}),
        ("stagelab-ao.write", ([3.0, 4.0],), {"timeout": 0.5}),
    ]
    fake.calls.clear()
    daq.stop(safe=True)
    assert fake.calls == STOP


def test_hardware_timed_reads_on_the_cards_clock(fake: FakeNidaqmx) -> None:
    daq = _driver("hardware")
    daq.start()
    assert fake.calls[2] == (
        "stagelab-ai.timing.cfg_samp_clk_timing",
        (500.0,),
        {"sample_mode": AcquisitionType.HW_TIMED_SINGLE_POINT},
    )
    assert [c[0] for c in fake.calls] == [c[0] for c in START[:2]] + [
        "stagelab-ai.timing.cfg_samp_clk_timing"
    ] + [c[0] for c in START[2:]]
    fake.calls.clear()
    fake.readings.append(3.0)
    tick = daq.wait()  # the read waits for the sample clock
    assert fake.calls == [("stagelab-ai.read", (), {"timeout": 0.5})]
    assert tick.index == 0 and daq.read().tolist() == [3.0]
    assert len(fake.calls) == 1  # read() returned what wait() read


def test_one_output_is_written_as_a_float(fake: FakeNidaqmx) -> None:
    daq = NiDaqmx("Dev2", AI, AO[:1], 500.0, "software", 0.5)
    daq.start()
    assert fake.calls[-2] == ("stagelab-ao.write", (0.0,), {"timeout": 0.5})
    daq.write([1.5])
    assert fake.calls[-1] == ("stagelab-ao.write", (1.5,), {"timeout": 0.5})
    daq.stop(safe=False)
    assert [c[0] for c in fake.calls[-4:]] == [
        "stagelab-ai.stop",
        "stagelab-ao.stop",
        "stagelab-ai.close",
        "stagelab-ao.close",
    ]


def test_driver_errors_become_io_errors_and_release_the_tasks(fake: FakeNidaqmx) -> None:
    fake.fail_on = "stagelab-ai.start"
    with pytest.raises(IoError, match="start the input task"):
        _driver().start()
    assert [c[0] for c in fake.calls[-4:]] == [
        "stagelab-ai.stop",
        "stagelab-ao.stop",
        "stagelab-ai.close",
        "stagelab-ao.close",
    ]
    fake.fail_on = "stagelab-ai.read"
    daq = _driver()
    daq.start()
    daq.wait()
    with pytest.raises(IoError, match="read"):
        daq.read()


def test_without_the_package_the_error_says_how_to_install_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "nidaqmx", None)
    with pytest.raises(IoError, match=r"stagelab\[nidaqmx\]"):
        _driver().start()


def test_a_station_on_the_driver_writes_safe_outputs_at_cold_start(fake: FakeNidaqmx) -> None:
    rig = load_rig("thesis-solenoid")
    st = build_station(rig, _driver())
    st.start()
    fake.readings.extend([2.17] * 5)  # (6.1) of x = -0.65 mm is about 2.17 V
    samples = st.run(5)
    writes = [c for c in fake.calls if c[0] == "stagelab-ao.write"]
    assert all(c[1] == ([0.0, 0.0],) for c in writes) and len(writes) == 6
    assert all(not s.armed for s in samples)
    st.stop()
    assert fake.calls[-5:] == STOP


@pytest.mark.daq
def test_real_card_reads_and_writes_safe(daq_device: str) -> None:
    """On a real card: open the thesis wiring, read a few samples, write only the safe outputs."""
    daq = NiDaqmx(daq_device, AI, AO, 500.0, "software", 1.0)
    daq.start()
    try:
        for _ in range(50):
            daq.wait()
            v = daq.read()
            assert v.shape == (1,) and np.all(np.isfinite(v)) and np.all(np.abs(v) <= 10.5)
            daq.write(np.zeros(2))
    finally:
        daq.stop(safe=True)
