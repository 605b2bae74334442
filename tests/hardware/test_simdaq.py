"""SimulatedDaq and Station: the simulated rig runs the real rig's code path, at voltage level."""

from __future__ import annotations

import numpy as np
import pytest

from hardware.build import build_station, resolve_rig, simulated_io
from hardware.io import SoftwareClock
from hardware.rigfile import RigFile, load_rig
from simulation.loop import Loop

from .helpers import armed, station


def _ideal(name: str, **changes: object) -> RigFile:
    """The rig with a noiseless, fine converter: the Station must then follow simulation.loop.Loop."""
    rig = load_rig(name)
    ins = [c.model_copy(update={"noise": 0.0, "bits": 24}) for c in rig.inputs]
    outs = [c.model_copy(update={"bits": 24, "slew": None}) for c in rig.outputs]
    sim = rig.io.simulated.model_copy(update=changes)
    return rig.model_copy(
        update={"inputs": ins, "outputs": outs, "io": rig.io.model_copy(update={"simulated": sim})}
    )


@pytest.mark.parametrize(
    ("name", "step", "tol"), [("thesis-piezo", 1e-6, 2e-9), ("example-stage", 0.5e-3, 2e-6)]
)
def test_station_on_a_simulated_daq_follows_the_simulation_loop(name: str, step: float, tol: float) -> None:
    rig = _ideal(name)
    st, _daq = station(rig=rig)
    st.run(1)
    st.arm()
    st.set_setpoint(step)
    n = 600
    got = np.array([s.position for s in st.run(n)])
    plant, design = resolve_rig(rig)
    loop = Loop(plant, design, rig.sample_rate, rig.initial_position)
    ref = loop.run(np.full(n + 1, step)).position
    # the station measures through the sensor model and converter: compare the settled motion
    assert np.max(np.abs(got[-100:] - ref[-100:])) < tol
    assert abs(got[-1] - step) < 0.05 * abs(step)


def test_latency_delays_the_outputs_by_whole_samples() -> None:
    rig = _ideal("example-stage", latency=3)
    st, daq = station(rig=rig)
    st.run(1)
    st.arm()
    st.set_setpoint(0.5e-3)
    applied, written = [], []
    for _ in range(10):
        st.step()
        applied.append(daq.applied[0])
        written.append(daq.written[0])
    assert applied[:3] == [0.0, 0.0, 0.0]
    scale = rig.outputs[0].scale
    assert applied[3:] == pytest.approx([w * scale for w in written[:7]])


def test_inputs_are_quantised_by_the_adc_and_noisy() -> None:
    st, _daq = station()
    lsb = 20.0 / 2**12
    v = np.array([s.inputs[0] for s in st.run(200)])
    assert np.allclose(v / lsb, np.round(v / lsb))
    assert 2.0 < v.mean() < 2.4  # (6.1) at x = -0.65 mm is 2.17 V


def test_faults_are_injected_and_cleared() -> None:
    st, daq = station()
    st.run(2)
    daq.inject("fotonic", "offset", 0.5)
    v0 = st.step().inputs[0]
    daq.inject(0, "stuck")
    stuck = [st.step().inputs[0] for _ in range(5)]
    assert len(set(stuck)) == 1
    daq.clear("fotonic")
    assert abs(st.step().inputs[0] - (v0 - 0.5)) < 0.05
    with pytest.raises(KeyError):
        daq.inject("nope", "nan")


def test_stop_safe_writes_the_safe_outputs() -> None:
    st, daq = armed()
    st.set_setpoint(0.3e-3)
    st.run(20)
    assert daq.written.max() > 0
    st.stop()
    assert daq.written.tolist() == [0.0, 0.0]


def test_realtime_pacing_uses_the_software_clock() -> None:
    rig = load_rig("example-stage")
    daq = simulated_io(rig, realtime=True)
    assert isinstance(daq.clock, SoftwareClock)
    st = build_station(rig, daq)
    st.start()
    ticks = [st.step().index for _ in range(20)]
    assert ticks[-1] >= 19


def test_software_clock_with_an_injected_clock_never_sleeps_for_real() -> None:
    t = [0.0]
    clock = SoftwareClock(500.0, now=lambda: t[0], sleep=lambda dt: t.__setitem__(0, t[0] + dt))
    clock.start()
    assert [clock.wait().time for _ in range(3)] == pytest.approx([0.0, 0.002, 0.004])
    t[0] += 0.0101  # the loop stalled: tick 3 was due at 6 ms, it is 14.1 ms
    tick = clock.wait()
    assert tick.lateness == pytest.approx(0.0081) and tick.skipped == 4 and tick.index == 7
    assert clock.wait().time == pytest.approx(0.016) and t[0] == pytest.approx(0.016)
