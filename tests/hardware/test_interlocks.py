"""Interlocks: fault injection for each one, measured in samples to trip; latch and re-arm; the
invariants (clamp, slew) under any sequence of inputs, as hypothesis properties.

Samples to trip count from the first faulty sample (0: that very sample is written safe).
"""

from __future__ import annotations

import contextlib
import math
import threading
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hardware.build import build_station, simulated_io
from hardware.interlocks import (
    ArmRefusedError,
    Cause,
    InputLimit,
    InterlockConfig,
    Interlocks,
    OutputLimit,
)
from hardware.io import IoError, VirtualClock
from hardware.rigfile import load_rig
from hardware.simdaq import SimulatedDaq
from simulation.compiled import ControllerImage
from simulation.instruments import FotonicSensor

from .helpers import armed, samples_to_trip, station

SAFE = [0.0, 0.0]


def test_cold_start_is_disarmed_with_safe_outputs() -> None:
    st, daq = station()
    assert daq.written.tolist() == SAFE
    samples = st.run(20)
    assert all(not s.armed and s.outputs.tolist() == SAFE for s in samples)
    assert daq.written.tolist() == SAFE and not st.interlocks.tripped


@pytest.mark.parametrize(
    ("kind", "value", "cause"),
    [
        ("nan", math.nan, Cause.SENSOR_NONFINITE),
        ("inf", math.nan, Cause.SENSOR_NONFINITE),
        ("value", 1e300, Cause.SENSOR_RANGE),
        ("value", 9.5, Cause.SENSOR_RANGE),  # inside the ADC's +-10 V, outside (6.1)'s valid 1.2..5 V
    ],
)
def test_bad_sensor_value_trips_in_the_same_sample(kind: str, value: float, cause: Cause) -> None:
    st, daq = armed()
    daq.inject("fotonic", kind, value)  # type: ignore[arg-type]
    k, s = samples_to_trip(st, 5)
    assert k == 0
    assert s.outputs.tolist() == SAFE and daq.written.tolist() == SAFE
    trip = st.interlocks.trip
    assert trip is not None and trip.cause == cause and trip.channel == "fotonic"


def test_travel_trips_in_the_same_sample() -> None:
    st, daq = armed()
    daq.inject("fotonic", "value", float(FotonicSensor().process([1.65e-3])[0]))
    k, s = samples_to_trip(st, 5)
    assert k == 0 and s.outputs.tolist() == SAFE
    assert st.interlocks.trip is not None and st.interlocks.trip.cause == Cause.TRAVEL


def test_stuck_sensor_trips_after_the_window_while_the_outputs_move() -> None:
    st, daq = armed()
    daq.inject("fotonic", "stuck")
    st.set_setpoint(0.3e-3)  # the controller moves its outputs; the reading does not follow
    k, s = samples_to_trip(st, 400)
    assert st.interlocks.trip is not None and st.interlocks.trip.cause == Cause.SENSOR_STUCK
    # The quantised reading had already been constant at rest, so the trip waits only for the motion
    # to age into the older half of the 100-sample window: about 50 samples after the outputs moved.
    n = st.interlocks.config.stuck_samples
    assert n // 2 - 1 <= k <= n
    assert s.outputs.tolist() == SAFE


def test_stuck_detector_is_quiet_on_a_healthy_move() -> None:
    st, _ = armed()
    st.set_setpoint(0.3e-3)
    st.run(600)
    assert not st.interlocks.tripped


def test_a_common_mode_drive_at_rest_is_not_motion() -> None:
    """MRZVB raises both coils together when armed (the balance), which moves nothing: holding still
    with a bit-identical 12-bit reading must not look like a stuck sensor."""
    st, _ = armed(settle=0)
    samples = st.run(5 * st.interlocks.config.stuck_samples)
    assert not st.interlocks.tripped
    assert max(s.outputs.sum() for s in samples) > 1.0  # the common-mode drive did rise


def test_non_finite_controller_output_trips_when_it_takes_over() -> None:
    st, _daq = armed()
    st.load(ControllerImage.hold([math.nan, 1.0]))
    k, s = samples_to_trip(st, 5)
    assert k == 0 and s.outputs.tolist() == SAFE
    assert st.interlocks.trip is not None and st.interlocks.trip.cause == Cause.OUTPUT_NONFINITE


def test_push_pull_exclusivity_trips_before_both_coils_exceed_the_limit() -> None:
    st, _daq = armed()
    st.load(ControllerImage.hold([7.0, 7.0]))
    written = []
    k = -1
    for i in range(10):
        s = st.step()
        written.append(s.outputs.copy())
        if s.tripped:
            k = i
            break
    assert st.interlocks.trip is not None and st.interlocks.trip.cause == Cause.EXCLUSIVE
    assert all(not (u[0] > 6.0 and u[1] > 6.0) for u in written)  # never written
    # from the balance outputs (about 4 V each) the slew limit (6 V per sample) reaches 7 V at once
    assert k == 0


def test_duty_limit_trips_after_the_thermal_time() -> None:
    st, _daq = armed(settle=2)
    heat0 = st.interlocks.heat[0]
    st.load(ControllerImage.hold([10.0, 0.0]))
    k, s = samples_to_trip(st, 5000)
    trip = st.interlocks.trip
    assert trip is not None and trip.cause == Cause.DUTY and trip.channel == "u1"
    # (u / rated)^2 = 1 filtered with tau = 5 s at 500 Hz reaches the 0.5 limit after
    # ln((1 - heat0) / 0.5) * tau * rate samples
    expected = math.log((1 - heat0) / 0.5) * 5.0 * 500.0
    assert abs(k - expected) <= 3
    assert s.outputs.tolist() == SAFE
    with pytest.raises(ArmRefusedError, match="duty"):  # the coil is still hot
        st.arm()


def test_late_sample_trips_in_that_sample() -> None:
    st, daq = armed()
    assert isinstance(daq.clock, VirtualClock)
    daq.clock.delay(0.02)  # 20 ms late, the margin is 10 ms
    k, s = samples_to_trip(st, 3)
    assert k == 0 and s.outputs.tolist() == SAFE
    assert st.interlocks.trip is not None and st.interlocks.trip.cause == Cause.LOOP_LATE


def test_estop_writes_safe_at_once_and_latches() -> None:
    st, daq = armed()
    st.set_setpoint(0.3e-3)
    st.run(20)
    assert daq.written.max() > 0
    st.estop()
    assert daq.written.tolist() == SAFE
    assert all(s.outputs.tolist() == SAFE for s in st.run(10))
    assert st.interlocks.trip is not None and st.interlocks.trip.cause == Cause.ESTOP
    st.arm()  # nothing persists
    st.run(5)
    assert st.interlocks.armed


class _FailingDaq(SimulatedDaq):
    fail = False

    def read(self) -> np.ndarray:
        if self.fail:
            raise IoError("read: device gone")
        return super().read()


def test_driver_error_trips_and_writes_safe() -> None:
    rig = load_rig("thesis-solenoid")
    base = simulated_io(rig)
    daq = _FailingDaq(base.plant, base.sample_rate, base._inputs, base._outputs, rig.initial_position)
    st = build_station(rig, daq)
    st.start()
    st.run(3)
    st.arm()
    st.set_setpoint(0.3e-3)
    st.run(20)
    daq.fail = True
    with pytest.raises(IoError):
        st.step()
    assert daq.written.tolist() == SAFE
    assert st.interlocks.trip is not None and st.interlocks.trip.cause == Cause.IO_ERROR


def test_a_rearm_is_refused_while_the_reads_still_fail() -> None:
    rig = load_rig("thesis-solenoid")
    base = simulated_io(rig)
    daq = _FailingDaq(base.plant, base.sample_rate, base._inputs, base._outputs, rig.initial_position)
    st = build_station(rig, daq)
    st.start()
    st.run(3)
    st.arm()
    daq.fail = True
    with pytest.raises(IoError):
        st.step()
    with pytest.raises(ArmRefusedError) as refused:  # the converter still does not answer
        st.arm()
    assert refused.value.cause == Cause.IO_ERROR and "device gone" in refused.value.detail
    daq.fail = False
    st.run(2)
    st.arm()
    assert st.interlocks.armed


def test_trip_latches_and_rearm_is_refused_while_the_cause_persists() -> None:
    st, daq = armed()
    daq.inject("fotonic", "nan")
    st.run(3)
    assert st.interlocks.tripped
    with pytest.raises(ArmRefusedError) as refused:
        st.arm()
    assert refused.value.cause == Cause.SENSOR_NONFINITE
    daq.clear()
    assert all(s.outputs.tolist() == SAFE and s.tripped for s in st.run(10))  # latched, no auto re-arm
    st.arm()
    assert not st.interlocks.tripped and st.interlocks.armed
    st.run(5)
    assert st.interlocks.trip is None
    assert [t.cause for t in st.interlocks.history] == [Cause.SENSOR_NONFINITE]


def test_blocked_loop_thread_is_caught_by_the_watchdog() -> None:
    rig = load_rig("thesis-solenoid")
    # a busy test machine serves samples late: only the stall is under test here
    rig = rig.model_copy(update={"interlocks": rig.interlocks.model_copy(update={"loop_margin": None})})
    daq = simulated_io(rig, realtime=True)
    st = build_station(rig, daq)
    st.start()
    stop = threading.Event()
    thread = threading.Thread(target=st.run_until, args=(stop,), daemon=True)
    thread.start()
    deadline = time.monotonic() + 60
    while (st.last is None or st.last.index < 20) and time.monotonic() < deadline:
        time.sleep(0.01)
    st.arm()
    st.set_setpoint(0.3e-3)
    while daq.written.max() == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    daq.stall(3.0)  # the next read blocks for 3 s
    t0 = time.monotonic()
    while not st.interlocks.tripped and time.monotonic() - t0 < 2.5:
        time.sleep(0.005)
    caught = time.monotonic() - t0
    assert st.interlocks.trip is not None and st.interlocks.trip.cause == Cause.LOOP_STALL
    assert caught < 2.5  # well before the read returns (stall_timeout is 0.1 s)
    assert daq.written.tolist() == SAFE  # written by the watchdog thread while the loop is blocked
    stop.set()
    thread.join(timeout=10)
    st.stop()


# ---- properties ------------------------------------------------------------------------------------

floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-20, max_value=20),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300, 0.0]),
)


@st.composite
def configs(draw: st.DrawFn) -> InterlockConfig:
    n = draw(st.integers(1, 3))
    outs = []
    for _ in range(n):
        lo = draw(st.floats(-10, 9))
        hi = draw(st.floats(lo + 0.01, 10))
        safe = draw(st.floats(lo, hi))
        slew = draw(st.sampled_from([math.inf, 1.0, 100.0, 5000.0]))
        duty = draw(st.sampled_from([None, 10.0]))
        outs.append(OutputLimit(lo, hi, slew, safe, duty, 0.01, 0.5))
    return InterlockConfig(
        sample_rate=draw(st.sampled_from([500.0, 10_000.0])),
        outputs=tuple(outs),
        inputs=(InputLimit(-10, 10, 0.0),),
        travel=(-1.0, 1.0),
        exclusive=((0, 1),) if n >= 2 else (),
        exclusive_above=draw(st.floats(0, 10)),
        stuck_samples=draw(st.sampled_from([0, 5])),
        stuck_motion=0.5,
        loop_margin=0.01,
    )


def _check(cfg: InterlockConfig, before: list[float], after: list[float]) -> None:
    for i, o in enumerate(cfg.outputs):
        assert o.low <= after[i] <= o.high
        step = o.slew / cfg.sample_rate
        assert abs(after[i] - before[i]) <= step * (1 + 1e-12) + 1e-12 or after[i] == o.safe


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    cfg=configs(),
    steps=st.lists(
        st.tuples(
            floats, floats, st.lists(floats, min_size=3, max_size=3), st.sampled_from(["", "arm", "disarm"])
        ),
        max_size=60,
    ),
)
def test_no_input_sequence_moves_an_output_out_of_its_clamp_or_faster_than_its_slew(
    cfg: InterlockConfig, steps: list[tuple[float, float, list[float], str]]
) -> None:
    il = Interlocks(cfg)
    n = len(cfg.outputs)
    before = cfg.safe.tolist()
    for k, (volts, position, request, command) in enumerate(steps):
        if command == "arm":
            try:
                il.arm()
            except ArmRefusedError:
                assert il.persisting() is not None
        elif command == "disarm":
            il.disarm()
        out = il.gate(
            k, [volts], position, request[:n], lateness=abs(volts) * 1e-3 if math.isfinite(volts) else 0
        )
        after = out.tolist()
        _check(cfg, before, after)
        if il.tripped or not il.armed:
            assert after == cfg.safe.tolist()
        before = after


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    readings=st.lists(st.one_of(st.none(), floats), min_size=1, max_size=80),
    bal=st.floats(0.0, 10.0, exclude_min=True),  # the parameter model's bounds: positive gains
    k=st.floats(0.0, 1e6, exclude_min=True),
    k_mo=st.floats(0.0, 10.0, exclude_min=True),
    setpoint=st.floats(-2e-3, 2e-3),
)
def test_no_sensor_sequence_or_controller_parameters_break_the_clamp_or_slew_of_a_station(
    readings: list[float | None], bal: float, k: float, k_mo: float, setpoint: float
) -> None:
    """The real pipeline: SimulatedDaq -> calibration -> balance controller with any parameters ->
    interlocks; ``None`` lets the simulated sensor through, a float replaces its reading."""
    rig = load_rig("thesis-solenoid")
    rig = rig.model_copy(
        update={
            "controller": rig.controller.model_copy(
                update={"name": "balance", "params": {"bal": bal, "k": k, "k_mo": k_mo}}
            )
        }
    )
    st_, daq = station(rig=rig)
    cfg = st_.interlocks.config
    st_.run(2)
    with contextlib.suppress(ArmRefusedError):
        st_.arm()
    st_.set_setpoint(setpoint)
    before = daq.written.tolist()
    for r in readings:
        daq.clear()
        if r is not None:
            daq.inject("fotonic", "value", r)
        st_.step()
        after = daq.written.tolist()
        _check(cfg, before, after)
        before = after


def test_stuck_capacitance_sensor_trips_the_piezo_while_its_integrator_ramps() -> None:
    st, daq = armed("thesis-piezo", settle=100)
    daq.inject("ade", "stuck")
    st.set_setpoint(1e-6)
    k, s = samples_to_trip(st, 2000)
    assert st.interlocks.trip is not None and st.interlocks.trip.cause == Cause.SENSOR_STUCK
    assert k <= 2 * st.interlocks.config.stuck_samples and s.outputs.tolist() == [0.0]


def test_healthy_piezo_moves_never_look_stuck() -> None:
    st, _ = armed("thesis-piezo", settle=100)
    for r in (1e-6, 0.0, 2e-6, -1e-6):
        st.set_setpoint(r)
        st.run(400)
    assert not st.interlocks.tripped
