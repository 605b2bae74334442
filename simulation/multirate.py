"""A multi-rate loop in one compiled kernel: each controller channel samples one of the plant's outputs at
its own rate and drives its own plant inputs (the hybrid stage's solenoids at 500 Hz to 10 kHz, its piezo
at 10 kHz), every output recorded at the base rate.

Each channel's reference model is discretised at the channel's rate and stepped at its samples.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from simulation import kernel
from simulation.channels import Channel
from simulation.compiled import ControllerImage
from simulation.plants.base import FloatArray, PlantModel
from simulation.shapers import StaircaseShaper


@dataclass(frozen=True)
class MultiRateBlock:
    """Samples of one block at the base rate: every named output (m), each channel's reference-model output
    (samples x channels, m; 0 without a model) and the inputs the plant received (samples x inputs)."""

    t: FloatArray
    outputs: dict[str, FloatArray]
    model_position: FloatArray
    control: FloatArray
    tripped: bool


class MultiRateLoop:
    """Plant + channels at base rate ``sample_rate`` (Hz), from the plant's state ``x0`` with inputs ``u0``
    held (plant units) until a channel first writes them; ``seed`` seeds the sensors' noise."""

    def __init__(
        self,
        plant: PlantModel,
        channels: Sequence[Channel],
        sample_rate: float,
        x0: FloatArray,
        u0: FloatArray | None = None,
        seed: int = 0,
    ) -> None:
        if not (np.isfinite(sample_rate) and sample_rate > 0):
            raise ValueError("sample_rate: must be a positive number of Hz")
        names = [name for name, _ in plant.output_rows or (("position", plant.c),)]
        owned = np.zeros(plant.n_inputs, dtype=int)
        for k, ch in enumerate(channels):
            if ch.measure not in names:
                raise ValueError(f"channels.{k}.measure: {ch.measure!r} is not one of {', '.join(names)}")
            if ch.every < 1:
                raise ValueError(f"channels.{k}.every: must be at least 1")
            if not (np.isfinite(ch.resolution) and ch.resolution >= 0.0):
                raise ValueError(f"channels.{k}.resolution: must be a finite step >= 0 m")
            if not (np.isfinite(ch.noise_std) and ch.noise_std >= 0.0):
                raise ValueError(f"channels.{k}.noise_std: must be a finite rms >= 0 m")
            if ch.first_input < 0 or ch.first_input + ch.n_inputs > plant.n_inputs:
                raise ValueError(f"channels.{k}.first_input: inputs beyond the plant's {plant.n_inputs}")
            for j, (index, gain) in enumerate(ch.feed):
                if not (0 <= index < plant.n_inputs and np.isfinite(gain)):
                    raise ValueError(
                        f"channels.{k}.feed.{j}: needs one of the {plant.n_inputs} inputs, a finite gain"
                    )
            owned[ch.first_input : ch.first_input + ch.n_inputs] += 1
        if np.any(owned > 1):
            raise ValueError("channels: two channels drive the same plant input")
        self.plant, self.channels = plant, tuple(channels)
        self.sample_rate = float(sample_rate)
        self.dt = 1.0 / self.sample_rate
        self.nsub = plant.substeps(self.sample_rate)
        self.names = tuple(names)
        self._rows = np.ascontiguousarray(
            np.array([row for _, row in plant.output_rows] if plant.output_rows else [plant.c], dtype=float)
        )
        images = [ControllerImage.from_design(ch.design, self.sample_rate / ch.every) for ch in channels]
        width = max((image.cp.shape[0] for image in images), default=1)
        self._cps = np.zeros((len(channels), width))
        for k, image in enumerate(images):
            self._cps[k, : image.cp.shape[0]] = image.cp
        width = max((kernel.state_size(im.kind, im.stages) for im in images), default=kernel.state_size(0, 0))
        self._css = np.zeros((len(channels), width))
        self._kinds = np.array([image.kind for image in images], dtype=np.int64)
        self._every = np.array([ch.every for ch in channels], dtype=np.int64)
        self._measure = np.array([names.index(ch.measure) for ch in channels], dtype=np.int64)
        self._feed = np.zeros((len(channels), plant.n_inputs))
        for k, ch in enumerate(channels):
            for index, gain in ch.feed:
                self._feed[k, index] += gain
        self._quant = np.array([ch.resolution for ch in channels], dtype=float)
        self._noise_std = np.array([ch.noise_std for ch in channels], dtype=float)
        self._rng = np.random.default_rng(seed)
        self._first = np.array([ch.first_input for ch in channels], dtype=np.int64)
        self._count = np.array([ch.n_inputs for ch in channels], dtype=np.int64)
        self.x = np.array(x0, dtype=float)
        self._u = np.zeros(plant.n_inputs) if u0 is None else np.array(u0, dtype=float)
        # each shaper and reference model starts at its channel's reading
        y0 = self._rows @ self.x
        reading = y0[self._measure] - self._feed @ self._u
        order = max((image.order for image in images), default=0)
        self._orders = np.array([image.order for image in images], dtype=np.int64)
        self._ams = np.zeros((len(channels), order, order))
        self._bms = np.zeros((len(channels), order))
        self._cms = np.zeros((len(channels), order))
        self._xms = np.zeros((len(channels), order))
        for k, (image, y) in enumerate(zip(images, reading, strict=True)):
            o = image.order
            self._ams[k, :o, :o], self._bms[k, :o], self._cms[k, :o] = image.ad, image.bd, image.cm
            self._xms[k, :o] = image.rest_state(float(y))
            ym = float(image.cm @ self._xms[k, :o]) if o else 0.0
            f, count = channels[k].first_input, channels[k].n_inputs
            lo, hi = plant.input_low[f : f + count], plant.input_high[f : f + count]
            start = image.start_state(float(y), float(y), ym, lo, hi)
            self._css[k, : start.shape[0]] = start
        self._shapers = [
            StaircaseShaper(ch.design.shaper, self.sample_rate, float(y))
            for ch, y in zip(channels, reading, strict=True)
        ]
        self._aux = kernel.friction_state(plant.kind)
        self.samples = 0
        self.tripped = False

    def controller_state(self, k: int) -> FloatArray:
        """A copy of channel ``k``'s controller state (the kernel's ``CS_*`` and ``RS_*`` slots)."""
        state: FloatArray = self._css[k].copy()
        return state

    def run(self, setpoints: FloatArray, noise: FloatArray | None = None) -> MultiRateBlock:
        """Run one block: ``setpoints`` (samples x channels, m) are each channel's raw set points, shaped by
        its design's shaper at the base rate; a channel reads its set point at its own samples. ``noise``
        (samples x channels, m) is added to each channel's readings; by default it is drawn from each
        channel's ``noise_std``. Blocks of any length give the same trace (the channels keep their phase)."""
        r_raw = np.asarray(setpoints, dtype=float)
        if r_raw.ndim != 2 or r_raw.shape[1] != len(self.channels):
            raise ValueError(f"setpoints: must be samples x channels ({len(self.channels)})")
        n = r_raw.shape[0]
        r = np.empty((n, len(self.channels)))
        for k, shaper in enumerate(self._shapers):
            r[:, k] = shaper.process(r_raw[:, k])
        if noise is not None:
            noise = np.ascontiguousarray(noise, dtype=float)
            if noise.shape != (n, len(self.channels)):
                raise ValueError(f"noise: must be samples x channels, {(n, len(self.channels))}")
        elif np.any(self._noise_std > 0):
            noise = self._rng.normal(0.0, 1.0, (n, len(self.channels))) * self._noise_std
        else:
            noise = np.zeros((0, len(self.channels)))
        out = np.empty((n, self._rows.shape[0]))
        u_out = np.empty((n, self.plant.n_inputs))
        ym_out = np.empty((n, len(self.channels)))
        done = 0
        if not self.tripped:
            done = kernel.run_channels(
                self.plant.kind,
                self.plant.p,
                self.x,
                self._aux,
                self._rows,
                self.dt,
                self.nsub,
                self._kinds,
                self._cps,
                self._css,
                self._every,
                self.samples,
                self._measure,
                self._feed,
                self._quant,
                noise,
                self._first,
                self._count,
                self.plant.input_low,
                self.plant.input_high,
                self._orders,
                self._ams,
                self._bms,
                self._cms,
                self._xms,
                self._u,
                np.ascontiguousarray(r),
                out,
                ym_out,
                u_out,
            )
        self.tripped = self.tripped or done < n
        t: FloatArray = (self.samples + np.arange(done, dtype=float)) * self.dt
        self.samples += done
        outputs = {name: out[:done, k] for k, name in enumerate(self.names)}
        return MultiRateBlock(t, outputs, ym_out[:done], u_out[:done], self.tripped)
