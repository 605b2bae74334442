"""SimulatedDaq: a simulated stage behind the :class:`~hardware.io.Io` interface, at voltage level.

Inputs: the plant's position -> the sensor model (Fotonic (6.1), ADE 3800 with its bandwidth and
resolution, or linear) -> noise in volts -> the ADC (quantisation and rails). Outputs: the DAC ->
the amplifier (gain, bandwidth, saturation) -> plant units -> an optional latency of whole samples ->
the plant, held over the sample and integrated by :func:`simulation.kernel.advance`. Every model is
from :mod:`simulation.instruments`. A loop on a SimulatedDaq runs exactly the code a real rig runs.

Faults can be injected per input (NaN, inf, a fixed value, an offset, stuck), a read can be made to
block (a stalled driver), and a :class:`~hardware.io.VirtualClock` can serve a late tick.
"""

from __future__ import annotations

import collections
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from hardware.io import (
    FloatArray,
    InputChannel,
    IoError,
    OutputChannel,
    SampleClock,
    Tick,
    VirtualClock,
    check_write,
    safe_outputs,
)
from simulation import kernel
from simulation.instruments import Amplifier, Converter, Instrument, MeasurementNoise
from simulation.plants.base import PlantModel

FaultKind = Literal["nan", "inf", "value", "offset", "stuck"]


class LinearSensor:
    """A sensor without dynamics: position (m) quantised to ``resolution`` (m, 0: none), less
    ``offset`` (m), divided by ``sensitivity`` (m/V) into volts. Also the ADE 3800 when its bandwidth
    is already inside the plant model (see docs/models.md, "Live rigs")."""

    def __init__(self, sensitivity: float, resolution: float = 0.0, offset: float = 0.0) -> None:
        self.sensitivity = float(sensitivity)
        self.resolution = float(resolution)
        self.offset = float(offset)

    def process(self, block: FloatArray) -> FloatArray:
        """Volts of a block of positions (m)."""
        x = np.asarray(block, dtype=np.float64)
        if self.resolution > 0:
            x = np.round(x / self.resolution) * self.resolution
        return np.asarray((x - self.offset) / self.sensitivity, dtype=np.float64)

    def reset(self) -> None:
        """Stateless."""


@dataclass
class SimulatedInput:
    """One simulated input: its channel, sensor model (m -> V), noise (V rms) and ADC."""

    channel: InputChannel
    sensor: Instrument
    noise: MeasurementNoise
    converter: Converter


@dataclass
class SimulatedOutput:
    """One simulated output: its channel, DAC, amplifier, and the plant units per amplifier volt."""

    channel: OutputChannel
    converter: Converter
    amplifier: Amplifier
    per_amplifier_volt: float


class _Quantizer:
    """Scalar form of :meth:`Converter.process` (same lsb, code range and rounding), for the per-sample
    path: numpy on one-element arrays costs more than the arithmetic. Tested equal to Converter."""

    def __init__(self, converter: Converter) -> None:
        self.lsb = converter.lsb
        bits = converter.params.bits
        self.low, self.high = -(2 ** (bits - 1)), 2 ** (bits - 1) - 1

    def __call__(self, v: float) -> float:
        if v != v:  # NaN passes through as the lowest code, as np.clip/astype would not define it
            return math.nan
        code = round(v / self.lsb) if abs(v) < 1e300 else (self.high if v > 0 else self.low)
        return float(min(max(code, self.low), self.high) * self.lsb)


@dataclass
class _Fault:
    kind: FaultKind
    value: float


class SimulatedDaq:
    """The simulated stage at voltage level (see the module docstring).

    Parameters
    ----------
    plant : PlantModel
        The simulated plant (``simulation.plants``).
    sample_rate : float
        Sample rate in Hz; the plant is integrated over ``1 / sample_rate`` per sample.
    inputs, outputs : sequence
        The simulated channels, in the order the plant's position is sensed and its inputs are driven.
    initial_position : float
        Position of the plant at rest at start, m.
    latency : int
        Whole samples between a write and the plant seeing it, >= 0.
    clock : SampleClock, optional
        Paces :meth:`wait`; a :class:`VirtualClock` (never sleeps) by default.
    """

    def __init__(
        self,
        plant: PlantModel,
        sample_rate: float,
        inputs: Sequence[SimulatedInput],
        outputs: Sequence[SimulatedOutput],
        initial_position: float = 0.0,
        latency: int = 0,
        clock: SampleClock | None = None,
    ) -> None:
        if len(outputs) != plant.n_inputs:
            raise ValueError(f"outputs: {plant.name} has {plant.n_inputs} inputs, got {len(outputs)} outputs")
        if latency < 0:
            raise ValueError("latency: must be >= 0 samples")
        self.plant = plant
        self._rate = float(sample_rate)
        self._adc = [_Quantizer(i.converter) for i in inputs]
        self._dac = [_Quantizer(o.converter) for o in outputs]
        self._static = [o.amplifier.params.bandwidth is None for o in outputs]
        self.dt = 1.0 / self._rate
        self.nsub = plant.substeps(self._rate)
        self._inputs = tuple(inputs)
        self._outputs = tuple(outputs)
        self.initial_position = float(initial_position)
        self.latency = int(latency)
        self.clock: SampleClock = clock if clock is not None else VirtualClock(self._rate)
        self._faults: dict[int, _Fault] = {}
        self._stall = 0.0
        self._noise_buf = [np.zeros(0) for _ in self._inputs]
        self._noise_pos = [0 for _ in self._inputs]
        self._running = False
        self.x = np.zeros(plant.n_states)
        self._aux = kernel.friction_state(self.plant.kind)
        self._u = np.zeros(plant.n_inputs)
        self._fifo: collections.deque[FloatArray] = collections.deque()
        self._reading = np.zeros(len(self._inputs))
        self.written = safe_outputs(self.outputs)
        self.samples = 0
        self.tick = Tick(-1, 0.0)

    # ---- the Io interface ------------------------------------------------------------------------

    @property
    def inputs(self) -> tuple[InputChannel, ...]:
        """The input channels."""
        return tuple(i.channel for i in self._inputs)

    @property
    def outputs(self) -> tuple[OutputChannel, ...]:
        """The output channels."""
        return tuple(o.channel for o in self._outputs)

    @property
    def sample_rate(self) -> float:
        """Sample rate in Hz."""
        return self._rate

    def start(self) -> None:
        """Put the plant at rest at ``initial_position`` with the safe outputs and start the clock."""
        for i in self._inputs:
            i.sensor.reset()
            i.noise.reset()
        self._noise_buf = [np.zeros(0) for _ in self._inputs]
        self._noise_pos = [0 for _ in self._inputs]
        safe = safe_outputs(self.outputs)
        for o, v in zip(self._outputs, safe, strict=True):
            o.amplifier.reset(float(o.converter.process([v])[0]))
        self._u = self._plant_inputs(safe)
        self.x = self.plant.rest_state(self.initial_position, self._u)
        self._fifo = collections.deque([self._u.copy() for _ in range(self.latency)])
        self.written = safe
        self.samples = 0
        self._sense()
        self.clock.start()
        self._running = True

    def wait(self) -> Tick:
        """Integrate the plant over the last sample with the held outputs, then wait for the clock."""
        if not self._running:
            raise IoError("wait: the SimulatedDaq is not started")
        if self.tick.index >= 0:
            self._advance()
        self.tick = self.clock.wait()
        return self.tick

    def read(self) -> FloatArray:
        """ADC volts of the current sample, one per input (with injected faults)."""
        if self._stall > 0:
            stall, self._stall = self._stall, 0.0
            time.sleep(stall)
        out = self._reading.copy()
        for i, f in self._faults.items():
            if f.kind == "nan":
                out[i] = math.nan
            elif f.kind == "inf":
                out[i] = math.inf
            elif f.kind == "value":
                out[i] = f.value
            elif f.kind == "offset":
                out[i] += f.value
            else:  # stuck: the first faulty reading is kept
                if math.isnan(f.value):
                    f.value = float(out[i])
                out[i] = f.value
        return out

    def write(self, volts: npt.ArrayLike) -> None:
        """DAC volts of each output, held from now until the next write."""
        v = check_write(self.outputs, volts)
        self.written = v.copy()
        u = self._plant_inputs(v)
        if self.latency:
            self._fifo.append(u)
            self._u = self._fifo.popleft()
        else:
            self._u = u

    def stop(self, *, safe: bool) -> None:
        """Stop; with ``safe`` the safe outputs are written first."""
        if safe and self._running:
            self.write(safe_outputs(self.outputs))
        self._running = False

    # ---- simulation ------------------------------------------------------------------------------

    @property
    def position(self) -> float:
        """True position of the plant, m."""
        return float(self.plant.c @ self.x)

    @property
    def applied(self) -> FloatArray:
        """Plant inputs applied over the current sample (plant units)."""
        return self._u.copy()

    def inject(self, channel: int | str, kind: FaultKind, value: float = math.nan) -> None:
        """Make input ``channel`` (index or name) read NaN, inf, ``value``, its reading + ``value``, or
        stay stuck at its current reading, until :meth:`clear`."""
        index = self._index(channel)
        self._faults[index] = _Fault(kind, float(value) if kind in ("value", "offset") else math.nan)

    def clear(self, channel: int | str | None = None) -> None:
        """Remove the injected fault of one input, or of all."""
        if channel is None:
            self._faults.clear()
        else:
            self._faults.pop(self._index(channel), None)

    def stall(self, seconds: float) -> None:
        """Make the next :meth:`read` block for ``seconds`` s (a hung driver)."""
        self._stall = float(seconds)

    def _index(self, channel: int | str) -> int:
        if isinstance(channel, int):
            return channel
        for i, inp in enumerate(self._inputs):
            if inp.channel.name == channel:
                return i
        raise KeyError(f"no input named {channel!r}")

    def _plant_inputs(self, volts: FloatArray) -> FloatArray:
        u = np.empty(len(self._outputs))
        low, high = self.plant.input_low, self.plant.input_high
        for k, o in enumerate(self._outputs):
            dac = self._dac[k](float(volts[k]))
            if self._static[k]:  # Amplifier without bandwidth: gain and rails only
                a = o.amplifier.params
                amp = min(max(a.gain * dac, -a.saturation), a.saturation)
            else:
                amp = float(o.amplifier.process(np.array([dac]))[0])
            u[k] = min(max(amp * o.per_amplifier_volt, float(low[k])), float(high[k]))
        return u

    def _advance(self) -> None:
        kernel.advance(self.plant.kind, self.plant.p, self.x, self._u, self._aux, self.dt, self.nsub)
        self.samples += 1
        self._sense()

    def _noise(self, i: int) -> float:
        if self._noise_pos[i] >= self._noise_buf[i].shape[0]:
            self._noise_buf[i] = self._inputs[i].noise.process(np.zeros(1024))
            self._noise_pos[i] = 0
        value = float(self._noise_buf[i][self._noise_pos[i]])
        self._noise_pos[i] += 1
        return value

    def _sense(self) -> None:
        position = np.array([float(np.dot(self.plant.c, self.x))])
        for i, inp in enumerate(self._inputs):
            v = float(inp.sensor.process(position)[0]) + self._noise(i)
            self._reading[i] = self._adc[i](v)
