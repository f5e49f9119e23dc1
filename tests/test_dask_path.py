"""The Dask path of the sweeps and evaluations (``--dask ADDRESS``, ``make_executor(dask_address=)``)
gives exactly the results of the local process pool.

One in-process Dask cluster (``distributed.LocalCluster(processes=False)``: scheduler and one
worker thread in this process, reached at its ``inproc://`` address) serves every test: a fast
threshold table and a heuristic's evaluation, each through the CLI with the scheduler's address
and through the Python API, compared with a local process pool (2 workers): bit for bit through
the API, and the CLI's output equals what the pool's results print.
tests/test_parallel.py runs a full-solver threshold sweep on a multi-process LocalCluster.
distributed is in the ``dev`` extra; without it these tests are skipped.
"""

from __future__ import annotations

import contextlib
import io
import json
import os

import numpy as np
import pytest

distributed = pytest.importorskip(
    "distributed", reason="dask.distributed is not installed (pip install -e '.[dev]' or "
                          "'tunnelgym[dask]'): the --dask path cannot be tested")

from tunnelgym.cli import main  # noqa: E402

SMALL = "tunnelgym/TunnelMaintenanceSmall-v1"
THRESHOLDS = ["thresholds", "--mode", "fast", "--speeds", "80,100", "--wavelengths", "20,40",
              "--max-depth", "0.3", "--no-cache", "--no-progress"]
EVALUATE = ["evaluate", "--policy", "practice-rules", "--env", SMALL, "--episodes", "6",
            "--seed", "11", "--horizon-months", "6", "--json"]
KW = {"horizon_months": 6, "max_episode_steps": 6}
_BLAS_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


@pytest.fixture(scope="module")
def local_pool():
    """The local process-pool results (2 workers), computed before the cluster starts: the pool
    forks while the parent is single-threaded (fast); the evaluation first, as a sweep's
    progress bar leaves tqdm's monitor thread behind (later pools then spawn: slower)."""
    from agents.parallel_evaluation import evaluate_parallel
    from agents.policy_spec import policy_spec
    from solver.sweeps.parallel import make_executor
    from solver.sweeps.thresholds import compute_thresholds

    with make_executor(workers=2) as ex:
        stats = evaluate_parallel(policy_spec("practice-rules"), SMALL, 6, 11, env_kwargs=KW,
                                  executor=ex, n_chunks=2)
    table = compute_thresholds([80, 100], [20, 40], max_depth_m=0.3, mode="fast", workers=2,
                               use_cache=False)
    assert table.executor == "processes"
    return {"table": table, "stats": stats}


@pytest.fixture(scope="module")
def cluster(local_pool):
    saved = {k: os.environ.get(k) for k in _BLAS_ENV}
    try:
        with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                      dashboard_address=None) as c:
            yield c
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _main(argv) -> str:
    """``tunnelgym ARGV``'s stdout (exit code 0 asserted)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(argv)
    assert code == 0, argv
    return out.getvalue()


@contextlib.contextmanager
def _runs_on(cluster, task: str):
    """Asserts that the block sends tasks of the function ``task`` through the scheduler."""
    before = cluster.scheduler.transition_counter
    yield
    assert cluster.scheduler.transition_counter > before, "no task went through the scheduler"
    assert task in cluster.scheduler.task_prefixes, sorted(cluster.scheduler.task_prefixes)


def test_thresholds_api_on_dask_equal_the_local_pool(cluster, local_pool):
    from solver.sweeps.thresholds import compute_thresholds

    pool = local_pool["table"]
    for address in (cluster, cluster.scheduler_address):
        table = compute_thresholds([80, 100], [20, 40], max_depth_m=0.3, mode="fast",
                                   dask_address=address, use_cache=False)
        assert table.executor == "dask"
        assert table.same_thresholds(pool)  # bit for bit
        for a, b in zip(pool.cells, table.cells):
            assert [e.to_dict() for e in a.evaluations] == [e.to_dict() for e in b.evaluations]


def test_thresholds_cli_dask_address_equals_the_local_pool(cluster, local_pool, tmp_path):
    csv = tmp_path / "dask.csv"
    with _runs_on(cluster, "threshold_cell"):
        text = _main(THRESHOLDS + ["--dask", cluster.scheduler_address, "--csv", str(csv)])
    assert "(dask)" in text, text
    pool = local_pool["table"]
    # what `--workers 2 --csv` writes for the pool's table (6 significant digits)
    assert csv.read_text() == pool.to_csv(["80", "100"], ["20", "40"])
    assert pool.format_text(["80", "100"], ["20", "40"]) in text
    assert any(c.depth("comfort") is not None for c in pool.cells)


def test_evaluation_api_on_dask_equals_the_local_pool(cluster, local_pool):
    from agents.evaluation import METRICS
    from agents.parallel_evaluation import evaluate_parallel
    from agents.policy_spec import policy_spec
    from solver.sweeps.parallel import executor_kind, make_executor

    pool = local_pool["stats"]
    with distributed.Client(cluster.scheduler_address) as client:
        with make_executor(dask_address=client) as ex:
            assert executor_kind(ex) == "dask"
            stats = evaluate_parallel(policy_spec("practice-rules"), SMALL, 6, 11, env_kwargs=KW,
                                      executor=ex, n_chunks=3)
        assert client.status == "running"  # a Client passed in is used, not closed
    np.testing.assert_array_equal(stats.seeds, pool.seeds)
    for name in METRICS:
        np.testing.assert_array_equal(getattr(stats, name), getattr(pool, name), err_msg=name)


def test_evaluate_cli_dask_address_equals_the_local_pool(cluster, local_pool):
    from agents.evaluation import summarize
    from tunnelgym.json_output import json_safe as _json_safe

    with _runs_on(cluster, "evaluate_chunk"):
        out = json.loads(_main(EVALUATE + ["--dask", cluster.scheduler_address]))
    expected = _json_safe(summarize(local_pool["stats"], seed=11))
    assert {k: out[k] for k in expected} == expected
    assert out["n_episodes"] == 6 and out["policy"] == "practice-rules"
