"""A rig of the simulation library: the plant and controller run block by block by
:class:`simulation.loop.Loop`, behind a position-referred sensor model. Faults (sensor NaN, stuck
sensor, converter timeout), disturbances (plant parameters, sensor noise) and slow motion are its own.

A trip's ``cause`` is the fault behind it (``sensor_nan``, ``sensor_stuck``, ``converter_timeout``),
``diverging_state`` or ``estop``; an arm is refused while an observable cause persists: a NaN reading,
a converter that times out, or a reading stuck where the sensor's noise should move it.

The stuck-sensor check (``stuck`` of the configuration) trips an armed rig whose reading stayed
bit-identical for ``window`` s while the outputs moved by ``motion`` in total (summed |change|, plant
input units; a push-pull pair by its difference) in the older half of that window (the newer half
gives the stage time to answer), or for as long as the sensor's noise makes a healthy reading's repeat
unlikely (below 1e-12; noise at least half the quantisation step; at least the window). A noiseless
sensor on a stage held by friction at rest reads exactly constant too, but its outputs rest: it does
not trip. The check names the sample it fired at, and the outputs are safe from the next sample on: the
block runs again from its start up to that sample (a stuck sensor also makes the state diverge, later in
the block: the stuck sensor is then the first cause).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from pydantic import ValidationError

from backend.rigs.config import RigConfig
from backend.rigs.rig import INTERNALS, CommandError, FloatArray, Rig, channel_block
from simulation.catalog import field_error, resolve
from simulation.controllers import ControllerDesign
from simulation.identify.excitation import Limits
from simulation.identify.experiment import input_direction, limits_of
from simulation.loop import Loop, Measurement
from simulation.plants import PLANTS, build_plant
from simulation.plants.base import PlantModel

FAULTS = ("sensor_nan", "sensor_stuck", "converter_timeout")
DISTURBANCE_SPAN = 1000.0
"""A disturbance moves a plant parameter at most this factor from the rig's configured value."""


class SimulatedRig(Rig):
    """One simulated rig (see the module docstring)."""

    internals = INTERNALS

    config: RigConfig

    def __init__(self, config: RigConfig) -> None:
        plant, design = resolve(config.plant, config.controller)
        super().__init__(config, plant, config.plant, design, config.sample_rate)
        self._plant_params = self._configured = plant.params
        self.safe = np.array(config.safe_outputs, dtype=float)
        travel = max(abs(config.travel[0]), abs(config.travel[1]))
        self.loop = Loop(
            plant, design, self.rate, config.initial_position, _measurement(config), limit=2.0 * travel
        )
        self.loop.hold(self.safe)
        self.time_scale = config.time_scale
        self._faults: dict[str, int] = {}
        self._stuck_window = round(config.stuck.window * self.rate)
        # the stuck check: the last reading, how long it has not changed, the outputs' recent motion
        self._reading = math.nan
        self._unchanged = 0
        self._motion = np.zeros(self._stuck_window)  # the outputs' motion in the window's last samples
        self._direction = input_direction(plant)

    @property
    def plant(self) -> PlantModel:
        """The plant model currently simulated (disturbances replace it)."""
        return self.loop.plant

    @property
    def samples(self) -> int:
        """Index of the next sample."""
        return self.loop.samples

    def _position(self) -> float:
        return self.loop.measured

    def _outputs(self) -> list[float]:
        return [float(v) for v in self.loop.outputs]

    def _close(self) -> None:
        self.loop.hold(self.safe)

    plays_excitation = True

    def _excitation_limits(self) -> Limits:
        """The loop's clamps and the rig's travel about the set point and the present outputs."""
        return dataclasses.replace(
            limits_of(self.loop), operating_position=self.setpoint, travel=self.config.travel
        )

    # ---- the loop ----------------------------------------------------------------------------------

    def _run_block(self) -> tuple[int, FloatArray]:
        n = self.block_samples
        first = self.loop.samples
        noise = np.full(n, np.nan) if "sensor_nan" in self._faults else None
        before = self.loop.outputs
        setpoints, injection = np.full(n, self.setpoint), None
        playback = self._playback
        if playback is not None:
            values = playback.take(n)
            if playback.signal.params.injection == "setpoint":
                setpoints += values
            else:
                injection = np.outer(values, self._direction)
        # a stuck sensor is found after the block ran: its start is kept to run it again up to that sample
        watch = self.armed and self._stuck_window > 0
        saved = (self.loop.save(), self._reading, self._unchanged, self._motion) if watch else None
        block = self.loop.run(setpoints, noise, injection)
        played = done = len(block.t)
        if block.tripped:
            self.loop.hold(self.safe)
            self.loop.tripped = False
            if not np.all(np.isfinite(self.loop.x)) or abs(self.loop.position) > self.loop.limit:
                self.loop.x = self.plant.rest_state(self.config.initial_position, self.safe)
            block = _concat(block, self.loop.run(np.full(n - done, self.setpoint)))
        stuck = self._follow_reading(
            block.measured, np.vstack([before, block.control]), done if self.armed else 0
        )
        if stuck is not None:  # the first cause: a stuck sensor also makes the state diverge, later
            assert saved is not None  # found only while armed with a window
            played = stuck[0] + 1
            state, self._reading, self._unchanged, self._motion = saved
            self.loop.restore(state)
            block = self.loop.run(
                setpoints[:played],
                None if noise is None else noise[:played],
                None if injection is None else injection[:played],
            )
            self.loop.hold(self.safe)  # safe from the next sample on
            block = _concat(block, self.loop.run(np.full(n - played, self.setpoint)))
            self._follow_reading(block.measured, np.vstack([before, block.control]), 0)
            self._trip(stuck[1], first + stuck[0], cause="sensor_stuck")
        elif block.tripped:
            cause = "sensor_nan" if "sensor_nan" in self._faults else "diverging_state"
            self._trip(
                "non-finite or diverging state" if done < n else "diverging state", first + done, cause=cause
            )
        if playback is not None:
            playback.record(block.setpoint[:played], block.control[:played], block.measured[:played])
        model = block.model_position if block.model_position is not None else block.command
        data = channel_block(block.measured, block.command, model, block.control, block.internals)
        self._tick_faults(n)
        return first, data

    @property
    def _noise_samples(self) -> int | None:
        """How long a healthy reading may repeat: until the chance of that is below 1e-12 (the sensor's
        noise at least half its quantisation step), at least the window; None when the noise does not
        move the reading reliably."""
        m = self.loop.measurement
        if not (m.noise_std > 0 and m.noise_std >= 0.5 * m.resolution):
            return None
        repeat = _repeat_chance(m.noise_std, m.resolution)
        samples = 2 if repeat == 0.0 else 1 + math.ceil(math.log(1e-12) / math.log(repeat))
        return max(self._stuck_window, samples)

    def _follow_reading(self, reading: FloatArray, outputs: FloatArray, armed: int) -> tuple[int, str] | None:
        """Follow how long the reading has not changed and how the outputs (one row before the block's,
        then one per sample) moved; the first of the ``armed`` samples at which the reading counts as
        stuck (the module docstring's criterion), with why, or None."""
        n, window = reading.shape[0], self._stuck_window
        if n == 0:
            return None
        index = np.arange(n)
        same = reading == np.concatenate([[self._reading], reading[:-1]])
        start = np.maximum.accumulate(np.where(same, -1, index))  # where each value began (-1: before)
        run = np.where(start < 0, self._unchanged + index + 1, index - start + 1)
        drive = outputs[:, :1] - outputs[:, 1:2] if self.config.stuck.push_pull else outputs
        motion = np.concatenate([self._motion, np.abs(np.diff(drive, axis=0)).sum(axis=1)])
        self._reading, self._unchanged = float(reading[-1]), int(run[-1])
        self._motion = motion[len(motion) - window :]
        if not window or not armed:
            return None
        # the output motion in the older half of the window ending at each sample (the newer half gives
        # the stage time to answer)
        total = np.concatenate([[0.0], np.cumsum(motion)])
        end = index + window  # each sample's place in ``motion``
        older = total[end - window + max(1, window // 2) + 1] - total[end - window + 1]
        driven = (run >= window) & (older >= self.config.stuck.motion)
        quiet = self._noise_samples
        hits = np.flatnonzero((driven | (run >= quiet if quiet is not None else False))[:armed])
        if not hits.size:
            return None
        k = int(hits[0])
        why = f"the outputs moved {older[k]:.3g} before" if driven[k] else "its noise should have moved it"
        return k, f"sensor stuck: the reading stayed at {reading[k]:.6g} m for {run[k]} samples while {why}"

    def _tick_faults(self, n: int) -> None:
        for kind in list(self._faults):
            self._faults[kind] -= n
            if self._faults[kind] <= 0:
                del self._faults[kind]
                if kind == "sensor_stuck":
                    self.loop.set_sensor_stuck(False)
                self._event("fault_cleared", kind=kind)

    # ---- command hooks (loop thread) ----------------------------------------------------------------

    def _apply_controller(self, design: ControllerDesign, prepared: Any, *, retune: bool) -> None:
        if self.armed:
            (self.loop.retune if retune else self.loop.switch)(design)

    def _plant_with(self, model: PlantModel) -> PlantModel:
        """The plant simulated: a design model does not change it."""
        return self.plant

    def _persisting(self) -> tuple[str, str] | None:
        """An active NaN or converter fault, or a reading stuck where the noise should move it."""
        for kind, why in (
            ("sensor_nan", "the sensor reads NaN"),
            ("converter_timeout", "the converter does not answer"),
        ):
            if kind in self._faults:
                return kind, f"{why} ({self._faults[kind] / self.rate:.3g} s more)"
        quiet = self._noise_samples
        if self._stuck_window and quiet is not None and self._unchanged >= quiet:
            return "sensor_stuck", f"the reading has not changed for {self._unchanged} samples"
        return None

    def _apply_arm(self) -> None:
        self.loop.setpoint = self.setpoint  # the measured position: the shaper starts there
        self.loop.switch(self.design)

    def _apply_disarm(self) -> None:
        self.loop.hold(self.safe)

    def _apply_estop(self) -> None:
        self.loop.hold(self.safe)

    # ---- simulation-only commands --------------------------------------------------------------------

    def inject_fault(self, kind: str, duration: float, who: str) -> dict[str, Any]:
        """Inject a fault for ``duration`` s: sensor NaN, stuck sensor, converter timeout."""
        if kind not in FAULTS:
            raise CommandError("kind", f"unknown fault {kind!r}; known: {', '.join(FAULTS)}")
        if not (math.isfinite(duration) and 0 < duration <= 3600):
            raise CommandError("duration", "must be between 0 and 3600 s")

        def apply() -> dict[str, Any]:
            self._faults[kind] = max(1, round(duration * self.rate))
            if kind == "sensor_stuck":
                self.loop.set_sensor_stuck(True)
            elif kind == "converter_timeout":
                self.loop.hold(self.safe)
                self._trip("converter timeout", self.loop.samples, cause="converter_timeout")
            self._event("fault", kind=kind, duration=duration)
            return self._accepted("fault", who, None, {"kind": kind, "duration": duration})

        return self._submit(apply)

    def set_disturbance(self, changes: dict[str, Any], who: str) -> dict[str, Any]:
        """Change the simulated plant's parameters (friction, drift) or the sensor noise; state is kept.
        The noise lies between 0 and the travel span; a plant parameter within :data:`DISTURBANCE_SPAN`
        of its configured value, with its sign."""
        noise = changes.pop("noise_std", None)
        span = self.config.travel[1] - self.config.travel[0]
        if noise is not None and not (
            isinstance(noise, (int, float)) and math.isfinite(noise) and 0 <= noise <= span
        ):
            raise CommandError("noise_std", f"must lie between 0 and the travel span, {span:.6g} m")
        for key, value in changes.items():
            self._check_disturbance(key, value)
        model = PLANTS[self.plant.name][0]
        try:
            params = model.model_validate({**self._plant_params.model_dump(), **changes})
        except ValidationError as e:
            error = field_error(e)
            raise CommandError(error.field, error.detail) from None
        plant = build_plant(self.plant.name, params)

        check = self._sampled_check(self.design, plant)

        def apply() -> dict[str, Any]:
            old = {**self._plant_params.model_dump(), "noise_std": self.loop.measurement.noise_std}
            self._plant_params = params
            self.loop.plant = plant
            self.stability = check
            if noise is not None:
                self.loop.measurement = dataclasses.replace(self.loop.measurement, noise_std=float(noise))
            new = {**params.model_dump(), "noise_std": self.loop.measurement.noise_std}
            self._event("disturbance", changes={**changes, **({} if noise is None else {"noise_std": noise})})
            return self._accepted("disturbance", who, old, new)

        return self._submit(apply)

    def _check_disturbance(self, key: str, value: Any) -> None:
        """A number for a numeric plant parameter lies between 0 and :data:`DISTURBANCE_SPAN` times its
        configured value (a physical quantity keeps its sign; the model's own bounds still apply)."""
        configured = getattr(self._configured, key, None)
        if isinstance(configured, bool) or not isinstance(configured, (int, float)):
            return  # a switch (hysteresis, creep), an unknown key (the model refuses it) or None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return  # the model's own validation names a wrong type
        low, high = sorted((0.0, configured * DISTURBANCE_SPAN))
        if not (math.isfinite(value) and low <= value <= high):
            extra = type(self._configured).model_fields[key].json_schema_extra
            unit = extra.get("unit", "") if isinstance(extra, dict) else ""
            raise CommandError(
                key,
                f"must lie between {low:.6g} and {high:.6g} {unit} ({DISTURBANCE_SPAN:g} times this "
                f"rig's configured {configured:.6g} {unit})",
            )

    def set_time_scale(self, scale: float, who: str) -> dict[str, Any]:
        """Run slower than real time (``scale`` wall seconds per simulated second, 1 to 1000)."""
        if not (math.isfinite(scale) and 1.0 <= scale <= 1000.0):
            raise CommandError("time_scale", "must be between 1 and 1000")

        def apply() -> dict[str, Any]:
            old, self.time_scale = self.time_scale, float(scale)
            return self._accepted("time_scale", who, old, scale)

        return self._submit(apply)

    # ---- status ------------------------------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        """The common status, with the simulation's faults and sensor noise."""
        return {
            **super().status(),
            "faults": sorted(self._faults),
            "noise_std": self.loop.measurement.noise_std,
            "stuck_check": self._stuck_status(),
        }

    def _stuck_status(self) -> dict[str, Any]:
        """The stuck-sensor check: window (s, 0: off), the output motion that counts as driven (plant
        input units), and how long a noisy reading may repeat (s; None: the noise does not tell)."""
        quiet = self._noise_samples
        return {
            "window": self._stuck_window / self.rate,
            "motion": self.config.stuck.motion,
            "quiet": None if quiet is None else quiet / self.rate,
        }


def _measurement(config: RigConfig) -> Measurement:
    s = config.sensor
    return Measurement(s.bandwidth, s.noise_std, s.resolution, s.seed)


def _repeat_chance(noise_std: float, resolution: float) -> float:
    """The largest chance that two readings of a resting position repeat: the sum of the squared
    probabilities of the quantisation steps under Gaussian noise (``noise_std`` m rms, ``resolution`` m;
    0 without quantisation), the position centred in a step."""
    if resolution <= 0:
        return 0.0
    half = 0.5 * resolution / (noise_std * math.sqrt(2.0))
    steps = range(-math.ceil(8 * noise_std / resolution) - 1, math.ceil(8 * noise_std / resolution) + 2)
    return sum((0.5 * (math.erf((2 * k + 1) * half) - math.erf((2 * k - 1) * half))) ** 2 for k in steps)


def _concat(a: Any, b: Any) -> Any:
    """Join two loop blocks (the part before a trip and the safe part after it)."""
    model = None
    if a.model_position is not None and b.model_position is not None:
        model = np.concatenate([a.model_position, b.model_position])
    elif a.model_position is not None or b.model_position is not None:
        model = np.concatenate(
            [
                a.model_position if a.model_position is not None else a.command,
                b.model_position if b.model_position is not None else b.command,
            ]
        )
    return dataclasses.replace(
        a,
        t=np.concatenate([a.t, b.t]),
        setpoint=np.concatenate([a.setpoint, b.setpoint]),
        command=np.concatenate([a.command, b.command]),
        position=np.concatenate([a.position, b.position]),
        measured=np.concatenate([a.measured, b.measured]),
        model_position=model,
        control=np.concatenate([a.control, b.control]),
        tripped=True,
        internals=np.concatenate([a.internals, b.internals]),
    )
