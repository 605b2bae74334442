"""A channel of the multi-rate loop (``simulation.multirate``): one controller, the output it reads and
the plant inputs it drives."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from simulation import kernel

if TYPE_CHECKING:  # the controllers build channels: importing them here would be a cycle
    from simulation.controllers.base import ControllerDesign


@dataclass(frozen=True)
class Channel:
    """One controller of a multi-rate loop: it measures output ``measure`` (a name of the plant's
    ``outputs``) every ``every`` base samples and drives as many plant inputs as its kernel has outputs
    (balance and on-off two, linear one), from plant input ``first_input`` on."""

    design: ControllerDesign
    measure: str
    first_input: int
    every: int = 1
    resolution: float = 0.0
    """Quantisation step of the channel's sensor reading (m, 0: none)."""
    noise_std: float = 0.0
    """White noise on the channel's sensor reading (m rms), seeded by the loop's ``seed``."""
    feed: tuple[tuple[int, float], ...] = ()
    """Plant inputs in force subtracted from the reading, each ``(input, gain)`` (m per input unit): e.g.
    a coarse loop that reads the target minus the fine stage's displacement estimated from its drive."""

    @property
    def n_inputs(self) -> int:
        """The plant inputs the channel drives."""
        if self.design.kind == kernel.CTRL_HOLD:
            return int(self.design.cp.shape[0])
        return 1 if self.design.kind == kernel.CTRL_LINEAR else 2
