"""A Dask worker lost mid-sweep does not fail the sweep (solver.sweeps.driver.run_cells on Dask).

A LocalCluster of 2 worker processes runs a sweep whose cells are stored in the result cache as
they return; once some are stored, one worker process is killed (SIGKILL). The scheduler runs
its cells on the other worker (or on the one its nanny restarts), and the sweep returns the
results of an undisturbed run, every cell in the cache. The slow variant does the same with
real threshold cells (fast mode), compared bit for bit with an in-process run.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from dataclasses import dataclass

import pytest

distributed = pytest.importorskip(
    "distributed", reason="dask.distributed is not installed (pip install -e '.[dev]' or "
                          "'tunnelgym[dask]'): the --dask path cannot be tested")

from solver.sweeps.driver import run_cells  # noqa: E402
from solver.sweeps.parallel import make_executor  # noqa: E402
from solver.sweeps.result_cache import ResultCache  # noqa: E402

_BLAS_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
N_CELLS = 12


def _synthetic_cells():
    """(cell class, cell function): a 0.4 s cell (its result: x, y, the worker's pid and the time it
    finished). Local objects, so that Dask pickles them by value
    (cloudpickle) and its workers need not import this module (and the solver behind it)."""

    @dataclass(frozen=True)
    class Cell:
        x: int

        def cache_payload(self) -> dict:
            return {"kind": "worker-loss-test-cell", "x": self.x}

        def cost(self) -> float:
            return 1.0

    def slow_cell(task: Cell) -> dict:
        time.sleep(0.4)
        return {"x": task.x, "y": (task.x + 0.1) ** 0.5 / 7.0, "pid": os.getpid(), "finished": time.time()}

    return Cell, slow_cell


@pytest.fixture
def cluster():
    saved = {k: os.environ.get(k) for k in _BLAS_ENV}  # the nanny sets them in this process too
    try:
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      dashboard_address=None) as c:
            yield c
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _kill_a_worker_once_cached(cluster, root, n_cached: int, n_cells: int, timeout_s: float = 120.0) -> dict:
    """Start a thread that SIGKILLs one worker process once ``n_cached`` results are in ``root``;
    returns its report (``killed``: the pid, ``at``: when, ``cached_then``: the results stored by then,
    ``unfinished``: the tasks the scheduler had not finished then)."""
    with distributed.Client(cluster) as client:
        pid = next(iter(client.run(os.getpid).values()))
    report: dict = {}

    def kill() -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            cached = len(list(root.glob("*.json"))) if root.exists() else 0
            if cached >= n_cached:
                report["cached_then"] = cached
                report["at"] = time.time()
                report["unfinished"] = sum(ts.state in ("queued", "processing", "waiting", "no-worker")
                                           for ts in list(cluster.scheduler.tasks.values()))
                os.kill(pid, signal.SIGKILL)
                report["killed"] = pid
                return
            time.sleep(0.02)

    thread = threading.Thread(target=kill, daemon=True)
    thread.start()
    report["thread"] = thread
    return report


def test_a_killed_worker_does_not_fail_the_sweep(cluster, tmp_path):
    cell, slow_cell = _synthetic_cells()
    tasks = [cell(i) for i in range(N_CELLS)]
    cache = ResultCache(tmp_path, "cells")
    with make_executor(dask_address=cluster) as ex:  # (no initializer: the cells need no warm-up)
        report = _kill_a_worker_once_cached(cluster, cache.root, 2, N_CELLS)
        results, n_hit, kind = run_cells(slow_cell, tasks, cache=cache, to_dict=dict, from_dict=dict, executor=ex)
    report["thread"].join(5)
    assert "killed" in report, "no result reached the cache while the sweep ran"
    assert report["unfinished"] > 0, "the worker was killed after the sweep"
    later = [r for r in results if r["finished"] > report["at"]]
    assert later, "every cell had finished when the first results reached the cache"
    assert all(r["pid"] != report["killed"] for r in later), "a cell finished on the killed worker"
    assert kind == "dask" and n_hit == 0
    assert [(r["x"], r["y"]) for r in results] == [(t.x, (t.x + 0.1) ** 0.5 / 7.0) for t in tasks]
    assert len(list(cache.root.glob("*.json"))) == N_CELLS


@pytest.mark.slow
def test_a_killed_worker_does_not_change_a_threshold_table(cluster, tmp_path):
    from solver.sweeps.thresholds import CACHE_NAMESPACE, compute_thresholds

    grid = ([80, 100, 110], [20, 40])
    kw = dict(max_depth_m=0.3, mode="fast")
    reference = compute_thresholds(*grid, workers=1, use_cache=False, **kw)
    report = _kill_a_worker_once_cached(cluster, tmp_path / CACHE_NAMESPACE, 1, 6)
    table = compute_thresholds(*grid, dask_address=cluster, cache_dir=tmp_path, **kw)
    report["thread"].join(5)
    assert "killed" in report and report["unfinished"] > 0, "the worker was killed after the sweep"
    assert table.executor == "dask" and table.same_thresholds(reference)  # bit for bit
    for a, b in zip(reference.cells, table.cells):
        assert [e.to_dict() for e in a.evaluations] == [e.to_dict() for e in b.evaluations]
