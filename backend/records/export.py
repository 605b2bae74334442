"""Exports: a run's, capture's or recording's samples as CSV, MATLAB .mat or Parquet, an experiment's
summary table as CSV, and a whole experiment as one zip.

CSV files have one header row naming each column with its unit in brackets (``t [s],position [m],...``),
then one row per sample; ``t`` is 0 at the step (the capture's trigger). The .mat file (MATLAB 5 format,
``scipy.io.savemat``) holds ``t`` and one column vector per channel, ``sample_rate`` (Hz), ``units`` (a
struct: channel -> unit) and ``metadata`` (a struct: ids, set point, metrics, controller; None becomes NaN).
The Parquet file holds ``t`` (s) and one float64 column per channel, each field's metadata holding its
``unit``, and the key-value metadata ``stagelab.trace``: JSON of the kind, ids, trigger and start sample,
sample rate (Hz), channels, units and the same metadata as the .mat file's.
"""

from __future__ import annotations

import csv
import io
import json
import re
import zipfile
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import scipy.io

from backend.records.store import Trace, jsonable

TABLE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("setpoint", "m"),
    ("controller", ""),
    ("n", ""),
    ("overshoot_mean", "%"),
    ("overshoot_std", "%"),
    ("settling_time_mean", "s"),
    ("settling_time_std", "s"),
    ("steady_state_error_mean", "m"),
    ("steady_state_error_std", "m"),
    ("rmse_mean", "m"),
    ("rmse_std", "m"),
)


def _label(name: str, unit: str) -> str:
    return f"{name} [{unit}]" if unit else name


def csv_header(channels: Sequence[str], units: Sequence[str]) -> str:
    """The CSV header line: ``t [s]`` then each channel with its unit (none for a unitless one)."""
    return ",".join([_label("t", "s"), *(_label(c, u) for c, u in zip(channels, units, strict=True))]) + "\n"


def trace_csv(trace: Trace) -> str:
    """The samples as CSV: ``t [s]`` then each channel with its unit; 9 significant digits (float32-exact)."""
    out = io.StringIO()
    out.write(csv_header(trace.channels, trace.units))
    np.savetxt(out, np.column_stack([trace.t, trace.data]), fmt="%.9g", delimiter=",")
    return out.getvalue()


_IDENTIFIER = re.compile(r"[^A-Za-z0-9_]")


def _matlab_name(key: str) -> str:
    name = _IDENTIFIER.sub("_", key)
    if not name or not name[0].isalpha():
        name = f"x_{name}"
    return name[:63]


def _matlab(value: Any) -> Any:
    if value is None:
        return np.nan
    if isinstance(value, Mapping):
        return {_matlab_name(str(k)): _matlab(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        items = [_matlab(v) for v in value]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in items):
            return np.asarray(items, dtype=float)
        cell = np.empty(len(items), dtype=object)
        cell[:] = items
        return cell
    return value


def trace_mat(trace: Trace) -> bytes:
    """The samples as MATLAB 5 .mat: ``t``, one per channel, ``sample_rate``, ``units``, ``metadata``."""
    variables: dict[str, Any] = {"t": trace.t}
    for i, name in enumerate(trace.channels):
        variables[_matlab_name(name)] = trace.data[:, i]
    variables["sample_rate"] = float(trace.sample_rate)
    variables["units"] = {
        "t": "s",
        **{_matlab_name(c): u for c, u in zip(trace.channels, trace.units, strict=True)},
    }
    variables["metadata"] = _matlab(
        {
            "kind": trace.kind,
            "id": trace.id,
            "rig": trace.rig,
            "trigger": trace.trigger,
            "start": trace.start,
            "channels": list(trace.channels),
            **trace.metadata,
        }
    )
    out = io.BytesIO()
    scipy.io.savemat(out, variables, oned_as="column", do_compression=True)
    return out.getvalue()


def trace_parquet(trace: Trace) -> bytes:
    """The samples as Parquet: ``t [s]`` and one column per channel (units in the fields' metadata),
    ``stagelab.trace`` in the file's key-value metadata."""
    fields = [
        pa.field("t", pa.float64(), metadata={"unit": "s"}),
        *(
            pa.field(c, pa.float64(), metadata={"unit": u})
            for c, u in zip(trace.channels, trace.units, strict=True)
        ),
    ]
    about = {
        "kind": trace.kind,
        "id": trace.id,
        "rig": trace.rig,
        "trigger": trace.trigger,
        "start": trace.start,
        "sample_rate": trace.sample_rate,
        "channels": list(trace.channels),
        "units": list(trace.units),
        **trace.metadata,
    }
    schema = pa.schema(fields, metadata={"stagelab.trace": json.dumps(jsonable(about))})
    columns = [pa.array(trace.t), *(pa.array(trace.data[:, i]) for i in range(trace.data.shape[1]))]
    out = io.BytesIO()
    pq.write_table(pa.Table.from_arrays(columns, schema=schema), out)
    return out.getvalue()


def table_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    """An experiment's summary (one row per set point: means and population standard deviations) as CSV."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow([_label(name, unit) for name, unit in TABLE_COLUMNS])
    for row in rows:
        writer.writerow(["" if row.get(name) is None else _cell(row[name]) for name, _ in TABLE_COLUMNS])
    return out.getvalue()


def _cell(value: Any) -> str:
    return f"{value:.9g}" if isinstance(value, float) else str(value)


_FILE_NAME = re.compile(r"[^A-Za-z0-9._=-]+")


def experiment_zip(described: Mapping[str, Any], table: str, runs: Sequence[tuple[str, Trace]]) -> bytes:
    """One zip of a whole experiment: ``experiment.json`` (``described``, JSON-ready), ``table.csv`` and
    each run's samples as ``runs/<name>.csv`` and ``runs/<name>.mat`` (``name`` made file-safe)."""
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("experiment.json", json.dumps(described, indent=1))
        archive.writestr("table.csv", table)
        for name, trace in runs:
            safe = _FILE_NAME.sub("_", name).strip("_")
            archive.writestr(f"runs/{safe}.csv", trace_csv(trace))
            archive.writestr(f"runs/{safe}.mat", trace_mat(trace))
    return out.getvalue()
