"""simulation.sweep: the spec's errors, the design, the rows (as run_scenario computes them), the tables,
cancellation. The rows are computed in this process by ``run_chunk`` (the task every executor runs) or
on a real local pool of 2 processes; tests/simulation/test_sweep_executors.py compares the executors."""

from __future__ import annotations

import csv
import itertools
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest

from simulation.catalog import ScenarioError
from simulation.controllers.piezo import MODE_1, MODE_3
from simulation.scenario import METRIC_UNITS, METRICS, run_scenario
from simulation.sweep import LocalExecutor, SweepSpec, parse_spec, run_sweep, write_table
from simulation.sweep.design import design
from simulation.sweep.driver import chunk_spans
from simulation.sweep.engine import plan_of, run_chunk


def base(duration: float = 0.05, **extra: Any) -> dict[str, Any]:
    """A short MRZV step on the friction oscillator at 2 kHz."""
    return {
        "plant": {"model": "friction_oscillator", "params": {"coulomb": 1.5}},
        "controller": {"name": "mrzv", "params": {"k_mp": 1.0}},
        "setpoint": 1e-3,
        "duration": duration,
        "sample_rate": 2000.0,
        **extra,
    }


GRID = {"plant.params.coulomb": {"linspace": [0.0, 3.0, 3]}, "controller.params.k_mp": [0.5, 2.0]}
LOW_PASS = {"kind": "low_pass", "frequency": 300.0}
FILTERED = {"name": "mrzv", "params": {"k_mp": 1.0, "filters": [LOW_PASS]}}
PIEZO = {
    "plant": {"model": "piezo_cruciform"},
    "controller": {"name": "mrzv"},
    "setpoint": 1e-6,
    "duration": 0.004,
    "metrics": ["rmse", "overshoot_percent"],
}


@pytest.fixture(scope="module")
def pool() -> Iterator[LocalExecutor]:
    with LocalExecutor(2) as executor:
        yield executor


@pytest.mark.parametrize(
    ("spec", "field"),
    [
        ({"base": base(), "grid": {"controller.params.kmp": [1.0]}}, "grid.controller.params.kmp"),
        ({"base": base(), "grid": {"plant.params.nope": [1.0]}}, "grid.plant.params.nope"),
        ({"base": base(), "grid": {"sensor.noise": [1.0]}}, "grid.sensor.noise"),
        ({"base": base(), "grid": {"plant": [1.0]}}, "grid.plant"),
        ({"base": base(), "grid": {"setpoint.x": [1.0]}}, "grid.setpoint.x"),
        ({"base": base(), "grid": {"include_traces": [True]}}, "grid.include_traces"),
        ({"base": base(), "grid": {"duration": {"linspace": [0.1, 0.2, 0]}}}, "grid.duration"),
        ({"base": base(), "grid": {"duration": {"logspace": [0.0, 0.2, 3]}}}, "grid.duration"),
        ({"base": base(), "grid": {"duration": []}}, "grid.duration"),
        (
            {"base": base(), "grid": {"duration": {"linspace": [0, 1, 2], "logspace": [1, 2, 2]}}},
            "grid.duration",
        ),
        (
            {"base": base(), "random": {"n": 3, "vary": {"sensor.noise_std": {"uniform": [2e-9, 1e-9]}}}},
            "random.vary.sensor.noise_std.uniform",
        ),
        ({"base": base(), "random": {"n": 0, "vary": {"duration": {"uniform": [0.1, 0.2]}}}}, "random.n"),
        (
            {
                "base": base(),
                "grid": {"duration": [0.1]},
                "random": {"n": 2, "vary": {"duration": {"normal": [1, 1]}}},
            },
            "random.vary.duration",
        ),
        ({"base": base(), "metrics": ["rmse", "itae"]}, "metrics.1"),
        ({"base": base(), "executor": "ray"}, "executor"),
        ({"base": base(), "scheduler": "http://x:8786"}, "scheduler"),
        (
            {"base": base(), "grid": {"controller.params.filters.0.frequency": [1.0]}},
            "grid.controller.params.filters.0.frequency",
        ),
        (
            {"base": base(), "grid": {"controller.params.filters.first": [1.0]}},
            "grid.controller.params.filters.first",
        ),
        (
            {"base": base(), "grid": {"controller.params.impulse_times.1": [1.0]}},
            "grid.controller.params.impulse_times.1",
        ),
        (
            {"base": base(controller=FILTERED), "grid": {"controller.params.filters.0": [1.0]}},
            "grid.controller.params.filters.0",
        ),
        (
            {
                "base": base(controller=FILTERED),
                "grid": {"controller.params.filters": [[]], "controller.params.filters.0.frequency": [1.0]},
            },
            "grid.controller.params.filters.0.frequency",
        ),
        (
            {"base": base(), "random": {"n": 2, "vary": {"controller.params.filters": {"uniform": [1, 2]}}}},
            "random.vary.controller.params.filters",
        ),
        ({"base": {**base(), "plant": {"model": "nope"}}}, "base.plant.model"),
        ({"base": {**base(), "duration": -1.0}}, "base.duration"),
        ({"grid": GRID}, "base"),
        ("not a sweep", "sweep"),
    ],
)
def test_bad_spec_names_its_field(spec: Any, field: str) -> None:
    with pytest.raises(ScenarioError) as caught:
        parse_spec(spec)
    assert caught.value.field == field


def test_grid_is_the_product_of_axes_times_each_random_draw() -> None:
    spec = parse_spec(
        {
            "base": base(),
            "grid": {"duration": {"logspace": [0.01, 1.0, 3]}, "controller.params.k_mp": [0.5, 2.0]},
            "random": {"n": 4, "seed": 7, "vary": {"sensor.noise_std": {"normal": [1e-9, 1e-10]}}},
        }
    )
    values = design(spec)
    assert spec.paths == ("duration", "controller.params.k_mp", "sensor.noise_std") and spec.size == 24
    assert [v[:2] for v in values[::4]] == [
        (d, k) for d in (pytest.approx(0.01), pytest.approx(0.1), pytest.approx(1.0)) for k in (0.5, 2.0)
    ]
    draws = [v[2] for v in values[:4]]
    assert all(v[2] == draws[i % 4] for i, v in enumerate(values))  # the same draws at every grid point
    assert design(spec) == values  # the seed makes it repeatable
    other = parse_spec({**spec.model_dump(), "random": {**spec.random.model_dump(), "seed": 8}})  # type: ignore[union-attr]
    assert [v[2] for v in design(other)[:4]] != draws


def test_units_name_each_varied_field_and_metric() -> None:
    assert tuple(METRIC_UNITS) == METRICS
    spec = parse_spec(
        {
            "base": base(),
            "grid": {
                "duration": [0.01, 0.02],
                "controller.params.k_mp": [0.5],
                "plant.model": ["friction_oscillator"],
            },
            "random": {"n": 2, "vary": {"sensor.noise_std": {"uniform": [0, 1e-9]}}},
            "metrics": ["rmse", "overshoot_percent", "settling_time"],
        }
    )
    assert spec.units() == {
        "duration": "s",
        "controller.params.k_mp": "1",
        "plant.model": "",
        "sensor.noise_std": "m",
        "rmse": "m",
        "overshoot_percent": "%",
        "settling_time": "s",
    }
    # a stored spec that this version no longer reads (a renamed parameter) still names its columns
    old = SweepSpec.model_validate(
        {**spec.model_dump(), "grid": {"controller.params.kmp": [1.0], "duration": [0.1]}, "random": None}
    )
    assert old.units() == {
        "controller.params.kmp": "",
        "duration": "s",
        "rmse": "m",
        "overshoot_percent": "%",
        "settling_time": "s",
    }


def test_latin_hypercube_has_one_draw_per_stratum_and_maps_the_distributions() -> None:
    n = 50
    spec = parse_spec(
        {
            "base": base(),
            "random": {
                "n": n,
                "seed": 1,
                "design": "latin_hypercube",
                "vary": {
                    "plant.params.coulomb": {"uniform": [0.72, 1.3]},
                    "sensor.noise_std": {"log_uniform": [1e-10, 1e-8]},
                },
            },
        }
    )
    values = np.array(design(spec))
    coulomb = (values[:, 0] - 0.72) / (1.3 - 0.72)
    noise = (np.log(values[:, 1]) - np.log(1e-10)) / (np.log(1e-8) - np.log(1e-10))
    for u in (coulomb, noise):
        assert sorted(np.floor(u * n).astype(int)) == list(range(n))


def test_rows_are_what_run_scenario_reports_for_the_same_scenario() -> None:
    spec = parse_spec({"base": base(), "grid": GRID})
    rows = run_chunk(plan_of(spec), design(spec))
    assert len(rows) == 6
    for row in rows:
        scenario = base()
        scenario["plant"]["params"]["coulomb"] = row["plant.params.coulomb"]
        scenario["controller"]["params"]["k_mp"] = row["controller.params.k_mp"]
        expected = run_scenario(scenario)
        assert row == {
            "plant.params.coulomb": row["plant.params.coulomb"],
            "controller.params.k_mp": row["controller.params.k_mp"],
            "stable": expected["stable"],
            **{m: expected["metrics"][m] for m in spec.metrics},
            "error": None,
        }


def test_fields_outside_the_parameters_are_validated_per_row() -> None:
    spec = parse_spec(
        {
            "base": base(),
            "grid": {"duration": [0.02, 0.04], "sensor.noise_std": [0.0, 1e-8], "sensor.seed": [3]},
            "metrics": ["rmse", "rise_time"],
        }
    )
    rows = run_chunk(plan_of(spec), design(spec))
    for row in rows:
        expected = run_scenario(
            base(duration=row["duration"], sensor={"noise_std": row["sensor.noise_std"], "seed": 3})
        )
        assert (row["stable"], row["rmse"], row["rise_time"]) == (
            expected["stable"],
            expected["metrics"]["rmse"],
            expected["metrics"]["rise_time"],
        )


def test_a_failing_scenario_gives_an_error_row_and_the_others_run() -> None:
    spec = parse_spec(
        {
            "base": base(),
            "grid": {"controller.params.k_mp": [1.0, -5.0, 2.0], "plant.params.coulomb": [0.0, -1.0]},
        }
    )
    rows = run_chunk(plan_of(spec), design(spec))
    errors = [
        (r["controller.params.k_mp"], r["plant.params.coulomb"], r["error"]) for r in rows if r["error"]
    ]
    assert [(k, c, e["field"]) for k, c, e in errors] == [
        (1.0, -1.0, "plant.params.coulomb"),
        (-5.0, 0.0, "controller.params.k_mp"),
        (-5.0, -1.0, "plant.params.coulomb"),
        (2.0, -1.0, "plant.params.coulomb"),
    ]
    assert all(e["message"] for _, _, e in errors)
    failed = next(r for r in rows if r["error"])
    assert failed["stable"] is None and all(failed[m] is None for m in spec.metrics)
    assert [r["stable"] for r in rows if not r["error"]] == [True, True]


def test_tables_read_back_as_written(tmp_path: Path) -> None:
    spec = parse_spec(
        {"base": base(), "grid": {"controller.params.k_mp": [1.0, -5.0, 2.0]}, "metrics": ["rmse"]}
    )
    rows = run_chunk(plan_of(spec), design(spec))
    for suffix in (".jsonl", ".csv", ".parquet"):
        write_table(rows, spec.paths, spec.metrics, tmp_path / f"t{suffix}")
    assert [json.loads(line) for line in (tmp_path / "t.jsonl").read_text().splitlines()] == rows
    assert pq.read_table(tmp_path / "t.parquet").to_pylist() == rows
    with (tmp_path / "t.csv").open(newline="") as f:
        table = list(csv.DictReader(f))
    assert list(table[0]) == ["controller.params.k_mp", "stable", "rmse", "error.field", "error.message"]
    assert [float(r["rmse"]) if r["rmse"] else None for r in table] == [r["rmse"] for r in rows]
    assert [r["error.field"] for r in table] == ["", "controller.params.k_mp", ""]
    with pytest.raises(ValueError, match="xlsx"):
        write_table(rows, spec.paths, spec.metrics, tmp_path / "t.xlsx")


def test_local_pool_gives_the_rows_in_input_order(pool: LocalExecutor) -> None:
    spec = parse_spec({"base": base(), "grid": {"duration": [0.2, 0.01, 0.1, 0.02, 0.15, 0.01, 0.05]}})
    rows = run_sweep(spec, pool, chunk=1)
    assert rows == run_chunk(plan_of(spec), design(spec))


def test_cancel_keeps_the_rows_computed(pool: LocalExecutor) -> None:
    spec = parse_spec({"base": base(), "grid": {"controller.params.k_mp": list(np.linspace(0.5, 2.0, 40))}})
    seen: list[int] = []
    rows = run_sweep(
        spec, pool, chunk=2, cancelled=lambda: bool(seen), progress=lambda done, n: seen.append(done)
    )
    full = run_chunk(plan_of(spec), design(spec))
    assert 2 <= len(rows) < len(full)
    assert all(row in full for row in rows)
    ks = [r["controller.params.k_mp"] for r in rows]
    assert ks == sorted(ks)  # in input order


def test_a_list_field_varies_whole_or_by_element_as_run_scenario_computes_it() -> None:
    notch = {"kind": "notch", "frequency": 1600.0}
    spec = parse_spec(
        {
            "base": {k: v for k, v in PIEZO.items() if k != "metrics"},
            "grid": {
                "controller.params.filters": [[], [notch], [{"kind": "notch"}], 5.0],
                "controller.params.modes.1.omega_n": [9000.0, MODE_3.omega_n],  # the base's default modes
            },
            "metrics": PIEZO["metrics"],
        }
    )
    assert spec.units()["controller.params.modes.1.omega_n"] == "rad/s"
    rows = run_chunk(plan_of(spec), design(spec))
    assert [r["controller.params.filters"] for r in rows[::2]] == [[], [notch], [{"kind": "notch"}], 5.0]
    assert [r["error"]["field"] for r in rows if r["error"]] == [
        "controller.params.filters.0.frequency"
    ] * 2 + ["controller.params.filters"] * 2
    for row in rows[:4]:
        modes = [
            MODE_1.model_dump(),
            {"omega_n": row["controller.params.modes.1.omega_n"], "zeta": MODE_3.zeta},
        ]
        params = {"filters": row["controller.params.filters"], "modes": modes}
        expected = run_scenario({**spec.base, "controller": {"name": "mrzv", "params": params}})
        assert (row["stable"], row["rmse"], row["overshoot_percent"], row["error"]) == (
            expected["stable"],
            expected["metrics"]["rmse"],
            expected["metrics"]["overshoot_percent"],
            None,
        )
    assert rows[0]["rmse"] != rows[1]["rmse"] and rows[0]["rmse"] != rows[2]["rmse"]


def test_list_columns_are_json_text_in_csv_and_parquet(tmp_path: Path) -> None:
    shaped = {"k_mp": 1.0, "impulse_times": [0.0, 0.01], "impulse_amplitudes": [0.5, 0.5]}
    spec = parse_spec(
        {
            "base": base(controller={"name": "mrzv", "params": shaped}),
            "grid": {"controller.params.filters": [[], [LOW_PASS, LOW_PASS], 2.0]},
            "random": {"n": 2, "vary": {"controller.params.impulse_times.1": {"uniform": [5e-3, 0.01]}}},
            "metrics": ["rmse"],
        }
    )
    rows = run_chunk(plan_of(spec), design(spec))
    assert spec.units()["controller.params.impulse_times.1"] == "s"
    assert [r["error"]["field"] for r in rows if r["error"]] == ["controller.params.filters"] * 2
    assert rows[0]["rmse"] != rows[1]["rmse"] != rows[2]["rmse"]  # each draw and filter changes the run
    for suffix in (".jsonl", ".csv", ".parquet"):
        write_table(rows, spec.paths, spec.metrics, tmp_path / f"t{suffix}")
    assert [json.loads(line) for line in (tmp_path / "t.jsonl").read_text().splitlines()] == rows
    parquet = pq.read_table(tmp_path / "t.parquet").to_pylist()
    with (tmp_path / "t.csv").open(newline="") as f:
        table = list(csv.DictReader(f))
    for read in (parquet, table):
        assert [json.loads(r["controller.params.filters"]) for r in read] == [
            r["controller.params.filters"] for r in rows
        ]
    assert [r["controller.params.impulse_times.1"] for r in parquet] == [
        r["controller.params.impulse_times.1"] for r in rows
    ]


def test_chunks_cover_the_sweep_in_order_with_the_last_round_cut_finer() -> None:
    spans = chunk_spans(1000, 167, 2)
    sizes = [b - a for a, b in spans]
    assert (
        spans[0][0] == 0
        and spans[-1][1] == 1000
        and all(a == b for (_, a), (b, _) in itertools.pairwise(spans))
    )
    assert max(sizes[:4]) <= 167 and min(sizes[:4]) >= 166 and len(sizes) == 4 + 8 and max(sizes[4:]) <= 42
    assert sum(sizes[4:]) == 2 * 167  # the last round: one chunk per worker, cut in 4
    assert [b - a for a, b in chunk_spans(1000, 167, 1)] == [
        167,
        166,
        167,
        167,
        166,
        167,
    ]  # one worker: no tail
    assert chunk_spans(10, 3, 2, tail_split=1) == [(0, 2), (2, 5), (5, 8), (8, 10)]
    assert chunk_spans(5, 100, 2) == [(i, i + 1) for i in range(5)]
