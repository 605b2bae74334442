"""Run many scenarios at once: ``run_batch(list of scenario dicts) -> list of result dicts``.

The scenarios run concurrently in a thread pool. This is real parallelism: the compiled loop
(``simulation.kernel``) releases the GIL, so only validation, set-up and the metrics (a small part
of a scenario of a few thousand samples or more) are serialised. Each entry of the output is what
:func:`simulation.scenario.run_scenario` returns for the same input, or an error entry
``{"error": {"field": ..., "message": ...}}``; one bad scenario never stops the others.

For sweeps, set ``"include_traces": false`` in each scenario: the results then carry the metrics only.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from simulation.catalog import ScenarioError
from simulation.scenario import run_scenario

__all__ = ["error_entry", "run_batch"]

_log = logging.getLogger(__name__)


def error_entry(field: str, message: str) -> dict[str, Any]:
    """The result entry of a scenario that could not run.

    Parameters
    ----------
    field : str
        Dotted path of the offending input field (``"scenario"`` when no single field is to blame).
    message : str
        What is wrong with it.

    Returns
    -------
    dict
        ``{"error": {"field": field, "message": message}}``.
    """
    return {"error": {"field": field, "message": message}}


def _run_one(scenario: Any) -> dict[str, Any]:
    """Run one scenario, turning its failure into an error entry.

    Invalid input (:class:`~simulation.catalog.ScenarioError`) names its field. Any other exception
    is a defect, not bad input: it is logged with its traceback and reported against ``"scenario"``
    so that the rest of the batch still completes.
    """
    try:
        return run_scenario(scenario)
    except ScenarioError as e:
        return error_entry(e.field, e.detail)
    except Exception as e:
        _log.exception("scenario failed unexpectedly")
        return error_entry("scenario", f"internal error: {type(e).__name__}: {e}")


def run_batch(scenarios: Sequence[dict[str, Any]], workers: int | None = None) -> list[dict[str, Any]]:
    """Run scenarios concurrently; the results in input order.

    Parameters
    ----------
    scenarios : sequence of dict
        Scenario dicts as accepted by :func:`simulation.scenario.run_scenario`. An entry that is not a
        dict gives an error entry for ``"scenario"``.
    workers : int, optional
        Number of threads, >= 1; ``None`` uses ``os.cpu_count()``. Never more threads than scenarios
        are started; with one, the scenarios run in the calling thread.

    Returns
    -------
    list of dict
        One entry per scenario, in input order: the result dict of ``run_scenario``, or
        ``{"error": {"field": <dotted field path>, "message": <text>}}`` if the scenario is invalid
        (or, logged as a defect, if it failed in any other way).

    Raises
    ------
    ValueError
        If ``workers`` is less than 1.

    Notes
    -----
    The first scenario of each plant in a process compiles its loop (about 2 s); the other threads
    wait for that compilation instead of compiling again.
    """
    if workers is None:
        workers = os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: must be an integer >= 1, got {workers!r}")
    items = list(scenarios)
    threads = min(workers, len(items))
    if threads <= 1:
        return [_run_one(s) for s in items]
    with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="stagelab-batch") as pool:
        return list(pool.map(_run_one, items))
