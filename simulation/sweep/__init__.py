"""Sweeps over any scenario field: grids and random designs, on the local cores or a Dask cluster.

``parse_spec(dict) -> SweepSpec`` validates a sweep up front, ``run_sweep(spec) -> rows`` runs it (one
row per scenario, in input order), ``write_table`` writes the rows as JSON lines, CSV or Parquet. See
``docs/sweeps.md``.
"""

from simulation.sweep.driver import iter_sweep, run_sweep
from simulation.sweep.engine import Row
from simulation.sweep.executors import DaskExecutor, Executor, LocalExecutor, open_executor
from simulation.sweep.spec import SweepSpec, parse_spec
from simulation.sweep.table import FORMATS, dump_row, write_table

__all__ = [
    "FORMATS",
    "DaskExecutor",
    "Executor",
    "LocalExecutor",
    "Row",
    "SweepSpec",
    "dump_row",
    "iter_sweep",
    "open_executor",
    "parse_spec",
    "run_sweep",
    "write_table",
]
