"""Benchmark c: the piezo rig as a live loop would run it, speed as a multiple of real time.

Plant ``piezo_cruciform`` (the identified two-mode model (5.4), hysteresis and creep off), controller
rate 10 kHz, sensor in the loop: first-order 1000 Hz bandwidth, 0.5 nm rms noise, 1 nm quantisation.

The controller is a low-gain PI, kp = 0.01, ki = 150 /s, checked stable at 10 kHz before timing
(largest sampled closed-loop pole |z| about 0.9976). The thesis's gains are not: the P loop
u = r - 0.3 y has |z| = 1.015 at 10 kHz, PI kp = 0.3 with ki = 1000 is unstable even in continuous
time, and with ki = 333 it is unstable at 10 kHz.

The set point is a 1 um square wave (0 -> 1 um -> 0, one step per second), fed block by block through
``Loop.run`` in blocks of 100 samples (10 ms, the live rig's block), then the same 10 s in one block.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from benchmarks.common import Row
from simulation.analysis import linearize
from simulation.catalog import ControllerChoice, PlantSpec, resolve
from simulation.loop import Loop, Measurement
from simulation.plants.base import FloatArray
from simulation.shapers import StaircaseShaper

RATE = 10_000.0
BLOCK = 100
CONTROLLER = {"name": "pi", "params": {"kp": 0.01, "ki": 150.0}}
SENSOR = Measurement(bandwidth=1000.0, noise_std=0.5e-9, resolution=1e-9, seed=7)
STEP = 1e-6


def setpoints(samples: int) -> FloatArray:
    """The square wave: 1 um during even seconds (a step up at t = 0), 0 during odd ones."""
    t = np.arange(samples) / RATE
    out: FloatArray = np.where(np.floor(t) % 2 == 0, STEP, 0.0)
    return out


def check_stable() -> float:
    """The largest sampled closed-loop pole magnitude; raises if the loop is unstable at RATE."""
    lin = linearize({"plant": {"model": "piezo_cruciform"}, "controller": CONTROLLER, "sample_rate": RATE})
    if not lin["discrete_stable"]:
        raise RuntimeError(
            f"{CONTROLLER} is unstable at {RATE:g} Hz: |z| = {lin['max_discrete_pole_magnitude']}"
        )
    return float(lin["max_discrete_pole_magnitude"])


def _loop() -> Loop:
    plant, design = resolve(PlantSpec(model="piezo_cruciform"), ControllerChoice(**CONTROLLER))
    return Loop(plant, design, RATE, 0.0, SENSOR)


def _blocks(samples: int, block: int) -> tuple[float, FloatArray, bool]:
    """Wall time of running ``samples`` in blocks of ``block`` (Loop set-up excluded)."""
    loop = _loop()
    r = setpoints(samples)
    chunks = [r[i : i + block] for i in range(0, samples, block)]
    pos = []
    start = time.perf_counter()
    for chunk in chunks:
        pos.append(loop.run(chunk).position)
    wall = time.perf_counter() - start
    return wall, np.concatenate(pos), loop.tripped


def _best(samples: int, block: int, repeats: int) -> tuple[float, FloatArray, bool]:
    runs = [_blocks(samples, block) for _ in range(repeats)]
    return min(runs, key=lambda run: run[0])


def run(quick: bool) -> tuple[list[Row], dict[str, Any]]:
    """Run benchmark c; the table rows and the details for the JSON report."""
    pole = check_stable()
    seconds = 1.0 if quick else 10.0
    samples = round(seconds * RATE)
    repeats = 3 if quick else 5
    t_blocks, pos, tripped = _best(samples, BLOCK, repeats)
    t_one, pos_one, tripped_one = _best(samples, samples, repeats)
    if tripped or tripped_one:
        raise RuntimeError("the piezo loop tripped")
    # tracking sanity: the error at the end of each 1 s plateau, in nm
    r = setpoints(samples)
    ends = np.arange(1, round(seconds)) * round(RATE) - 1
    settled_nm = float(np.max(np.abs(pos[ends] - r[ends]))) * 1e9 if ends.size else None
    # where the time of a block goes: per-sample cost from the single block, the shaper alone
    per_sample = t_one / samples
    per_block = t_blocks / (samples / BLOCK)
    design = resolve(PlantSpec(model="piezo_cruciform"), ControllerChoice(**CONTROLLER))[1]
    shaper = StaircaseShaper(design.shaper, RATE, 0.0)
    chunk = setpoints(BLOCK)
    n_shape = 2000
    start = time.perf_counter()
    for _ in range(n_shape):
        shaper.process(chunk)
    t_shape = (time.perf_counter() - start) / n_shape
    rows = [
        Row("c", f"piezo rig {seconds:g} s, blocks of {BLOCK}: x real time", seconds / t_blocks, "x", 200.0),
        Row("c", f"piezo rig {seconds:g} s, one block: x real time", seconds / t_one, "x", 200.0),
        Row("c", f"per {BLOCK}-sample block: wall time", per_block, "s"),
        Row("c", f"  of which {BLOCK} samples at the one-block cost", BLOCK * per_sample, "s"),
        Row("c", "  of which the set-point shaper (StaircaseShaper.process)", t_shape, "s"),
    ]
    details = {
        "controller": CONTROLLER,
        "max_discrete_pole_magnitude": pole,
        "sensor": SENSOR.__dict__,
        "simulated_s": seconds,
        "block": BLOCK,
        "blocks_wall_s": t_blocks,
        "one_block_wall_s": t_one,
        "realtime_factor_blocks": seconds / t_blocks,
        "realtime_factor_one_block": seconds / t_one,
        "per_sample_ns": 1e9 * per_sample,
        "per_block_us": 1e6 * per_block,
        "per_block_overhead_us": 1e6 * (per_block - BLOCK * per_sample),
        "shaper_per_block_us": 1e6 * t_shape,
        "settled_error_nm": settled_nm,
        "blocks_equal_one_block": bool(np.array_equal(pos, pos_one)),
    }
    return rows, details
