"""A controller that runs on measurements from outside, one sample at a time (real or emulated I/O).

:class:`simulation.loop.Loop` runs a controller fused with its simulated plant. A rig with real I/O
needs the controller alone: :class:`DiscreteController` steps a design compiled for the rig's rate
(:class:`simulation.compiled.ControllerImage`: kernel vector, discretised reference model, shaper) on a
measured position, through the simulation library's controller kernel
(:func:`simulation.kernel.controller_step`) and shaper (:class:`simulation.shapers.StaircaseShaper`).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from hardware.io import FloatArray
from simulation import kernel
from simulation.compiled import ControllerImage
from simulation.shapers import Impulses, StaircaseShaper


class DiscreteController:
    """One controller at ``sample_rate`` Hz on a measured position; outputs in plant units.

    ``low`` and ``high`` bound each output (plant units) inside the kernel, which also stops the
    integrators from winding up against them; pass the interlock clamps converted to plant units.
    """

    def __init__(
        self, image: ControllerImage, sample_rate: float, low: npt.ArrayLike, high: npt.ArrayLike
    ) -> None:
        self.image = image
        self.sample_rate = float(sample_rate)
        self.low = np.ascontiguousarray(low, dtype=np.float64)
        self.high = np.ascontiguousarray(high, dtype=np.float64)
        self._cp = np.ascontiguousarray(image.cp, dtype=np.float64).copy()
        self._cs = np.zeros(kernel.state_size(image.kind, image.stages))
        self._u = np.zeros(self.low.shape[0])
        self._xm = np.zeros(image.order)
        self._shaper = StaircaseShaper(Impulses(image.times, image.amplitudes), self.sample_rate, 0.0)

    @property
    def name(self) -> str:
        """Controller name."""
        return self.image.name

    def model_position(self) -> float:
        """Output of the reference model (m), NaN without one."""
        return float(self.image.cm @ self._xm) if self.image.order else float("nan")

    def reset(self, y: float, setpoint: float, u_prev: npt.ArrayLike | None = None) -> None:
        """Start from the measured position ``y`` (m), the shaper holding ``setpoint`` (m).

        With ``u_prev`` (plant units) the integrator of a linear controller is preset so its first
        output continues ``u_prev`` (bumpless), as :meth:`simulation.loop.Loop.switch` does; the filter
        stages start at rest under the output before them.
        """
        self._xm = self.image.rest_state(y)
        self._shaper.reset(setpoint)
        ym = self.model_position() if self.image.order else 0.0
        self._cs = self.image.start_state(setpoint, y, ym, self.low, self.high)
        if u_prev is not None:
            prev = np.asarray(u_prev, dtype=np.float64)
            self.image.preset_integrator(self._cs, prev, setpoint, y, ym, self.low, self.high)

    def command(self, setpoints: npt.ArrayLike) -> FloatArray:
        """Shaped set points (m) of a block of raw set points (m); call once per block, in order."""
        return self._shaper.process(np.ascontiguousarray(setpoints, dtype=np.float64))

    def step(self, command: float, y: float) -> FloatArray:
        """One sample: the outputs (plant units) for the shaped set point ``command`` and measurement
        ``y`` (m)."""
        im = self.image
        ym = float(im.cm @ self._xm) if im.order else 0.0
        kernel.controller_step(im.kind, self._cp, self._cs, command, y, ym, self.low, self.high, self._u)
        if im.order:
            self._xm = im.ad @ self._xm + im.bd * command
        return self._u.copy()
