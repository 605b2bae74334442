"""A closed loop that runs block after block: the one code path of offline scenarios and live rigs.

The controller can be switched or retuned between any two blocks (a sample boundary) without
touching the plant's state; the new controller starts from the measured state (bumpless).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from simulation import kernel
from simulation.compiled import ControllerImage, settle_filters
from simulation.controllers.base import ControllerDesign
from simulation.params import Params
from simulation.plants.base import FloatArray, PlantModel
from simulation.shapers import StaircaseShaper


class HoldParams(Params):
    """The hold 'controller' has no parameters: its outputs are given."""


HOLD_PARAMS = HoldParams()
INTERNALS = ("integrator_e", "integrator_m", "output_unfiltered", "output_filtered")
"""The names of :attr:`Block.internals`' columns (``kernel.CS_IE`` ... ``CS_FILTERED``)."""


def internal_units(output_unit: str) -> tuple[str, ...]:
    """The units of :data:`INTERNALS`: m s for the integrators, ``output_unit`` (the controller output's,
    that of the plant's first input) for the outputs before and after the filter stages."""
    return ("m s", "m s", output_unit, output_unit)


@dataclass(frozen=True)
class Measurement:
    """The sensor seen by the controller, position-referred: first-order bandwidth (Hz, None:
    ideal), white noise (m rms) with a seed, quantisation step (m, 0: none)."""

    bandwidth: float | None = None
    noise_std: float = 0.0
    resolution: float = 0.0
    seed: int = 0


@dataclass(frozen=True)
class Block:
    """Samples of one block (samples, or samples x inputs for ``control``), SI units."""

    t: FloatArray
    setpoint: FloatArray
    command: FloatArray
    position: FloatArray
    measured: FloatArray
    model_position: FloatArray | None
    control: FloatArray
    tripped: bool
    internals: FloatArray
    """The controller's internals after each sample (samples x ``kernel.INTERNALS``): the integrators
    I_e and I_m (m s), the output before the filter stages and after them, unclamped (the controller
    output's unit; for balance control the differential drive k e, V)."""


@dataclass(frozen=True)
class LoopState:
    """A :class:`Loop` between two blocks (:meth:`Loop.save`): restored, the next block runs exactly as it
    did after the save (:meth:`Loop.restore`), whatever was switched, retuned or held since."""

    arrays: tuple[FloatArray, ...]
    samples: int
    setpoint: float
    tripped: bool
    rng: Mapping[str, Any]
    design: ControllerDesign
    shaper: StaircaseShaper


class Loop:
    """Plant + controller at a fixed ``sample_rate`` (Hz), starting at rest at ``initial_position`` (m)."""

    def __init__(
        self,
        plant: PlantModel,
        design: ControllerDesign,
        sample_rate: float,
        initial_position: float = 0.0,
        measurement: Measurement | None = None,
        limit: float | None = None,
        output_low: FloatArray | None = None,
        output_high: FloatArray | None = None,
    ) -> None:
        if not (np.isfinite(sample_rate) and sample_rate > 0):
            raise ValueError("sample_rate: must be a positive number of Hz")
        initial_position = float(initial_position)  # an int would make the sensor-state array integer
        self.plant = plant
        self.output_low = np.maximum(plant.input_low, -np.inf if output_low is None else output_low)
        self.output_high = np.minimum(plant.input_high, np.inf if output_high is None else output_high)
        self.sample_rate = float(sample_rate)
        self.dt = 1.0 / self.sample_rate
        self.nsub = plant.substeps(self.sample_rate)
        self.measurement = measurement or Measurement()
        self.limit = limit if limit is not None else 1e3 * max(abs(initial_position), 1e-3)
        self.samples = 0
        self.tripped = False
        self._rng = np.random.default_rng(self.measurement.seed)
        alpha = (
            1.0
            if self.measurement.bandwidth is None
            else 1.0 - np.exp(-2 * np.pi * self.measurement.bandwidth * self.dt)
        )
        self._meas = np.array([alpha, self.measurement.resolution, 0.0])
        self._mstate = np.array([initial_position, initial_position])
        self._aux = kernel.friction_state(plant.kind)
        self._u = np.zeros(plant.n_inputs)
        self._no_injection = np.zeros((0, plant.n_inputs))
        self.setpoint = float(initial_position)
        self.design = design
        self._install(design, initial_position)
        u_hold = self._hold_output(initial_position)
        self.x = plant.rest_state(initial_position, u_hold)
        self._u = u_hold

    @property
    def position(self) -> float:
        """True position of the plant, m."""
        return float(self.plant.c @ self.x)

    @property
    def measured(self) -> float:
        """Last filtered measurement (before noise and quantisation), m."""
        return float(self._mstate[0])

    def _install(self, design: ControllerDesign, y: float) -> ControllerImage:
        """Make ``design`` the running controller, its reference model and shaper starting at ``y``."""
        image = ControllerImage.from_design(design, self.sample_rate)
        self._cp = image.cp
        self._am, self._bm, self._cm = image.ad, image.bd, image.cm
        self._xm = image.rest_state(y)
        ym = float(self._cm @ self._xm) if self._xm.size else 0.0
        self._cs = image.start_state(self.setpoint, y, ym, self.output_low, self.output_high)
        self._shaper = StaircaseShaper(design.shaper, self.sample_rate, self.setpoint)
        self.design = design
        return image

    def _hold_output(self, y: float) -> FloatArray:
        """The controller's output at rest at ``y`` with the set point at ``y``."""
        u = np.zeros(self.plant.n_inputs)
        ym = float(self._cm @ self._xm) if self._xm.size else 0.0
        kernel.controller_step(
            self.design.kind,
            self._cp,
            self._cs.copy(),
            y,
            y,
            ym,
            self.output_low,
            self.output_high,
            u,
        )
        return u

    def switch(self, design: ControllerDesign) -> None:
        """Switch controller at the next sample: the reference model and shaper restart from the
        measured position, integrators are preset so the output continues where it was."""
        y = self.measured
        image = self._install(design, y)
        image.preset_integrator(self._cs, self._u, self.setpoint, y, y, self.output_low, self.output_high)

    def hold(self, outputs: FloatArray) -> None:
        """Hold the outputs at ``outputs`` (clamped) from the next sample on: a disarmed or tripped rig."""
        design = ControllerDesign("hold", kernel.CTRL_HOLD, np.asarray(outputs, dtype=float), HOLD_PARAMS)
        self._install(design, self.measured)

    @property
    def outputs(self) -> FloatArray:
        """The outputs applied during the last sample (one per plant input)."""
        return self._u.copy()

    _STATE = ("x", "_aux", "_u", "_mstate", "_cs", "_xm", "_cp", "_am", "_bm", "_cm")
    # the filter states are in ``_cs``, their coefficients in ``_cp``
    """The arrays of the plant's, the sensor's and the controller's state and of the running design."""

    def save(self) -> LoopState:
        """The loop as it stands: a few small copies (about 10 us)."""
        return LoopState(
            tuple(getattr(self, name).copy() for name in self._STATE),
            self.samples,
            self.setpoint,
            self.tripped,
            self._rng.bit_generator.state,
            self.design,
            copy.copy(self._shaper),  # its history is replaced, never changed in place
        )

    def restore(self, state: LoopState) -> None:
        """Go back to ``state`` (:meth:`save`): the next :meth:`run` gives the samples it gave after the
        save, the sensor's noise included."""
        for name, value in zip(self._STATE, state.arrays, strict=True):
            setattr(self, name, value.copy())
        self.samples, self.setpoint, self.tripped = state.samples, state.setpoint, state.tripped
        self._rng.bit_generator.state = state.rng
        self.design, self._shaper = state.design, copy.copy(state.shaper)

    def set_sensor_stuck(self, stuck: bool) -> None:
        """Freeze the measurement at its last value (a stuck-sensor fault) or release it."""
        self._meas[2] = 1.0 if stuck else 0.0

    def retune(self, design: ControllerDesign) -> None:
        """Replace the controller's parameters at the next sample, keeping its integrator and reference
        model states (same kind of controller); otherwise behaves like :meth:`switch`.

        Unchanged filter stages keep their states; changed ones restart at rest under the last output
        before the filters (exact at rest; a stage retuned during a motion starts from its DC state)."""
        if design.kind != self.design.kind or (design.reference is None) != (self.design.reference is None):
            self.switch(design)
            return
        cs, xm, old_filters = self._cs, self._xm, self._cp[kernel.FILTER_SLOTS.get(self.design.kind, 0) :]
        same_order = design.reference is None or (
            self.design.reference is not None and design.reference.a.shape == self.design.reference.a.shape
        )
        self._install(design, self.measured)
        if same_order:
            self._xm = xm
        self._cs[: kernel.CS_FILTER] = cs[: kernel.CS_FILTER]
        if np.array_equal(self._cp[kernel.FILTER_SLOTS.get(design.kind, 0) :], old_filters):
            self._cs[kernel.CS_FILTER :] = cs[kernel.CS_FILTER :]
        else:
            settle_filters(self._cp, design.kind, self._cs, float(cs[kernel.CS_RAW]))

    def run(
        self, setpoints: FloatArray, noise: FloatArray | None = None, injection: FloatArray | None = None
    ) -> Block:
        """Run one block: ``setpoints`` holds the raw set point (m) of each sample; ``injection``
        (samples x inputs, in the plant inputs' units) is added to the controller's outputs, which
        are clamped again (``Block.control`` is what the plant received)."""
        r_raw = np.ascontiguousarray(setpoints, dtype=float)
        n = r_raw.shape[0]
        if injection is None:
            inject = self._no_injection
        else:
            inject = np.ascontiguousarray(injection, dtype=float)
            if inject.shape != (n, self.plant.n_inputs):
                raise ValueError(f"injection: must be samples x inputs, {(n, self.plant.n_inputs)}")
        command = self._shaper.process(r_raw)
        if noise is None and self.measurement.noise_std > 0:
            noise = np.asarray(self._rng.normal(0.0, self.measurement.noise_std, n), dtype=float)
        pos, meas, ym = np.empty(n), np.empty(n), np.empty(n)
        u = np.empty((n, self.plant.n_inputs))
        internals = np.empty((n, kernel.INTERNALS))
        done = 0
        if not self.tripped:
            done = kernel.run(
                self.plant.kind,
                self.plant.p,
                self.x,
                self._aux,
                self.plant.c,
                self.dt,
                self.nsub,
                self.design.kind,
                self._cp,
                self._cs,
                self.output_low,
                self.output_high,
                self._am,
                self._bm,
                self._cm,
                self._xm,
                self._meas,
                self._mstate,
                np.zeros(0) if noise is None else np.ascontiguousarray(noise, dtype=float),
                inject,
                self.limit,
                command,
                pos,
                meas,
                ym,
                u,
                internals,
            )
        if done < n:
            self.tripped = True
        if done:
            self._u = u[done - 1].copy()
            self.setpoint = float(r_raw[done - 1])
        t: FloatArray = (self.samples + np.arange(done, dtype=float)) * self.dt
        self.samples += done
        return Block(
            t=t,
            setpoint=r_raw[:done],
            command=command[:done],
            position=pos[:done],
            measured=meas[:done],
            model_position=ym[:done] if self._xm.size else None,
            control=u[:done],
            tripped=self.tripped,
            internals=internals[:done],
        )
