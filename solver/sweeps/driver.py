"""The generic cell driver of the sweeps, and the grid checks they share.

A sweep is a list of picklable cell tasks, each with ``cache_payload()`` (every input that
affects its result, hashed into the cache key by
:meth:`solver.sweeps.result_cache.ResultCache.key_for`) and ``cost()``
(relative run time). :func:`run_cells` takes every cell it can from the per-cell cache
(:mod:`solver.sweeps.result_cache`), runs the others on an executor
(:mod:`solver.sweeps.parallel`: the one given, or one made for the sweep with
:func:`~solver.sweeps.parallel.warm_worker` as initializer), the costliest first, with a
progress bar, and stores each result (atomically) the moment it returns, on a local pool as on
Dask. Interrupted (Ctrl-C), it stops the workers it made and raises :class:`SweepInterrupted`,
a :class:`KeyboardInterrupt` saying how many cells the cache holds: the same sweep run again
computes only the others, and gives the same results bit for bit (a cached result is read back
exactly). :func:`solver.sweeps.thresholds.compute_thresholds` and
:func:`solver.sweeps.surfaces.compute_surface` are built on it, and so are the model evaluations
of :func:`solver.calibration.calibrate` and :func:`solver.sensitivity.run_sensitivity`.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable

from ..model import MODES
from ..params import ModelParams
from ..simulate import SPEED_RANGE_KMH
from ..validation import check_range
from .parallel import default_workers, executor_kind, make_executor, run_tasks, warm_worker

if TYPE_CHECKING:
    import concurrent.futures as cf

    from .result_cache import ResultCache

__all__ = ["run_cells", "validate_common", "SweepInterrupted"]


class SweepInterrupted(KeyboardInterrupt):
    """A sweep interrupted (KeyboardInterrupt) after ``n_kept`` of its ``n_cells`` cells were in
    the result cache (those found there and those stored since); ``cache_root``: the cache's
    directory, None when the cache is disabled. ``str()`` is the message for the user:
    ``"<counts> kept in the result cache (<dir>); run the same command again to resume: <resume>"``.

    ``unit``: what a cell is ("cells", "sample chunks", ...); ``counts`` replaces the default
    ``"<n_kept> of <n_cells> <unit>"`` (a command whose tasks are of several kinds lists each),
    ``resume`` the default ``"it computes only the <n_cells - n_kept> missing"`` (a command that
    does not know its total in advance, such as an iterative fit, says what it recomputes).
    """

    def __init__(self, n_kept: int, n_cells: int, cache_root: Path | None, unit: str = "cells", *,
                 counts: str | None = None, resume: str | None = None):
        self.n_kept = int(n_kept)
        self.n_cells = int(n_cells)
        self.cache_root = cache_root
        self.unit = unit
        if cache_root is None:
            msg = f"none of {self.n_cells} {unit} kept: the result cache is disabled"
        else:
            left = self.n_cells - self.n_kept
            counts = counts if counts is not None else f"{self.n_kept} of {self.n_cells} {unit}"
            resume = resume if resume is not None else f"it computes only the {left} missing"
            msg = (f"{counts} kept in the result cache ({cache_root}); "
                   f"run the same command again to resume: {resume}")
        super().__init__(msg)


def _check_grid(name: str, values: Iterable[float], low: float, high: float) -> list[float]:
    vals = [check_range(f"{name}[{i}]", v, low, high) for i, v in enumerate(values)]
    if not vals:
        raise ValueError(f"{name} is empty: give at least one value")
    if len(set(vals)) != len(vals):
        raise ValueError(f"{name}={vals} has duplicate values")
    return vals


def validate_common(speeds_kmh: Iterable[float], wavelengths_m: Iterable[float], mode: str,
                    extra_modes: tuple[str, ...] = ()) -> tuple[list[float], list[float]]:
    """(speeds, wavelengths) of a sweep's grid as float lists, checked: each non-empty, without
    duplicates, speeds in :data:`solver.simulate.SPEED_RANGE_KMH`, wavelengths 0.5-2000 m, and
    ``mode`` one of :data:`solver.model.MODES` or ``extra_modes``."""
    speeds = _check_grid("speeds_kmh", speeds_kmh, *SPEED_RANGE_KMH)
    waves = _check_grid("wavelengths_m", wavelengths_m, 0.5, 2000.0)
    allowed = tuple(MODES) + tuple(extra_modes)
    if mode not in allowed:
        raise ValueError(f"mode={mode!r} is out of range: must be one of {allowed}")
    return speeds, waves


def run_cells(fn: Callable[[Any], Any], tasks: list, *, cache: ResultCache, to_dict: Callable[[Any], Any],
              from_dict: Callable[[Any], Any], executor: cf.Executor | None = None,
              workers: int | None = None, dask_address: Any = None, progress: bool = False,
              desc: str | None = None, params: ModelParams | None = None, mode: str = "full",
              initializer: Callable[..., Any] | None = warm_worker, initargs: tuple | None = None,
              unit: str = "cells") -> tuple[list, int, str]:
    """Results of ``fn(task)`` for every task, from the per-task cache or computed in parallel.

    ``fn``: the module-level cell function (picklable); ``tasks``: cells with
    ``cache_payload()`` and ``cost()``; ``cache``: a
    :class:`~solver.sweeps.result_cache.ResultCache`; ``to_dict`` / ``from_dict``: a result to
    and from its cached JSON (a cached document ``from_dict`` rejects counts as a miss).
    Pending cells run costliest first on ``executor`` (used, not shut down), else on
    ``make_executor(workers, dask_address)`` with ``initializer(*initargs)`` in every worker
    (default :func:`~solver.sweeps.parallel.warm_worker` ``(params, mode)``; None: no
    initializer), made only when a cell is pending (``workers`` default: one process per core,
    at most one per pending cell). Each result is stored as it returns (an unwritable cache: one
    RuntimeWarning, the sweep goes on). Returns (results in task order, number of cache hits,
    executor kind, ``"cache"`` when every cell was a hit); raises :class:`SweepInterrupted`
    (``unit``: what a cell is, for its message) on a KeyboardInterrupt.
    """
    keys = [cache.key_for(t.cache_payload()) for t in tasks]
    results: list[Any] = [None] * len(tasks)
    pending = []
    for i, (_t, k) in enumerate(zip(tasks, keys)):
        hit = cache.get_json(k)
        if hit is not None:
            try:
                results[i] = from_dict(hit)
                continue
            except (KeyError, TypeError, ValueError):
                pass
        pending.append(i)
    n_hit = len(tasks) - len(pending)
    if not pending:
        return results, n_hit, "cache"
    order = sorted(pending, key=lambda i: -tasks[i].cost())
    todo = [tasks[i] for i in order]
    stored = 0
    unwritable = False

    def keep(j: int, result: Any) -> None:
        nonlocal stored, unwritable
        i = order[j]
        results[i] = result
        if not cache.enabled or unwritable:
            return
        try:
            cache.put_json(keys[i], to_dict(result), inputs=tasks[i].cache_payload())
            stored += 1
        except OSError as exc:  # an unwritable cache must not lose the results
            unwritable = True
            warnings.warn(f"result cache not written ({cache.root}): {exc}", RuntimeWarning, stacklevel=2)

    try:
        if executor is not None:
            kind = executor_kind(executor)
            run_tasks(fn, todo, executor, progress=progress, desc=desc, on_result=keep)
        else:
            w = workers
            if w is None and dask_address is None:
                w = min(default_workers(), len(todo))
            init_args = (params, mode) if initargs is None else tuple(initargs)
            with make_executor(w, dask_address, initializer=initializer, initargs=init_args) as ex:
                kind = executor_kind(ex)
                run_tasks(fn, todo, ex, progress=progress, desc=desc, on_result=keep)
    except KeyboardInterrupt:
        raise SweepInterrupted(n_hit + stored, len(tasks), cache.root if cache.enabled else None,
                               unit) from None
    return results, n_hit, kind
