"""Factories from a rig file (:class:`~hardware.rigfile.RigFile`): its channels and calibrations, its
interlocks, its plant and controller, its I/O (simulated, NI-DAQmx or the target link) and the
:class:`~hardware.station.Station` that runs it. A file the factories cannot build from raises
:class:`~hardware.rigfile.ConfigError` naming the key. See docs/hardware.md.
"""

from __future__ import annotations

import math

import numpy as np

from hardware.calibration import Calibration, ChannelMap, DriveCal, FotonicCal, LinearCal
from hardware.control import DiscreteController
from hardware.interlocks import InputLimit, InterlockConfig, Interlocks, OutputLimit
from hardware.io import InputChannel, Io, OutputChannel, SoftwareClock
from hardware.link.host import TargetLink
from hardware.nidaq import NiDaqmx
from hardware.rigfile import (
    CapacitanceSensorConfig,
    ConfigError,
    FotonicSensorConfig,
    InputConfig,
    RigFile,
)
from hardware.simdaq import LinearSensor, SimulatedDaq, SimulatedInput, SimulatedOutput
from hardware.station import Station
from simulation.catalog import ControllerChoice, ScenarioError, resolve
from simulation.compiled import ControllerImage
from simulation.controllers.base import ControllerDesign
from simulation.instruments import (
    Amplifier,
    CapacitanceParams,
    CapacitanceSensor,
    Converter,
    ConverterParams,
    FotonicSensor,
    Instrument,
    MeasurementNoise,
    NoiseParams,
)
from simulation.plants.base import PlantModel


def input_channels(rig: RigFile) -> tuple[InputChannel, ...]:
    """The rig's analog inputs."""
    return tuple(InputChannel(c.name, c.physical, *c.range) for c in rig.inputs)


def output_channels(rig: RigFile) -> tuple[OutputChannel, ...]:
    """The rig's analog outputs."""
    return tuple(OutputChannel(c.name, c.physical, *c.range, safe=c.safe) for c in rig.outputs)


def _calibration(c: InputConfig) -> Calibration:
    s = c.sensor
    if isinstance(s, FotonicSensorConfig):
        return FotonicCal(s.params())
    if isinstance(s, CapacitanceSensorConfig):
        return LinearCal(scale=s.sensitivity)
    return LinearCal(scale=s.scale, offset=s.offset)


def channel_map(rig: RigFile) -> ChannelMap:
    """Channels and calibrations of the rig."""
    return ChannelMap(
        input_channels(rig),
        tuple(_calibration(c) for c in rig.inputs),
        output_channels(rig),
        tuple(DriveCal(c.scale, c.amplifier.params()) for c in rig.outputs),
        rig.position_index,
    )


def interlock_config(rig: RigFile) -> InterlockConfig:
    """The rig's interlocks."""
    il = rig.interlocks
    outs = [c.name for c in rig.outputs]
    return InterlockConfig(
        sample_rate=rig.sample_rate,
        outputs=tuple(
            OutputLimit(
                *(c.clamp or c.range),
                slew=math.inf if c.slew is None else c.slew,
                safe=c.safe,
                duty_rated=None if c.duty is None else c.duty.rated,
                duty_tau=1.0 if c.duty is None else c.duty.tau,
                duty_limit=1.0 if c.duty is None else c.duty.limit,
            )
            for c in rig.outputs
        ),
        inputs=tuple(
            InputLimit(*(c.valid or c.range), stuck_tolerance=c.stuck_tolerance) for c in rig.inputs
        ),
        output_names=tuple(outs),
        input_names=tuple(c.name for c in rig.inputs),
        position_input=rig.position_index,
        travel=il.travel,
        exclusive=tuple((outs.index(a), outs.index(b)) for a, b in il.exclusive),
        exclusive_above=math.inf if il.exclusive_above is None else il.exclusive_above,
        stuck_samples=il.stuck_samples,
        stuck_motion=il.stuck_motion,
        loop_margin=math.inf if il.loop_margin is None else il.loop_margin,
    )


def resolve_rig(
    rig: RigFile, controller: ControllerChoice | None = None
) -> tuple[PlantModel, ControllerDesign]:
    """The rig's simulated plant and its (default or given) controller design."""
    try:
        return resolve(rig.plant, controller or rig.controller)
    except ScenarioError as e:
        raise ConfigError(f"{rig.id}: {e.field}: {e.detail}") from None


def output_bounds(rig: RigFile, plant: PlantModel) -> tuple[np.ndarray, np.ndarray]:
    """Controller output bounds in plant units: the plant's input limits within the clamps."""
    lo, hi = [], []
    for k, c in enumerate(rig.outputs):
        a, b = sorted(v * c.scale for v in (c.clamp or c.range))
        lo.append(max(a, float(plant.input_low[k])))
        hi.append(min(b, float(plant.input_high[k])))
    return np.array(lo), np.array(hi)


def build_controller(rig: RigFile, design: ControllerDesign, plant: PlantModel) -> DiscreteController:
    """``design`` compiled at the rig's rate with the rig's output bounds."""
    lo, hi = output_bounds(rig, plant)
    return DiscreteController(ControllerImage.from_design(design, rig.sample_rate), rig.sample_rate, lo, hi)


def _sensor(c: InputConfig, rate: float) -> Instrument:
    s = c.sensor
    if isinstance(s, FotonicSensorConfig):
        return FotonicSensor(s.params())
    if isinstance(s, CapacitanceSensorConfig):
        if s.bandwidth == 0:
            return LinearSensor(s.sensitivity, s.resolution)
        params = CapacitanceParams(sensitivity=s.sensitivity, resolution=s.resolution, bandwidth=s.bandwidth)
        return CapacitanceSensor(params, sample_rate=rate)
    return LinearSensor(s.scale, 0.0, s.offset)


def simulated_io(rig: RigFile, *, realtime: bool | None = None) -> SimulatedDaq:
    """The rig's plant behind a SimulatedDaq at the rig's rate."""
    plant, _ = resolve_rig(rig)
    sim = rig.io.simulated
    pace = sim.realtime if realtime is None else realtime
    rate = rig.sample_rate
    inputs = [
        SimulatedInput(
            ch,
            _sensor(c, rate),
            MeasurementNoise(NoiseParams(std=c.noise, seed=c.seed)),
            Converter(ConverterParams(bits=c.bits, full_scale=max(abs(c.range[0]), abs(c.range[1])))),
        )
        for ch, c in zip(input_channels(rig), rig.inputs, strict=True)
    ]
    outputs = []
    for ch, c in zip(output_channels(rig), rig.outputs, strict=True):
        amp = c.amplifier.params()
        outputs.append(
            SimulatedOutput(
                ch,
                Converter(ConverterParams(bits=c.bits, full_scale=max(abs(c.range[0]), abs(c.range[1])))),
                Amplifier(amp, sample_rate=rate),
                c.scale / amp.gain,
            )
        )
    clock = SoftwareClock(rate) if pace else None
    return SimulatedDaq(plant, rate, inputs, outputs, rig.initial_position, sim.latency, clock)


def build_link(rig: RigFile, address: str | None = None) -> TargetLink:
    """The target link the rig file describes (``io.target``, or ``address``); connects when started."""
    t = rig.io.target
    return TargetLink(
        telemetry_timeout=t.telemetry_timeout,
        heartbeat=t.heartbeat,
        inputs=input_channels(rig),
        outputs=output_channels(rig),
        address=address or t.address,
        baudrate=t.baudrate,
    )


def build_io(rig: RigFile, kind: str | None = None) -> Io:
    """The rig's I/O (``kind`` overrides the file's ``io.kind``)."""
    which = kind or rig.io.kind
    if which == "simulated":
        return simulated_io(rig)
    if which == "nidaqmx":
        return NiDaqmx(
            rig.io.device,
            input_channels(rig),
            output_channels(rig),
            rig.sample_rate,
            rig.io.timing,
            rig.io.timeout,
        )
    if which == "target":
        return build_link(rig)
    raise ConfigError(f"{rig.id}: io.kind: unknown I/O {which!r}")


def build_station(rig: RigFile, io: Io | None = None, *, kind: str | None = None) -> Station:
    """A Station for the rig on ``io`` (default: :func:`build_io`), disarmed, not started."""
    if io is None and (kind or rig.io.kind) == "target":
        raise ConfigError(
            f"{rig.id}: io.kind: a target runs its own loop; drive it with hardware.link.host.TargetLink"
        )
    plant, design = resolve_rig(rig)
    chosen = io if io is not None else build_io(rig, kind)
    return Station(
        chosen,
        channel_map(rig),
        Interlocks(interlock_config(rig)),
        build_controller(rig, design, plant),
        setpoint=rig.initial_position,
        block=rig.block,
        stall_timeout=rig.interlocks.stall_timeout,
    )
