"""The full time-domain solver behind the fast evaluator's interface: one run per section.

:class:`FullEvaluator` has the call of :meth:`solver.fast.FastEvaluator.evaluate` (rows of
profile arrays in, one :class:`solver.fast.FastResult` entry per row out) and runs
:func:`solver.simulate.simulate_arrays` on every row: the profile referred to its end chord,
the front wheelset from the first sample to the last, peaks of the 20 Hz low-passed histories
over the judged range of front-wheelset positions. Rows run in this process or as tasks on any
:class:`concurrent.futures.Executor` (:func:`solver.sweeps.parallel.make_executor`); every task runs
with one BLAS thread, so the results do not depend on the executor.

:meth:`FullEvaluator.evaluate_runs` is :meth:`solver.fast.FastEvaluator.evaluate_runs` on the
full solver: one task (:func:`evaluate_run`) per run of sections, ONE integration over the run
(:func:`solver.simulate.simulate_arrays_ranges`), the histories filtered once, then the peaks
and contact_lost per judged range.

``contact_lost`` is the full solver's flag, which has the one definition both evaluators share
(:func:`solver.indices.contact_lost`: a low-passed wheel load below
:data:`solver.indices.CONTACT_LOSS_LOAD_N` in the judged range). Where it is True the index
arrays hold what the fast evaluator's do there (see :class:`solver.fast.FastResult`): the
unloading at or above the contact-loss unloading (the full solver reports 1) and the bounded
Q/P |Q| / max(P, CONTACT_LOSS_LOAD_N) (:func:`solver.simulate.bounded_derailment_coefficient`),
so that the arrays stay finite for the environments; ``FastResult.indices`` gives Q/P NaN
(undefined) there, as ``SimulationResult.indices`` does.
"""

from __future__ import annotations

import concurrent.futures as cf
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from . import indices as ix
from .fast import FastResult, _section_rows, checked_rows, checked_runs, judged_range
from .model import MODES, build_model
from .params import ModelParams
from .simulate import (
    SPEED_RANGE_KMH,
    bounded_derailment_coefficient,
    check_profile_length,
    simulate_arrays,
    simulate_arrays_ranges,
)
from .sweeps.parallel import blas_threads, run_tasks
from .validation import check_range

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import ArrayLike

__all__ = ["FullEvaluator", "RowTask", "RunTask", "evaluate_row", "evaluate_run"]


@dataclass(frozen=True)
class RowTask:
    """One section for :func:`evaluate_row` (picklable: arrays and plain values)."""

    speed_kmh: float
    dx_m: float
    vertical_left_m: np.ndarray
    vertical_right_m: np.ndarray
    lateral_left_m: np.ndarray
    lateral_right_m: np.ndarray
    params: ModelParams
    mode: str
    judge_from_m: float | None
    judge_to_m: float | None


def evaluate_row(task: RowTask) -> tuple[float, float, float, float, bool]:
    """(acc front, acc centre, unloading, Q/P, contact_lost) of one section
    (:data:`solver.indices.FAST_INDEX_NAMES` and the flag), 20 Hz low-passed peaks over the
    judged range (the executor task; one BLAS thread); Q/P bounded where contact is lost."""
    with blas_threads(1):  # bit-identical results whatever the executor
        r = simulate_arrays(task.speed_kmh, task.dx_m, task.vertical_left_m,
                            task.vertical_right_m, task.lateral_left_m, task.lateral_right_m,
                            params=task.params, mode=task.mode,
                            judge_from_m=task.judge_from_m, judge_to_m=task.judge_to_m)
        vals = dict(r.indices)
        if r.contact_lost:
            vals["derailment_coefficient"] = bounded_derailment_coefficient(r, r.judged_mask)
    return (*(vals[k] for k in ix.FAST_INDEX_NAMES), bool(r.contact_lost))


@dataclass(frozen=True)
class RunTask:
    """One run of sections for :func:`evaluate_run` (picklable: arrays and plain values):
    ``profiles_m`` (4, n_x) vertical left/right, lateral left/right; ``judge_ranges_m``
    (k, 2) rows [from, to] of front-wheelset position past the first sample."""

    speed_kmh: float
    dx_m: float
    profiles_m: np.ndarray
    judge_ranges_m: np.ndarray
    params: ModelParams
    mode: str


def evaluate_run(task: RunTask) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                         np.ndarray]:
    """(acc front, acc centre, unloading, Q/P, contact_lost), arrays of shape (k,): the
    20 Hz low-passed peaks of ONE full-solver run over each judged range (the executor task;
    one BLAS thread; :func:`solver.simulate.simulate_arrays_ranges`)."""
    u = task.profiles_m
    with blas_threads(1):  # bit-identical results whatever the executor
        res, judged = simulate_arrays_ranges(task.speed_kmh, task.dx_m, u[0], u[1], u[2], u[3],
                                             judge_ranges_m=task.judge_ranges_m,
                                             params=task.params, mode=task.mode)
        vals = [dict(j.indices) for j in judged]
        for v, j in zip(vals, judged):
            if j.contact_lost:
                v["derailment_coefficient"] = bounded_derailment_coefficient(res, j.mask)
    cols = [[v[k] for v in vals] for k in ix.FAST_INDEX_NAMES]
    return (*(np.asarray(c, float) for c in cols),
            np.asarray([j.contact_lost for j in judged], bool))


def _rows(name: str, value: ArrayLike, shape: tuple[int, ...] | None) -> np.ndarray:
    a = _section_rows(name, value)
    if shape is not None and a.shape != shape:
        raise ValueError(f"profile shapes differ: {name} has shape {a.shape}, "
                         f"vertical_left_m has {shape}")
    return a


class FullEvaluator:
    """:meth:`evaluate` like :class:`solver.fast.FastEvaluator`, on the full solver.

    Parameters
    ----------
    params : model parameters (default :class:`~solver.params.ModelParams`).
    mode : solver mode, ``"full"``, ``"vertical"`` or ``"rigid"`` (see
        :func:`solver.simulate.simulate`).
    executor : a :class:`concurrent.futures.Executor` running one task per section (e.g. from
        :func:`solver.sweeps.parallel.make_executor`; not shut down here); None = a loop in this
        process.
    """

    def __init__(self, params: ModelParams | None = None, mode: str = "full",
                 executor: cf.Executor | None = None) -> None:
        if mode not in MODES:
            raise ValueError(f"mode={mode!r} is out of range: must be one of {MODES}")
        if executor is not None and not isinstance(executor, cf.Executor):
            raise ValueError(f"executor={executor!r} is out of range: must be a "
                             "concurrent.futures.Executor or None")
        self.params = params or ModelParams()
        self.mode = mode
        self.executor = executor

    def evaluate_rows(self, speeds_kmh: ArrayLike, dx_m: float, profiles_m: np.ndarray, *,
                      judge_from_m: float | None = None,
                      judge_to_m: float | None = None) -> FastResult:
        """Rows at their own speeds, as :meth:`solver.fast.FastEvaluator.evaluate_rows`:
        ``profiles_m`` (n_sections, 4, n_x) = vertical left/right, lateral left/right (m)."""
        speeds, u = checked_rows(speeds_kmh, profiles_m)
        u = np.asarray(u, float)
        return self._run(speeds, dx_m, u[:, 0], u[:, 1], u[:, 2], u[:, 3], judge_from_m, judge_to_m)

    def evaluate_runs(self, speeds_kmh: ArrayLike, dx_m: float, profiles_m: Sequence[ArrayLike] | np.ndarray,
                      judge_ranges_m: Sequence[ArrayLike] | np.ndarray) -> list[FastResult]:
        """Runs of sections, each ONE full-solver run at its speed judged over several
        ranges, as :meth:`solver.fast.FastEvaluator.evaluate_runs`: ``speeds_kmh`` (n_runs,),
        ``profiles_m[r]`` (4, n_x_r) vertical left/right, lateral left/right (m),
        ``judge_ranges_m[r]`` (k_r, 2) rows [from, to] of front-wheelset position past the
        run's first sample (0 <= from < to <= (n_x_r - 1) dx_m); one :class:`FastResult`
        with arrays of length k_r per run.

        Each run is :func:`solver.simulate.simulate_arrays_ranges` (the profile referred to
        its end chord, the front wheelset from its first sample to its last, the histories
        filtered once, then the peaks and contact_lost per range; range i gives exactly what
        :meth:`evaluate_rows` gives for that row judged over range i), one task per run on
        the executor. ``contact_lost`` as in :meth:`evaluate`. Every input is checked
        (each run at least the car's wheel span long) before any task is submitted.
        """
        model = build_model(self.params)
        span = float(-model.wheelset_x_m.min())
        c = checked_runs(speeds_kmh, dx_m, profiles_m, judge_ranges_m, min_length_m=span,
                         speed_range_kmh=SPEED_RANGE_KMH)
        tasks = [RunTask(float(c.speeds_kmh[r]), c.dx_m, c.profiles_m[r], c.ranges_of(r),
                         self.params, self.mode) for r in range(len(c.profiles_m))]
        if self.executor is None:
            out = [evaluate_run(t) for t in tasks]
        else:
            out = run_tasks(evaluate_run, tasks, self.executor, progress=False)
        return [FastResult(car_body_acc_front=acc_f, car_body_acc_centre=acc_c,
                           wheel_unloading=unload, derailment_coefficient=qp, contact_lost=lost)
                for acc_f, acc_c, unload, qp, lost in out]

    def evaluate(self, speed_kmh: float, *, dx_m: float, vertical_left_m: np.ndarray,
                 vertical_right_m: np.ndarray, lateral_left_m: np.ndarray | None = None,
                 lateral_right_m: np.ndarray | None = None,
                 judge_from_m: float | None = None,
                 judge_to_m: float | None = None) -> FastResult:
        """Peaks per section (rows of 2-D (n_sections, n_x) arrays sampled every ``dx_m``;
        the arguments after ``speed_kmh`` keyword-only).

        As :meth:`solver.fast.FastEvaluator.evaluate`, except that judge_from_m = judge_to_m =
        None judges the run 0 <= X <= (n_x - 1) dx_m (the full solver stops when the front
        wheelset reaches the last sample). Each row must be at least the car's wheel span
        long. Inputs are checked (:func:`solver.simulate.simulate_arrays`) before any task
        is submitted.
        """
        zl = _rows("vertical_left_m", vertical_left_m, None)
        speeds = np.full(zl.shape[0], check_range("speed_kmh", speed_kmh, *SPEED_RANGE_KMH))
        return self._run(speeds, dx_m, vertical_left_m, vertical_right_m, lateral_left_m,
                         lateral_right_m, judge_from_m, judge_to_m)

    def _run(self, speeds: np.ndarray, dx_m: float, vertical_left_m: np.ndarray, vertical_right_m: np.ndarray,
             lateral_left_m: np.ndarray | None, lateral_right_m: np.ndarray | None,
             judge_from_m: float | None, judge_to_m: float | None) -> FastResult:
        """Check every input, then run one task per row (row i at speeds[i])."""
        for v in np.unique(speeds):
            check_range("speed_kmh", float(v), *SPEED_RANGE_KMH)
        check_range("dx_m", dx_m, 1e-3, 2.0)
        zl = _rows("vertical_left_m", vertical_left_m, None)
        zr = _rows("vertical_right_m", vertical_right_m, zl.shape)
        yl = np.zeros_like(zl) if lateral_left_m is None else _rows("lateral_left_m", lateral_left_m, zl.shape)
        yr = np.zeros_like(zl) if lateral_right_m is None else _rows("lateral_right_m", lateral_right_m, zl.shape)
        for name, a in (("vertical_left_m", zl), ("vertical_right_m", zr),
                        ("lateral_left_m", yl), ("lateral_right_m", yr)):
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name} contains non-finite values: must be finite")
        length = check_profile_length(build_model(self.params), zl.shape[1], float(dx_m))
        judged_range(judge_from_m, judge_to_m, length)
        tasks = [RowTask(float(speeds[i]), float(dx_m), zl[i], zr[i], yl[i], yr[i], self.params,
                         self.mode, judge_from_m, judge_to_m) for i in range(zl.shape[0])]
        if self.executor is None:
            out = [evaluate_row(t) for t in tasks]
        else:
            out = run_tasks(evaluate_row, tasks, self.executor, progress=False)
        cols = list(zip(*out)) if out else [()] * 5
        acc_f, acc_c, unload, qp = (np.asarray(c, float) for c in cols[:4])
        lost = np.asarray(cols[4], bool)
        return FastResult(car_body_acc_front=acc_f, car_body_acc_centre=acc_c,
                          wheel_unloading=unload, derailment_coefficient=qp, contact_lost=lost)
