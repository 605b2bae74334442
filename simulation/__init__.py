"""stagelab simulation core: the thesis's plants, controllers, shapers, metrics and analysis.

``from simulation import simulate, run_scenario``: a scenario run in process as numpy arrays
(:func:`simulation.response.simulate`), or as the JSON contract (:func:`simulation.scenario.run_scenario`).
They load on first use, so that importing one module of the package does not import them all.
"""

from __future__ import annotations

from typing import Any

__all__ = ["Response", "run_scenario", "simulate"]


def __getattr__(name: str) -> Any:
    if name in ("Response", "simulate"):
        from simulation import response

        return getattr(response, name)
    if name == "run_scenario":
        from simulation.scenario import run_scenario

        return run_scenario
    raise AttributeError(f"module 'simulation' has no attribute {name!r}")
