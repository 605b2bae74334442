"""A controller design compiled for one sample rate: the one place where the kernel vector gets its
sample period, the reference model its zero-order hold and a switch its bumpless integrator preset.

The simulated loop (:class:`simulation.loop.Loop`), the linear analysis (:mod:`simulation.analysis`) and
the hardware's station and target link (:mod:`hardware.control`) all build from it.
:class:`ControllerImage` is the compiled, plant-independent form (kernel kind and vector, shaper
impulses, discretised reference model): what the target link sends to a real-time target, which needs
no parameter models to run it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg

from simulation import filters, kernel
from simulation.controllers.base import ControllerDesign, LinearModel
from simulation.plants.base import FloatArray


def zoh(a: FloatArray, b: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """Zero-order-hold discretization ``(A_d, B_d)`` of ``x' = a x + b u`` at period ``dt`` (s); ``b`` is
    a vector (one input) or a matrix (states x inputs), and ``B_d`` has its shape."""
    n = a.shape[0]
    inputs = b.reshape(n, -1)
    m = np.zeros((n + inputs.shape[1], n + inputs.shape[1]))
    m[:n, :n], m[:n, n:] = a * dt, inputs * dt
    e = scipy.linalg.expm(m)
    return np.ascontiguousarray(e[:n, :n]), np.ascontiguousarray(e[:n, n:].reshape(b.shape))


def discretize(model: LinearModel, dt: float) -> tuple[FloatArray, FloatArray]:
    """:func:`zoh` of a single-input ``model`` at period ``dt`` (s)."""
    return zoh(model.a, model.b, dt)


def kernel_vector(design: ControllerDesign, dt: float) -> FloatArray:
    """A copy of ``design``'s kernel vector for sample period ``dt`` (s): the LINEAR kernel's integrators
    sum ``dt`` times the errors, and its filter stages become biquads at ``1 / dt`` (appended after the
    kind's slots; ValueError naming ``filters...`` for a stage at or above Nyquist or on a kernel
    without a continuous output)."""
    cp = np.array(design.cp, dtype=np.float64)
    if design.kind == kernel.CTRL_LINEAR:
        cp[kernel.TS] = dt
    if not design.filters:
        return cp
    if design.kind not in kernel.FILTER_SLOTS:
        raise ValueError(f"filters: {design.name} has no continuous output to filter (a relay or a hold)")
    sections = filters.sos(design.filters, 1.0 / dt)
    block = np.concatenate([[float(len(sections))], sections[:, [0, 1, 2, 4, 5]].ravel()])
    return np.concatenate([cp[: kernel.FILTER_SLOTS[design.kind]], block])


def settle_filters(cp: FloatArray, kind: int, cs: FloatArray, x: float) -> None:
    """Set the filter states in ``cs`` (in place) to their steady state under a constant input ``x``
    (the output before the filters): the cascade then outputs its DC gain (1) times ``x``."""
    slot = kernel.FILTER_SLOTS.get(kind, 0)
    for k in range(kernel.stages(kind, cp)):
        b0, b1, b2, a1, a2 = cp[slot + 1 + 5 * k : slot + 6 + 5 * k]
        y = x * (b0 + b1 + b2) / (1.0 + a1 + a2)
        s = kernel.CS_FILTER + 2 * k
        cs[s + 1] = b2 * x - a2 * y
        cs[s] = b1 * x - a1 * y + cs[s + 1]
        x = y


@dataclass(frozen=True)
class ControllerImage:
    """A controller compiled for one sample rate: everything a loop needs to run it.

    Parameters
    ----------
    name : str
        Controller name, e.g. ``"mrzv"``.
    kind : int
        Kernel kind (``simulation.kernel.CTRL_*``).
    cp : ndarray
        Kernel vector, with the sample period slot filled for the linear kernel.
    times, amplitudes : ndarray
        Shaper impulses: times in s (first 0) and amplitudes (sum 1).
    ad, bd, cm : ndarray
        Reference model discretised at the sample rate: ``x[n+1] = ad x[n] + bd r[n]``,
        ``y_m = cm x``; empty without a reference model.
    """

    name: str
    kind: int
    cp: FloatArray
    times: FloatArray
    amplitudes: FloatArray
    ad: FloatArray
    bd: FloatArray
    cm: FloatArray

    @classmethod
    def from_design(cls, design: ControllerDesign, sample_rate: float) -> ControllerImage:
        """Compile ``design`` for ``sample_rate`` Hz."""
        dt = 1.0 / sample_rate
        if design.reference is None:
            ad, bd, cm = np.zeros((0, 0)), np.zeros(0), np.zeros(0)
        else:
            ad, bd = discretize(design.reference, dt)
            cm = np.asarray(design.reference.c, dtype=np.float64)
        return cls(
            design.name,
            int(design.kind),
            kernel_vector(design, dt),
            np.asarray(design.shaper.times, dtype=np.float64),
            np.asarray(design.shaper.amplitudes, dtype=np.float64),
            np.ascontiguousarray(ad, dtype=np.float64),
            np.ascontiguousarray(bd, dtype=np.float64),
            np.ascontiguousarray(cm, dtype=np.float64),
        )

    @classmethod
    def hold(cls, outputs: npt.ArrayLike) -> ControllerImage:
        """The 'hold' controller: constant outputs (plant units)."""
        cp = np.asarray(outputs, dtype=np.float64).copy()
        empty = np.zeros(0)
        return cls("hold", kernel.CTRL_HOLD, cp, np.zeros(1), np.ones(1), np.zeros((0, 0)), empty, empty)

    @property
    def stages(self) -> int:
        """Number of filter stages."""
        return kernel.stages(self.kind, self.cp)

    @property
    def sos(self) -> FloatArray:
        """The filter stages as second-order sections (stages x 6, ``[b0, b1, b2, 1, a1, a2]``)."""
        slot = kernel.FILTER_SLOTS.get(self.kind, 0)
        coef = self.cp[slot + 1 : slot + 1 + 5 * self.stages].reshape(self.stages, 5)
        return np.column_stack([coef[:, :3], np.ones(self.stages), coef[:, 3:]])

    def start_state(
        self, setpoint: float, y: float, ym: float, low: FloatArray, high: FloatArray
    ) -> FloatArray:
        """A fresh controller state (integrators 0) whose filters are at rest under the controller's
        output at ``setpoint``, ``y`` and ``ym`` (m), so that its first output does not jump."""
        cs = np.zeros(kernel.state_size(self.kind, self.stages))
        self.settle(cs, setpoint, y, ym, low, high)
        return cs

    def settle(
        self, cs: FloatArray, setpoint: float, y: float, ym: float, low: FloatArray, high: FloatArray
    ) -> None:
        """Set the filter states in ``cs`` (in place) to rest under the output before the filters at
        ``setpoint``, ``y`` and ``ym`` (m) with the integrators in ``cs``."""
        if self.stages == 0:
            return
        probe = cs.copy()
        u = np.zeros(low.shape[0])
        kernel.controller_step(self.kind, self.cp, probe, setpoint, y, ym, low, high, u)
        settle_filters(self.cp, self.kind, cs, float(probe[kernel.CS_RAW]))

    @property
    def order(self) -> int:
        """Order of the reference model (0: none)."""
        return int(self.bd.shape[0])

    def rest_state(self, y: float) -> FloatArray:
        """The reference model's state at rest with output ``y`` (m); empty without one."""
        if self.order == 0:
            return np.zeros(0)
        x1 = np.linalg.solve(np.eye(self.order) - self.ad, self.bd)  # at rest under a unit set point
        return np.asarray(x1 * (y / float(self.cm @ x1)), dtype=np.float64)

    def preset_integrator(
        self,
        cs: FloatArray,
        u_prev: FloatArray,
        setpoint: float,
        y: float,
        ym: float,
        low: FloatArray,
        high: FloatArray,
    ) -> None:
        """Bumpless start: preset the LINEAR kernel's integrator in ``cs`` (in place) so that its first
        output at ``setpoint``, ``y`` and ``ym`` (m) continues ``u_prev`` (plant units), then the filter
        stages to rest under the output before them; other kernels, no integrating gain or a non-finite
        ``u_prev``: nothing to preset but the filters."""
        linear = self.kind == kernel.CTRL_LINEAR
        gain_i, gain_mi = (self.cp[kernel.K_I], self.cp[kernel.K_MI]) if linear else (0.0, 0.0)
        gain, slot = (gain_i, kernel.CS_IE) if gain_i != 0 else (gain_mi, kernel.CS_IM)
        if linear and np.all(np.isfinite(u_prev)) and gain != 0:
            u = np.zeros(low.shape[0])
            unfiltered = self.cp[: kernel.LINEAR_SIZE]
            kernel.controller_step(self.kind, unfiltered, cs.copy(), setpoint, y, ym, low, high, u)
            cs[slot] = (float(u_prev[0]) - float(u[0])) / gain
        self.settle(cs, setpoint, y, ym, low, high)
