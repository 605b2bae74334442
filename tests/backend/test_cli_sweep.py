"""``stagelab sweep FILE|-``: rows on stdout in input order, tables with --out, errors exit 2 naming the
field, through a real process (one local worker, short scenarios)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest

from simulation.sweep import parse_spec
from simulation.sweep.design import design
from simulation.sweep.engine import plan_of, run_chunk

ROOT = Path(__file__).resolve().parents[2]
SPEC: dict[str, Any] = {
    "base": {
        "plant": {"model": "friction_oscillator"},
        "controller": {"name": "mrzv", "params": {"k_mp": 1.0}},
        "setpoint": 1e-3,
        "duration": 0.05,
        "sample_rate": 2000.0,
    },
    "grid": {"controller.params.k_mp": [0.5, -2.0, 2.0], "duration": [0.1, 0.02]},
    "metrics": ["rmse", "overshoot_percent"],
    "workers": 1,
}


def sweep(payload: str, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "backend.cli", "sweep", *(args or ("-",))],
        input=payload,
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=300,
        check=False,
    )


def test_rows_on_stdout_in_input_order_and_a_parquet_table(tmp_path: Path) -> None:
    expected = run_chunk(plan_of(parse_spec(SPEC)), design(parse_spec(SPEC)))
    done = sweep(json.dumps(SPEC))
    assert done.returncode == 0, done.stderr
    assert [json.loads(line) for line in done.stdout.splitlines()] == expected
    assert done.stderr == ""  # no progress bar: stderr is not a terminal
    path = tmp_path / "rows.parquet"
    (tmp_path / "spec.json").write_text(json.dumps({**SPEC, "workers": 4}))
    done = sweep("", str(tmp_path / "spec.json"), "--out", str(path), "--workers", "1")
    assert done.returncode == 0, done.stderr
    assert done.stdout == ""
    assert pq.read_table(path).to_pylist() == expected
    assert expected[2]["error"]["field"] == "controller.params.k_mp"


@pytest.mark.parametrize(
    ("spec", "args", "field"),
    [
        ({**SPEC, "grid": {"controller.params.kmp": [1.0]}}, (), "grid.controller.params.kmp"),
        ({**SPEC, "metrics": ["nope"]}, (), "metrics.0"),
        (
            {**SPEC, "grid": {"controller.params.filters.0.frequency": [1.0]}},  # the base has no stage
            (),
            "grid.controller.params.filters.0.frequency",
        ),
        (SPEC, ("--workers", "0"), "workers"),
        (SPEC, ("--out", "rows.xlsx"), "--out"),
        ([1, 2], (), "sweep"),
    ],
)
def test_bad_input_exits_2_naming_the_field(spec: Any, args: tuple[str, ...], field: str) -> None:
    done = sweep(json.dumps(spec), "-", *args)
    assert done.returncode == 2
    assert done.stderr.startswith(f"error: {field}: ")
    assert "Traceback" not in done.stderr and done.stdout == ""


def test_unreadable_input_exits_2() -> None:
    done = sweep("{not json")
    assert done.returncode == 2 and done.stderr.startswith("error: input: ")
