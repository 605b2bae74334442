"""The sweep's table written as JSON lines, CSV or Parquet (format from the file's suffix).

Columns: the varied fields under their dotted names, ``stable``, the metrics by name, ``error``
(null, or ``{"field", "message"}``). CSV flattens the error into ``error.field`` and ``error.message``
(empty when the scenario ran); Parquet keeps it as a struct column, the metrics as float64 (SI units as
in :mod:`simulation.metrics`). A whole list-valued field (``controller.params.filters``) is JSON text in
CSV and in Parquet (there a string column, every value in it JSON text: a list's elements may be groups
of differing fields, which a struct column would pad with nulls); JSON lines keep it a list.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, TextIO

from simulation.sweep.engine import Row

__all__ = ["FORMATS", "dump_row", "write_table"]

FORMATS = (".jsonl", ".csv", ".parquet")


def dump_row(row: Row) -> str:
    """One row as one line of JSON."""
    return json.dumps(row, allow_nan=False)


def _cell(value: Any) -> Any:
    """A varied field's value for a CSV or Parquet cell: a list as JSON text."""
    return json.dumps(value, allow_nan=False) if isinstance(value, list) else value


def _jsonl(rows: Iterable[Row], out: TextIO) -> None:
    for row in rows:
        out.write(dump_row(row) + "\n")


def _csv(rows: Iterable[Row], columns: Sequence[str], out: TextIO) -> None:
    names = [c for c in columns if c != "error"] + ["error.field", "error.message"]
    writer = csv.DictWriter(out, names)
    writer.writeheader()
    for row in rows:
        error = row["error"] or {}
        writer.writerow(
            {
                **{c: _cell(row[c]) for c in columns if c != "error"},
                "error.field": error.get("field"),
                "error.message": error.get("message"),
            }
        )


def _parquet(rows: Sequence[Row], paths: Sequence[str], metrics: Sequence[str], path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    error = pa.struct([("field", pa.string()), ("message", pa.string())])
    data: dict[str, Any] = {}
    for p in paths:
        column = [r[p] for r in rows]
        listed = any(isinstance(v, list) for v in column)
        data[p] = pa.array([json.dumps(v) if listed and v is not None else v for v in column])
    data["stable"] = pa.array([r["stable"] for r in rows], pa.bool_())
    data.update({m: pa.array([r[m] for r in rows], pa.float64()) for m in metrics})
    data["error"] = pa.array([r["error"] for r in rows], error)
    pq.write_table(pa.table(data), path)


def write_table(rows: Iterable[Row], paths: Sequence[str], metrics: Sequence[str], path: Path) -> None:
    """Write the rows of a sweep varying ``paths`` and keeping ``metrics`` to ``path``, in the format
    its suffix names (one of :data:`FORMATS`); ValueError for another suffix."""
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"unknown table format {path.suffix!r}; known: {', '.join(FORMATS)}")
    if suffix == ".parquet":
        _parquet(list(rows), paths, metrics, path)
        return
    with path.open("w", newline="") as out:
        if suffix == ".csv":
            _csv(rows, [*paths, "stable", *metrics, "error"], out)
        else:
            _jsonl(rows, out)
