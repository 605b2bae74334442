"""The design of a sweep: the values of the varied fields, one tuple per scenario, made in the parent.

The grid is the product of its axes (the last axis varies fastest); each grid point is combined with
every random draw (the draws vary fastest). Random draws come from ``numpy.random.default_rng(seed)``
as unit-interval samples (independent, or one per stratum of a Latin hypercube) mapped through each
distribution's inverse CDF, so a spec always gives the same scenarios, on every executor.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from scipy.special import ndtri

from simulation.sweep.spec import Distribution, RandomDesign, SweepSpec, Value

__all__ = ["design", "draws"]


def _inverse_cdf(dist: Distribution, u: np.ndarray) -> np.ndarray:
    """Map unit-interval samples ``u`` (open interval) to ``dist``."""
    if dist.uniform is not None:
        a, b = dist.uniform
        return np.asarray(a + (b - a) * u)
    if dist.log_uniform is not None:
        a, b = dist.log_uniform
        return np.asarray(np.exp(math.log(a) + (math.log(b) - math.log(a)) * u))
    assert dist.normal is not None
    mean, std = dist.normal
    return np.asarray(mean + std * ndtri(u))


def draws(random: RandomDesign) -> list[tuple[float, ...]]:
    """The ``random.n`` draws of the ``vary`` fields, in the order of ``vary``."""
    rng = np.random.default_rng(random.seed)
    k = len(random.vary)
    u = rng.random((random.n, k))
    if random.design == "latin_hypercube":
        strata = np.column_stack([rng.permutation(random.n) for _ in range(k)])
        u = (strata + u) / random.n
    u = np.clip(u, np.finfo(float).tiny, np.nextafter(1.0, 0.0))  # the open interval: finite normals
    columns = [_inverse_cdf(d, u[:, j]) for j, d in enumerate(random.vary.values())]
    return [tuple(float(c[i]) for c in columns) for i in range(random.n)]


def design(spec: SweepSpec) -> list[tuple[Value, ...]]:
    """The values of ``spec.paths`` for every scenario, in the sweep's order."""
    grid = list(itertools.product(*(axis.points() for axis in spec.grid.values())))
    if spec.random is None:
        return grid
    random = draws(spec.random)
    return [g + r for g in grid for r in random]
