"""Executors of the sweeps (solver.sweeps.parallel): in-process, local process pool, Dask LocalCluster.

The pool and the Dask cluster must give the same thresholds as the in-process run, bit for bit:
sweep tasks run with one BLAS thread everywhere (solver.sweeps.parallel.blas_threads), as Dask workers
do anyway (the nanny sets OMP/OPENBLAS/MKL_NUM_THREADS=1 -- in the parent's os.environ too,
which the Dask test restores afterwards).
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing
import operator
import os
import subprocess
import sys
import time

import pytest

from solver.sweeps.parallel import (
    InProcessExecutor,
    chunk,
    executor_kind,
    is_warm,
    make_executor,
    run_tasks,
    warm_worker,
)
from solver.sweeps.thresholds import compute_thresholds, default_limits

COMFORT = default_limits()[0]
_BLAS_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
# one or two cells, comfort limit only, loose tolerance, small max depth
CASE = dict(max_depth_m=0.05, tol_m=2e-3, limits=[COMFORT], use_cache=False)


def _close(a, b, rel=1e-9):
    """Same statuses/causes and depths equal to ``rel`` for every cell and limit."""
    for c in a.cells:
        o = b.cell(c.speed_kmh, c.wavelength_m, c.seed)
        for name, t in c.thresholds.items():
            u = o.thresholds[name]
            assert (t.status, t.cause) == (u.status, u.cause)
            if t.depth_m is None:
                assert u.depth_m is None
            else:
                assert u.depth_m == pytest.approx(t.depth_m, rel=rel, abs=0)


@pytest.fixture(scope="module")
def reference():
    return compute_thresholds([100, 110], [20], workers=1, **CASE)


def test_in_process_executor_runs_at_submit_and_stores_errors():
    calls = []
    with make_executor(workers=1, initializer=calls.append, initargs=("init",)) as ex:
        assert isinstance(ex, InProcessExecutor) and executor_kind(ex) == "inprocess"
        assert calls == ["init"]
        f = ex.submit(operator.add, 2, 3)
        assert f.done() and f.result() == 5
        g = ex.submit(math.sqrt, -1.0)
        assert isinstance(g.exception(), ValueError)
    with pytest.raises(RuntimeError):
        ex.submit(operator.add, 1, 1)


def test_run_tasks_keeps_order_and_reraises():
    with make_executor(workers=2) as ex:
        assert isinstance(ex, cf.ProcessPoolExecutor)
        assert run_tasks(math.sqrt, [16.0, 1.0, 9.0, 4.0], ex, progress=False) == [4.0, 1.0, 3.0, 2.0]
        with pytest.raises(ValueError):
            run_tasks(math.sqrt, [1.0, -1.0, 4.0], ex, progress=False)
    with make_executor(workers=1) as ex:
        assert run_tasks(abs, [-1, -2], ex, progress=True, desc="t") == [1, 2]


_START_METHODS = """
from tqdm import tqdm
from solver.sweeps.parallel import make_executor, run_tasks

def sweep(progress):
    with make_executor(workers=2) as ex:
        assert run_tasks(abs, [-1, -2, -3], ex, progress=progress) == [1, 2, 3]
        return ex._mp_context.get_start_method()

methods = [sweep(True), sweep(False), sweep(True)]  # bars hidden: stderr is a pipe
with tqdm(total=1, disable=True):  # a hidden bar elsewhere leaves tqdm's monitor running
    pass
methods.append(sweep(True))
print(" ".join(methods))
"""


@pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(), reason="no fork")
def test_later_local_pools_still_fork():
    """A hidden tqdm bar starts tqdm's monitor thread and never stops it; the sweeps create no
    hidden bar and the start-method choice ignores that thread, so every pool forks."""
    out = subprocess.run([sys.executable, "-c", _START_METHODS], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["fork"] * 4


def test_make_executor_rejects_bad_workers():
    for bad in (0, -2, 1.5, True):
        with pytest.raises(ValueError, match="workers"):
            with make_executor(workers=bad):
                pass


def test_warm_worker_once_per_process():
    warm_worker()
    assert is_warm()
    t0 = time.perf_counter()
    warm_worker()
    assert time.perf_counter() - t0 < 0.01


def test_blas_threads_restores_the_count():
    from solver.sweeps.parallel import _openblas_controls, blas_threads

    before = [get() for get, _ in _openblas_controls()]
    with blas_threads(1):
        assert all(get() == 1 for get, _ in _openblas_controls())
    assert [get() for get, _ in _openblas_controls()] == before


def test_chunk():
    assert chunk(list(range(5)), 2) == [[0, 1, 2], [3, 4]]
    assert chunk([1], 3) == [[1]]


def test_local_pool_matches_in_process(reference):
    pooled = compute_thresholds([100, 110], [20], workers=2, **CASE)
    assert pooled.executor == "processes"
    _close(reference, pooled)
    assert pooled.same_thresholds(reference)  # bit for bit
    for a, b in zip(reference.cells, pooled.cells):
        assert [e.to_dict() for e in a.evaluations] == [e.to_dict() for e in b.evaluations]
    assert reference.cell(110, 20).depth("comfort") is not None


def test_dask_local_cluster_matches_in_process(reference):
    distributed = pytest.importorskip("distributed")
    saved = {k: os.environ.get(k) for k in _BLAS_ENV}
    try:
        _dask_case(distributed, reference)
    finally:  # the nanny leaves OMP/MKL/OPENBLAS_NUM_THREADS=1 in os.environ
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _dask_case(distributed, reference):
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        via_cluster = compute_thresholds([100, 110], [20], dask_address=cluster, **CASE)
        assert via_cluster.executor == "dask"
        _close(reference, via_cluster)
        assert via_cluster.same_thresholds(reference)  # bit for bit
        # the address string works too, and the workers were warmed once by Client.run
        with make_executor(dask_address=cluster.scheduler_address,
                           initializer=warm_worker) as ex:
            assert executor_kind(ex) == "dask"
            assert run_tasks(math.sqrt, [4.0, 9.0], ex, progress=False) == [2.0, 3.0]
            with distributed.Client(cluster.scheduler_address) as client:
                assert all(client.run(is_warm).values())
