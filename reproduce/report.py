"""Helpers shared by the chapter sections: markdown tables, figures, and scenario runs.

Figures are drawn on ``matplotlib.figure.Figure`` objects with an explicit Agg canvas (no pyplot
state), so sections stay independent. Simulations go through the scenario contract
(``prepare``/``simulate``/``is_stable``) and are run on a few threads: the numba kernel releases the GIL.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from simulation.metrics import StepMetrics, l2_norm, rmse, step_metrics
from simulation.plants.base import FloatArray
from simulation.scenario import is_stable, prepare, run_block

T = TypeVar("T")
U = TypeVar("U")
DASH = "—"
UNSTABLE_SAMPLED = "unstable (sampled)"  # printed instead of any metric of a diverged sampled loop


@dataclass(frozen=True)
class Section:
    """One report section: a heading (level 2 = chapter, 3 = result) and its markdown body."""

    heading: str
    body: str
    level: int = 3

    def markdown(self) -> str:
        """The section as markdown."""
        return f"{'#' * self.level} {self.heading}\n\n{self.body.strip()}\n"


@dataclass
class Context:
    """Where the report goes, how thorough it is, and what the sections found on the way."""

    out: Path
    quick: bool
    workers: int = field(default_factory=lambda: max(1, min(4, os.cpu_count() or 1)))
    findings: list[str] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)

    def pick(self, full: T, quick: T) -> T:
        """``full`` in the full report, ``quick`` with ``--quick``."""
        return quick if self.quick else full

    def map(self, fn: Callable[[T], U], items: Iterable[T]) -> list[U]:
        """``[fn(x) for x in items]`` on ``workers`` threads, order kept."""
        items = list(items)
        if self.workers <= 1 or len(items) <= 1:
            return [fn(x) for x in items]
        with ThreadPoolExecutor(max_workers=self.workers) as pool:
            return list(pool.map(fn, items))

    def finding(self, text: str) -> None:
        """Record a disagreement or inconsistency for the closing summary."""
        self.findings.append(text)

    def save(self, fig: Figure, name: str, alt: str) -> str:
        """Write ``fig`` as ``name.png`` into the report folder; the markdown that shows it."""
        FigureCanvasAgg(fig)
        path = self.out / f"{name}.png"
        fig.savefig(path, dpi=110)
        self.figures.append(path)
        return f"![{alt}]({path.name})"


def figure(rows: int = 1, cols: int = 1, width: float = 7.5, height: float = 4.2) -> tuple[Figure, Any]:
    """A figure with a ``rows`` x ``cols`` grid of axes (a 2-D array of Axes), laid out tightly."""
    fig = Figure(figsize=(width, height), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def fmt(value: float | None, spec: str = ".4g") -> str:
    """``value`` formatted with ``spec``; an em dash for None or non-finite values."""
    if value is None or not math.isfinite(value):
        return DASH
    text = format(value, spec)
    return format(0.0, spec) if float(text) == 0.0 else text  # no "-0.000"


def delta(sim: float | None, thesis: float | None, spec: str = "+.4f") -> str:
    """The difference ``sim - thesis`` formatted with ``spec``, or an em dash."""
    if sim is None or thesis is None:
        return DASH
    return fmt(sim - thesis, spec)


def table(headers: Sequence[str], rows: Iterable[Sequence[object]]) -> str:
    """A markdown table; cells are converted with ``str`` and their pipes escaped."""

    def line(cells: Iterable[object]) -> str:
        return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"

    return "\n".join([line(headers), "|" + "---|" * len(headers), *(line(row) for row in rows)])


def scenario(
    plant: str,
    controller: str,
    setpoint: float,
    duration: float,
    *,
    plant_params: dict[str, Any] | None = None,
    controller_params: dict[str, Any] | None = None,
    initial: float = 0.0,
    rate: float | None = None,
    band: float = 0.02,
    sensor: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """A scenario dict of the JSON contract (``simulation.scenario``)."""
    spec: dict[str, Any] = {
        "plant": {"model": plant, "params": dict(plant_params or {})},
        "controller": {"name": controller, "params": dict(controller_params or {})},
        "setpoint": setpoint,
        "initial_position": initial,
        "duration": duration,
        "settling_band": band,
        "max_trace_points": 2,
    }
    if rate is not None:
        spec["sample_rate"] = rate
    if sensor is not None:
        spec["sensor"] = sensor
    return spec


@dataclass(frozen=True)
class Run:
    """A simulated step: the contract's verdict, full-rate metrics and a decimated trace to plot.

    ``model_l2``/``model_max`` are the l2 norm (m s^0.5) and the largest value (m) of ``y_m - y``;
    ``residual`` is ``max |y - setpoint|`` after the shaper's last impulse (m); ``rmse_final`` is the
    RMSE about the final value instead of the set point (m), over the RMSE window. Traces in SI units.
    """

    spec: dict[str, Any]
    stable: bool
    sample_rate: float
    shaper_duration: float
    metrics: StepMetrics | None
    model_l2: float | None
    model_max: float | None
    residual: float | None
    rmse_final: float | None
    t: FloatArray
    y: FloatArray
    command: FloatArray
    ym: FloatArray | None


def run(
    spec: dict[str, Any],
    *,
    measured: bool = False,
    rmse_window: float | None = None,
    points: int = 4000,
    plot_until: float | None = None,
) -> Run:
    """Simulate ``spec`` at full rate; metrics on the true (or, with ``measured``, the sensed) position.

    The kept trace covers ``t <= plot_until`` (s; the whole run by default) in at most ``points`` samples.
    """
    prepared = prepare(spec)
    block = run_block(prepared)
    setpoint, initial = float(spec["setpoint"]), float(spec["initial_position"])
    trace = block.measured if measured else block.position
    metrics = rmse_final = None
    if len(block.t) >= 2 and np.all(np.isfinite(trace)):
        metrics = step_metrics(
            block.t, trace, setpoint, initial, band=float(spec["settling_band"]), rmse_window=rmse_window
        )
        window = trace if rmse_window is None else trace[block.t <= rmse_window]
        rmse_final = rmse(window, metrics.final_value)
    l2 = peak = None
    if block.model_position is not None and len(block.t) >= 2:
        error = block.model_position - block.position
        if np.all(np.isfinite(error)):
            l2, peak = l2_norm(error, 1.0 / prepared.sample_rate), float(np.max(np.abs(error)))
    duration = prepared.design.shaper.duration
    after = block.position[block.t >= duration]
    residual = float(np.max(np.abs(after - setpoint))) if after.size else None
    n = len(block.t) if plot_until is None else int(np.searchsorted(block.t, plot_until, side="right"))
    step = max(1, math.ceil(n / points))
    return Run(
        spec=spec,
        stable=is_stable(block, float(spec["setpoint"])),
        sample_rate=prepared.sample_rate,
        shaper_duration=duration,
        metrics=metrics,
        model_l2=l2,
        model_max=peak,
        residual=residual,
        rmse_final=rmse_final,
        t=block.t[:n:step],
        y=block.position[:n:step],
        command=block.command[:n:step],
        ym=None if block.model_position is None else block.model_position[:n:step],
    )
