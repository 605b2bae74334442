"""The executors against real worker processes: a local pool and a Dask ``LocalCluster`` (also reached by
its scheduler's address) give bit-identical tables (also with a list-valued field), and a worker killed
mid-sweep loses no row."""

from __future__ import annotations

import multiprocessing
import os
import signal
import socket
import warnings
from collections.abc import Iterator
from typing import Any

import pytest

from simulation.sweep import DaskExecutor, LocalExecutor, SweepSpec, parse_spec, run_sweep
from simulation.sweep.design import design
from simulation.sweep.engine import plan_of, run_chunk

SPEC: dict[str, Any] = {
    "base": {
        "plant": {"model": "friction_oscillator"},
        "controller": {"name": "mrzv", "params": {"k_mp": 1.0}},
        "setpoint": 1e-3,
        "duration": 0.1,
        "sample_rate": 2000.0,
        "sensor": {"noise_std": 1e-9},
    },
    "grid": {
        "controller.params.k_mp": [0.5, 1.0, 2.0, -3.0],
        "controller.params.filters": [[], [{"kind": "low_pass", "frequency": 300.0}]],
    },
    "random": {
        "n": 5,
        "seed": 11,
        "design": "latin_hypercube",
        "vary": {
            "plant.params.coulomb": {"uniform": [0.72, 1.3]},
            "plant.params.zeta": {"normal": [0.03, 0.003]},
        },
    },
}


@pytest.fixture(scope="module")
def spec() -> SweepSpec:
    return parse_spec(SPEC)


@pytest.fixture(scope="module")
def expected(spec: SweepSpec) -> list[dict[str, Any]]:
    """The rows computed in this process."""
    return run_chunk(plan_of(spec), design(spec))


@pytest.fixture(scope="module")
def dask() -> Iterator[DaskExecutor]:
    with DaskExecutor(workers=2) as executor:
        yield executor


def test_rows_are_complete_with_errors_for_the_invalid_gain(expected: list[dict[str, Any]]) -> None:
    assert len(expected) == 40
    assert [r["error"]["field"] for r in expected if r["error"]] == ["controller.params.k_mp"] * 10
    assert all(r["stable"] is True for r in expected if not r["error"])


def test_local_and_dask_give_bit_identical_tables(
    spec: SweepSpec, expected: list[dict[str, Any]], dask: DaskExecutor
) -> None:
    with LocalExecutor(2) as local:
        assert run_sweep(spec, local, chunk=3) == expected
    assert run_sweep(spec, dask, chunk=3) == expected
    assert run_sweep(spec, dask) == expected  # the chunk size chosen by the driver


def test_dask_by_scheduler_address(
    spec: SweepSpec, expected: list[dict[str, Any]], dask: DaskExecutor
) -> None:
    address = dask.client.scheduler.address
    with DaskExecutor(scheduler=address) as remote:
        assert remote.workers == 2
        assert run_sweep(spec, remote, chunk=4) == expected


def test_dask_worker_killed_mid_sweep_loses_nothing(
    spec: SweepSpec, expected: list[dict[str, Any]], dask: DaskExecutor
) -> None:
    pids = list(dask.client.run(os.getpid).values())
    killed: list[int] = []

    def kill_one(done: int, total: int) -> None:
        if not killed:
            killed.append(pids[0])
            os.kill(pids[0], signal.SIGKILL)

    assert run_sweep(spec, dask, chunk=1, progress=kill_one) == expected
    assert killed
    dask.client.wait_for_workers(2, timeout=60)
    assert pids[0] not in dask.client.run(os.getpid).values()


def test_local_worker_killed_mid_sweep_loses_nothing(spec: SweepSpec, expected: list[dict[str, Any]]) -> None:
    killed: list[int] = []

    def kill_one(done: int, total: int) -> None:
        if not killed:
            pid = multiprocessing.active_children()[0].pid
            assert pid is not None
            killed.append(pid)
            os.kill(pid, signal.SIGKILL)

    with LocalExecutor(2) as local:
        assert run_sweep(spec, local, chunk=1, progress=kill_one) == expected
    assert killed


def test_a_dask_cluster_never_needs_the_dashboard_port() -> None:
    """The local cluster's scheduler serves HTTP on a free loopback port: with 8787 held (another cluster, a
    notebook's dashboard) it starts without the port-change warning (an error under pytest)."""
    holder = socket.socket()
    try:
        holder.bind(("127.0.0.1", 8787))
        holder.listen()
    except OSError:
        pass  # held by someone else already: the same situation
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            with DaskExecutor(workers=1) as executor:
                port = executor.client.scheduler_info()["services"]["dashboard"]
        assert port != 8787
        assert not [w for w in caught if "already in use" in str(w.message)]
    finally:
        holder.close()
