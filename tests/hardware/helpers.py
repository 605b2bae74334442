"""Builders shared by the hardware tests."""

from __future__ import annotations

from hardware.build import build_station, simulated_io
from hardware.rigfile import RigFile, load_rig
from hardware.simdaq import SimulatedDaq
from hardware.station import Sample, Station


def station(name: str = "thesis-solenoid", rig: RigFile | None = None) -> tuple[Station, SimulatedDaq]:
    """A started, disarmed Station on the rig's SimulatedDaq (virtual clock)."""
    config = rig if rig is not None else load_rig(name)
    daq = simulated_io(config, realtime=False)
    st = build_station(config, daq)
    st.start()
    return st, daq


def armed(
    name: str = "thesis-solenoid", settle: int = 50, rig: RigFile | None = None
) -> tuple[Station, SimulatedDaq]:
    """A Station armed at rest after ``settle`` samples."""
    st, daq = station(name, rig)
    st.run(3)
    st.arm()
    st.run(settle)
    assert st.interlocks.armed and not st.interlocks.tripped
    return st, daq


def samples_to_trip(st: Station, limit: int) -> tuple[int, Sample]:
    """Samples run until the first tripped one, counting from 0 (the first sample run here)."""
    for k in range(limit):
        s = st.step()
        if s.tripped:
            return k, s
    raise AssertionError(f"no trip within {limit} samples")
