"""Fit model parameters to a target: bounded least squares on log residuals.

:func:`calibrate` fits the named parameters (:mod:`solver.param_space` dotted names) to a
:mod:`solver.targets` target:

* unknowns ``x_j = ln(p_j / p_j,start)`` (every parameter on a log scale, bounds
  ``ln(lo/p0) .. ln(hi/p0)``), residuals ``r_i = w_i ln(model_i / target_i)``; a null
  threshold cell (not reached below the bound ``B``) contributes ``min(0, ln(model_i / B))``,
  zero when the model agrees, and a model threshold not reached up to the evaluated depth
  range counts as that range's end;
* :func:`scipy.optimize.least_squares` (trust-region reflective, bounded) with a
  forward-difference Jacobian in ``x`` (step 1e-3 with the fast evaluator, 2e-2 with the full
  solver), whose columns are evaluated in parallel on a :func:`solver.sweeps.parallel.make_executor`
  executor (local processes or Dask);
* the model in the loop is the fast evaluator (``mode="fast"``) or the full solver
  (``mode="full"``, slow: for indices the fast model does not compute); after a fast fit the
  full solver evaluates the fitted set (``confirm=True``) so both fits are reported;
* approximate 95 % intervals from the Jacobian at the solution: covariance
  ``s^2 (J^T J)^+`` in ``x`` with ``s^2 = sum r^2 / (m - n)`` over the m cells/observations
  with a value, interval ``p exp(+/- 1.96 sigma_x)``; the correlation matrix of the
  estimates, with a warning for pairs with ``|rho| >= 0.95`` (the target cannot tell them
  apart: only a combination is determined); a parameter is reported as *unconstrained* when
  the target does not depend on it (its Jacobian column is ~0) and as *unidentifiable* when it
  enters a null direction of J together with others (e.g. more parameters than data).

Every model evaluation is kept in the per-cell on-disk result cache
(:mod:`solver.sweeps.result_cache`, namespace :data:`CACHE_NAMESPACE`) the moment it returns,
through the sweeps' cell driver :func:`solver.sweeps.driver.run_cells`: a fast-model prediction
of every item at one parameter point, or one item's full-solver value at one point (fit in
``mode="full"`` and the confirmation). A key holds every input of the result: the full parameter
set, the mode, the tolerance and depth range, a sha256 of the target (every item's inputs and
value, not its file name), the start depth of a full-solver item, and the solver's source
fingerprint. The optimiser is deterministic and a cached value is read back exactly (JSON floats
round-trip), so a fit run again (after Ctrl-C, a crash, or to re-plot) requests the same points,
takes them from the cache and gives the same result bit for bit; an interrupted fit raises
:class:`solver.sweeps.driver.SweepInterrupted` saying how many evaluations the cache keeps.
Within one run an in-memory cache (by ``x``) avoids asking twice.

The fitted set is written by :func:`write_fitted` as a complete parameter YAML (the
``--params`` format of the CLI), with the fit summarised in comment lines.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np
import yaml
from scipy.optimize import least_squares

from . import param_space as ps
from .atomic_io import atomic_write_text
from .params import ModelParams, params_to_dict
from .sweeps.driver import SweepInterrupted, run_cells
from .sweeps.parallel import InProcessExecutor, default_workers, executor_kind, make_executor, warm_worker
from .sweeps.result_cache import ResultCache
from .target_model import ItemTask, Prediction, TargetModel, run_item
from .targets import Target, ThresholdTarget

if TYPE_CHECKING:
    import concurrent.futures as cf

__all__ = ["FitQuality", "ParameterEstimate", "CalibrationResult", "calibrate",
           "fit_quality", "residual_vector", "write_fitted", "prepare_fit",
           "CORRELATION_WARNING", "Z95", "CACHE_NAMESPACE"]

Z95 = 1.959964
#: |correlation| from which two fitted parameters are reported as indistinguishable
CORRELATION_WARNING = 0.95
#: residual of an item the model could not evaluate (full solver diverged): a factor e^5
_FAILED_RESIDUAL = 5.0
_DIFF_STEP = {"fast": 1e-3, "full": 2e-2}
#: namespace of the calibration's model evaluations in the on-disk result cache
CACHE_NAMESPACE = "calibration-v1"
#: what one cached task is, in the message of an interrupted fit
_POINT_UNIT = "model evaluations"
_ITEM_UNIT = "full-solver item runs"
_CONFIRM_UNIT = "full-solver confirmation runs"


# ----------------------------------------------------------------------------- fit quality
@dataclass
class FitQuality:
    """Model values against the target: per item and summarised (log ratios)."""

    values: list[float | None]
    log_ratios: list[float | None]   # ln(model / target), None for null cells
    rms_log: float                   # rms of the log ratios over the items with a value
    worst_ratio: float               # max over those of max(model/target, target/model)
    worst_item: str
    n_compared: int
    null_violations: list[tuple[str, float]]  # null cells the model reaches below the bound
    failed: list[str] = field(default_factory=list)

    @property
    def rms_ratio(self) -> float:
        """exp(rms_log): the typical factor between model and target."""
        return float(math.exp(self.rms_log))

    def to_dict(self) -> dict[str, Any]:
        return {"rms_log_ratio": self.rms_log, "rms_ratio": self.rms_ratio,
                "worst_ratio": self.worst_ratio, "worst_item": self.worst_item,
                "n_compared": self.n_compared,
                "null_violations": [{"item": a, "model": b} for a, b in self.null_violations],
                "failed": list(self.failed)}


def _items(target: Target) -> tuple[list[str], np.ndarray, np.ndarray]:
    if isinstance(target, ThresholdTarget):
        return target.labels, target.values, np.ones(len(target.cells))
    return (target.labels, target.values,
            np.array([o.weight for o in target.observations], float))


def residual_vector(target: Target, values: np.ndarray, cap_m: float) -> np.ndarray:
    """The least-squares residuals (see the module docstring) of model ``values``."""
    _, tv, w = _items(target)
    bound = target.null_bound_m if isinstance(target, ThresholdTarget) else None
    r = np.zeros(len(tv))
    for i, (t, m) in enumerate(zip(tv, values)):
        if np.isnan(t):
            if bound is not None and np.isfinite(m):
                r[i] = min(0.0, math.log(max(m, 1e-12) / bound))
            continue
        if isinstance(target, ThresholdTarget):
            mm = cap_m if not np.isfinite(m) else m
        else:
            if not np.isfinite(m) or m <= 0:
                r[i] = _FAILED_RESIDUAL * w[i]
                continue
            mm = m
        r[i] = w[i] * math.log(max(mm, 1e-12) / t)
    return r


def fit_quality(target: Target, values: np.ndarray, cap_m: float) -> FitQuality:
    labels, tv, _ = _items(target)
    bound = target.null_bound_m if isinstance(target, ThresholdTarget) else None
    logs: list[float | None] = []
    vals: list[float | None] = []
    viol: list[tuple[str, float]] = []
    failed: list[str] = []
    for lab, t, m in zip(labels, tv, values):
        vals.append(float(m) if np.isfinite(m) else None)
        if np.isnan(t):
            logs.append(None)
            if bound is not None and np.isfinite(m) and m < bound:
                viol.append((lab, float(m)))
            continue
        if not np.isfinite(m) or m <= 0:
            if isinstance(target, ThresholdTarget):
                logs.append(math.log(cap_m / t))
            else:
                logs.append(None)
                failed.append(lab)
            continue
        logs.append(math.log(m / t))
    valid = [(lab, v) for lab, v in zip(labels, logs) if v is not None]
    if valid:
        arr = np.array([v for _, v in valid])
        rms = float(np.sqrt(np.mean(arr ** 2)))
        k = int(np.argmax(np.abs(arr)))
        worst, worst_item = float(math.exp(abs(arr[k]))), valid[k][0]
    else:
        rms, worst, worst_item = math.nan, math.nan, ""
    return FitQuality(vals, logs, rms, worst, worst_item, len(valid), viol, failed)


# ----------------------------------------------------------------------------- estimates
@dataclass
class ParameterEstimate:
    name: str
    start: float
    value: float
    low: float
    high: float
    ci_low: float | None
    ci_high: float | None
    sigma_log: float | None
    #: "ok", "unconstrained" (the target does not depend on it), "unidentifiable" (only a
    #: combination with other parameters is determined), "poorly constrained" (95 % interval
    #: wider than x10 either way), "at lower bound", "at upper bound"
    status: str

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["ci95"] = [self.ci_low, self.ci_high]
        return d


@dataclass
class CalibrationResult:
    """Everything :func:`calibrate` found (``to_dict`` is the ``--json`` output)."""

    target: Target
    mode: str
    estimates: list[ParameterEstimate]
    correlation: np.ndarray
    warnings: list[str]
    before: FitQuality
    after: FitQuality
    confirmed: FitQuality | None
    start_params: ModelParams
    fitted_params: ModelParams
    n_evaluations: int
    n_iterations: int
    success: bool
    message: str
    wall_fit_s: float
    wall_confirm_s: float
    n_confirm_simulations: int
    executor: str
    cap_m: float
    #: tasks of this run (parameter points of the fast model, full-solver items) taken from the
    #: on-disk result cache, of ``cache_tasks``; ``cache_root``: its directory (None: disabled)
    cache_hits: int = 0
    cache_tasks: int = 0
    cache_root: str | None = None

    @property
    def names(self) -> list[str]:
        return [e.name for e in self.estimates]

    def to_dict(self) -> dict[str, Any]:
        labels, tv, _ = _items(self.target)
        items = []
        for i, lab in enumerate(labels):
            items.append({"item": lab, "target": None if np.isnan(tv[i]) else float(tv[i]),
                          "before": self.before.values[i], "after": self.after.values[i],
                          "full": None if self.confirmed is None else self.confirmed.values[i]})
        corr = [[None if not np.isfinite(v) else float(v) for v in row]
                for row in self.correlation]
        out = {
            "target": {"source": self.target.source, "kind": self.target.kind,
                       "description": self.target.describe()},
            "mode": self.mode,
            "parameters": [e.to_dict() for e in self.estimates],
            "correlation": {"names": self.names, "matrix": corr},
            "warnings": list(self.warnings),
            "fit": {"before": self.before.to_dict(), "after": self.after.to_dict(),
                    "full": None if self.confirmed is None else self.confirmed.to_dict()},
            "items": items,
            "optimizer": {"success": self.success, "message": self.message,
                          "evaluations": self.n_evaluations, "iterations": self.n_iterations},
            "wall_time_s": {"fit": self.wall_fit_s, "confirm": self.wall_confirm_s},
            "confirm_simulations": self.n_confirm_simulations,
            "executor": self.executor,
            "result_cache": {"hits": self.cache_hits, "tasks": self.cache_tasks,
                             "directory": self.cache_root},
        }
        if isinstance(self.target, ThresholdTarget):
            out["tables"] = {"target": self.target.summary(),
                             "before": self.target.summary(_nan(self.before.values)),
                             "after": self.target.summary(_nan(self.after.values)),
                             "full": None if self.confirmed is None else
                             self.target.summary(_nan(self.confirmed.values))}
        return out

    # ---- text
    def format_text(self) -> str:
        L: list[str] = []
        L.append(f"Target: {self.target.describe()}")
        L.append(f"Model in the loop: {self.mode}"
                 + ("" if self.confirmed is None else "; confirmed with the full solver"))
        L.append("")
        L.append(self._items_table())
        L.append("")
        L.append(self._quality_table())
        L.append("")
        L.append(self._estimates_table())
        if len(self.estimates) > 1:
            L.append("")
            L.append(self._correlation_table())
        L.append("")
        L.append(f"Optimizer: {self.message} ({self.n_iterations} iteration(s), "
                 f"{self.n_evaluations} model evaluation(s), {self.wall_fit_s:.1f} s on "
                 f"{self.executor})" + ("" if self.confirmed is None else
                                       f"; full-solver confirmation {self.wall_confirm_s:.1f} s, "
                                       f"{self.n_confirm_simulations} simulation(s)"))
        if self.cache_root is None:
            L.append("Result cache: disabled (every evaluation computed)")
        else:
            L.append(f"Result cache: {self.cache_hits} of {self.cache_tasks} evaluation(s) read back "
                     f"from {self.cache_root}, the others computed and stored")
        for w in self.warnings:
            L.append(f"WARNING: {w}")
        return "\n".join(L)

    def _items_table(self) -> str:
        labels, tv, _ = _items(self.target)
        unit = "m" if isinstance(self.target, ThresholdTarget) else "SI"
        head = ["item", f"target ({unit})", "before", "after", "ratio"]
        if self.confirmed is not None:
            head += ["full", "ratio"]
        rows = [head]

        def num(v: float | None):
            return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.4g}"

        def ratio(m: float | None, t: float):
            if m is None or np.isnan(t):
                return ""
            return f"{m / t:.3f}"

        for i, lab in enumerate(labels):
            t = tv[i]
            tt = "null" if np.isnan(t) else f"{t:.4g}"
            r = [lab, tt, num(self.before.values[i]), num(self.after.values[i]),
                 ratio(self.after.values[i], t)]
            if self.confirmed is not None:
                r += [num(self.confirmed.values[i]), ratio(self.confirmed.values[i], t)]
            rows.append(r)
        return _table(rows, "Per item (model / target ratio after the fit):")

    def _quality_table(self) -> str:
        rows = [["fit", "rms log ratio", "rms ratio", "worst ratio", "worst item",
                 "null cells reached"]]
        for name, q in (("before (start values, " + self.mode + ")", self.before),
                        ("after (" + self.mode + ")", self.after),
                        ("after (full solver)", self.confirmed)):
            if q is None:
                continue
            rows.append([name, f"{q.rms_log:.4f}", f"{q.rms_ratio:.3f}", f"{q.worst_ratio:.3f}",
                         q.worst_item, str(len(q.null_violations))])
        return _table(rows, "Fit (ratio = factor between model and target):")

    def _estimates_table(self) -> str:
        rows = [["parameter", "start", "estimate", "95 % interval", "bounds", "status"]]
        for e in self.estimates:
            ci = ("-" if e.ci_low is None else f"{e.ci_low:.4g} .. {e.ci_high:.4g}")
            rows.append([e.name, f"{e.start:.4g}", f"{e.value:.4g}", ci,
                         f"{e.low:.4g} .. {e.high:.4g}", e.status])
        return _table(rows, "Estimates (95 % intervals from the Jacobian, approximate):")

    def _correlation_table(self) -> str:
        n = self.names
        rows = [[""] + [f"[{j}]" for j in range(len(n))]]
        for i, a in enumerate(n):
            rows.append([f"[{i}] {a}"] + ["-" if not np.isfinite(v) else f"{v:+.3f}"
                                          for v in self.correlation[i]])
        return _table(rows, "Correlation of the estimates:")


def _nan(vals: Sequence[float | None]) -> list[float]:
    return [math.nan if v is None else v for v in vals]


def _table(rows: list[list[str]], title: str) -> str:
    widths = [max(len(r[c]) for r in rows) for c in range(len(rows[0]))]
    out = [title, "  ".join(h.ljust(widths[c]) for c, h in enumerate(rows[0])).rstrip(),
           "  ".join("-" * w for w in widths)]
    for r in rows[1:]:
        out.append("  ".join((x.ljust(widths[c]) if c == 0 else x.rjust(widths[c]))
                             for c, x in enumerate(r)).rstrip())
    return "\n".join(out)


# ----------------------------------------------------------------------------- the fit
@dataclass(frozen=True)
class _PointTask:
    """The fast model's values of every target item at one parameter set (one cell of
    :func:`solver.sweeps.driver.run_cells`)."""

    model: TargetModel
    params: ModelParams

    def cache_payload(self) -> dict[str, Any]:
        """Every input of the prediction: the model's (mode, target, depth range, tolerance) and
        the full parameter set (the solver fingerprint is added by the cache)."""
        return {"kind": "calibration-point", "model": self.model.cache_payload(),
                "params": params_to_dict(self.params)}

    def cost(self) -> float:
        return 1.0


def _predict_point(task: _PointTask) -> Prediction:
    return task.model.predict_fast(task.params)


def _prediction_to_dict(pred: Prediction) -> dict[str, Any]:
    """A prediction as cached JSON (floats exact; NaN and infinities as the cache spells them)."""
    return {"values": [float(v) for v in pred.values],
            "contact_loss": [bool(b) for b in pred.contact_loss],
            "n_simulations": int(pred.n_simulations), "notes": [str(n) for n in pred.notes]}


def _prediction_from_dict(d: dict[str, Any], n_items: int) -> Prediction:
    """Inverse of :func:`_prediction_to_dict` (ValueError if it is not ``n_items`` values)."""
    vals = np.array([float(v) for v in d["values"]], float)
    lost = np.array([bool(b) for b in d["contact_loss"]], bool)
    if vals.shape != (n_items,) or lost.shape != (n_items,):
        raise ValueError(f"cached prediction has {vals.size} value(s), expected {n_items}")
    return Prediction(vals, lost, int(d["n_simulations"]), [str(n) for n in d["notes"]])


def _item_to_dict(result: tuple[float, bool, int, list[str]]) -> dict[str, Any]:
    """A :func:`solver.target_model.run_item` result as cached JSON."""
    value, lost, n_sims, notes = result
    return {"value": float(value), "contact_lost": bool(lost), "n_simulations": int(n_sims),
            "notes": [str(n) for n in notes]}


def _item_from_dict(d: dict[str, Any]) -> tuple[float, bool, int, list[str]]:
    """Inverse of :func:`_item_to_dict`."""
    return (float(d["value"]), bool(d["contact_lost"]), int(d["n_simulations"]),
            [str(n) for n in d["notes"]])


@dataclass(frozen=True)
class FitSetup:
    """A checked fit: names, start values and bounds (:func:`prepare_fit`)."""

    names: tuple[str, ...]
    start: tuple[float, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]


def prepare_fit(params: ModelParams, fit: Sequence[str],
                bounds: dict[str, tuple[float, float]] | None = None) -> FitSetup:
    """Check the fitted names and their bounds before any simulation (ValueError naming the
    parameter): each name exists and is positive, each bound is a valid value of its
    parameter, the start value lies inside its bounds, every bound belongs to a fitted name."""
    names = ps.unique(fit, "--fit")
    bounds = dict(bounds or {})
    extra = [b for b in bounds if b not in names]
    if extra:
        raise ValueError(f"--bounds given for {extra}, which are not fitted (--fit "
                         f"{','.join(names)})")
    start, lo, hi = [], [], []
    for n in names:
        v = ps.get_value(params, n)
        if not v > 0:
            raise ValueError(f"--fit {n}: its start value is {v:g}: must be > 0 (parameters are "
                             "fitted on a log scale; give a positive start with --params)")
        if n in bounds:
            a, b = ps.check_bounds(params, n, *bounds[n])
        else:
            a, b = ps.default_bounds(params, n)
        if not a <= v <= b:
            raise ValueError(f"--bounds {n}={a:g}:{b:g}: the start value {v:g} is outside the "
                             "bounds (widen them or give a start inside with --params)")
        start.append(v)
        lo.append(a)
        hi.append(b)
    return FitSetup(tuple(names), tuple(start), tuple(lo), tuple(hi))


class _Objective:
    """Residuals in x = ln(p / p0); batches Jacobian columns; keeps every evaluation.

    An evaluation is looked up in the in-memory cache (by ``x``), then in the on-disk result
    cache ``store`` (by its inputs); the missing ones run on ``executor`` through
    :func:`solver.sweeps.driver.run_cells`, stored as each returns. A single fast-model point
    runs in this process (it fills the model's unit-depth profiles); before the first batch of
    fast points that goes to worker processes, the model predicts the start point here, so that
    the profiles travel with the tasks. ``requested`` records the cache key of every task of the
    run by kind, for :meth:`interrupted`.
    """

    def __init__(self, model: TargetModel, base: ModelParams, setup: FitSetup, executor: cf.Executor,
                 progress: bool, store: ResultCache):
        self.model = model
        self.base = base
        self.setup = setup
        self.executor = executor
        self.progress = progress
        self.store = store
        self.cache: dict[bytes, np.ndarray] = {}
        self.n_eval = 0
        self.cache_hits = 0
        self.cache_tasks = 0
        self.requested: dict[str, dict[str, None]] = {}
        self._warm = False
        self.step = _DIFF_STEP[model.mode]
        self.lb = np.log(np.array(setup.low) / np.array(setup.start))
        self.ub = np.log(np.array(setup.high) / np.array(setup.start))

    def params(self, x: np.ndarray) -> ModelParams:
        vals = {n: p0 * math.exp(xi) for n, p0, xi in zip(self.setup.names, self.setup.start, x)}
        return ps.with_values(self.base, vals)

    def run(self, fn: Callable[[Any], Any], tasks: list, unit: str, to_dict: Callable[[Any], Any],
            from_dict: Callable[[Any], Any], *, progress: bool = False, desc: str | None = None,
            executor: cf.Executor | None = None, fast_points: bool = False) -> list:
        """``[fn(t) for t in tasks]`` through the on-disk cache (see the class docstring);
        ``unit``: what a task is (the interruption's message); ``fast_points``: the tasks carry
        this process's fast model (warm it before any of them goes to a worker)."""
        keys = [self.store.key_for(t.cache_payload()) for t in tasks]
        self.requested.setdefault(unit, {}).update(dict.fromkeys(keys))
        ex = executor if executor is not None else self.executor
        if (fast_points and not self._warm and not isinstance(ex, InProcessExecutor)
                and any(self.store.get_json(k) is None for k in keys)):
            self.model.predict_fast(self.base)  # the profiles the tasks carry to the workers
            self._warm = True
        out, n_hit, _ = run_cells(fn, tasks, cache=self.store, to_dict=to_dict, from_dict=from_dict,
                                  executor=ex, progress=progress, desc=desc, unit=unit)
        self.cache_hits += n_hit
        self.cache_tasks += len(tasks)
        return out

    def values(self, xs: list[np.ndarray]) -> list[np.ndarray]:
        keys = [np.asarray(x, float).tobytes() for x in xs]
        todo = [i for i, k in enumerate(keys) if k not in self.cache and k not in keys[:i]]
        if todo:
            plist = [self.params(xs[i]) for i in todo]
            if self.model.mode == "fast":
                tasks = [_PointTask(self.model, p) for p in plist]
                preds = self.run(_predict_point, tasks, _POINT_UNIT, _prediction_to_dict,
                                 functools.partial(_prediction_from_dict, n_items=self.model.n_items),
                                 executor=InProcessExecutor() if len(tasks) == 1 else None,
                                 fast_points=True)
            else:
                items: list[ItemTask] = []
                owners: list[int] = []
                for j, p in enumerate(plist):
                    ts = self.model.item_tasks(p)
                    items += ts
                    owners += [j] * len(ts)
                out = self.run(run_item, items, _ITEM_UNIT, _item_to_dict, _item_from_dict,
                               progress=self.progress, desc="full-solver items")
                preds = [TargetModel.assemble([o for o, w in zip(out, owners) if w == j])
                         for j in range(len(plist))]
            for i, pr in zip(todo, preds):
                self.cache[keys[i]] = pr.values
            self.n_eval += len(todo)
        return [self.cache[k] for k in keys]

    def interrupted(self) -> SweepInterrupted:
        """The interruption to raise: how many of the tasks requested so far the cache keeps."""
        counts = []
        n_kept = n_all = 0
        for unit, keys in self.requested.items():
            kept = sum(self.store.path(k, ".json").is_file() for k in keys) if self.store.enabled else 0
            counts.append(f"{kept} of the {len(keys)} {unit}")
            n_kept += kept
            n_all += len(keys)
        units = " and ".join(self.requested) or _POINT_UNIT
        return SweepInterrupted(
            n_kept, n_all, self.store.root if self.store.enabled else None, units,
            counts=(" and ".join(counts) or f"0 of the 0 {_POINT_UNIT}") + " requested so far",
            resume="the fit requests the same points again (the optimiser is deterministic) and "
                   "computes only those not kept")

    def residuals_of(self, vals: np.ndarray) -> np.ndarray:
        return residual_vector(self.model.target, vals, self.model.max_depth_m)

    def fun(self, x: np.ndarray) -> np.ndarray:
        return self.residuals_of(self.values([x])[0])

    def jac(self, x: np.ndarray) -> np.ndarray:
        f0 = self.fun(x)
        xs, hs = [], []
        for j in range(x.size):
            h = self.step
            if x[j] + h > self.ub[j]:
                h = -h
            xj = np.array(x, float)
            xj[j] += h
            xs.append(xj)
            hs.append(h)
        vals = self.values(xs)
        J = np.empty((f0.size, x.size))
        for j, (v, h) in enumerate(zip(vals, hs)):
            J[:, j] = (self.residuals_of(v) - f0) / h
        return J


def _estimates(setup: FitSetup, x: np.ndarray, J: np.ndarray, r: np.ndarray, n_values: int,
               lb: np.ndarray, ub: np.ndarray) -> tuple[list[ParameterEstimate], np.ndarray,
                                                         list[str]]:
    n = x.size
    warnings: list[str] = []
    values = np.array(setup.start) * np.exp(x)
    col = np.linalg.norm(J, axis=0)
    scale = max(float(col.max()) if col.size else 0.0, 1e-300)
    unconstrained = col <= 1e-6 * scale
    # directions J cannot see (its null space, incl. more parameters than data): parameters
    # with a large share in one are determined only in combination
    unidentifiable = np.zeros(n, bool)
    groups: list[list[int]] = []
    if n > 1 and scale > 1e-300:
        Jc = J[:, ~unconstrained]
        if Jc.shape[1] > 1:
            _, s, vt = np.linalg.svd(Jc, full_matrices=True)
            s_full = np.zeros(Jc.shape[1])
            s_full[:s.size] = s
            cols = np.flatnonzero(~unconstrained)
            for k, sk in enumerate(s_full):
                if sk <= 1e-6 * s_full[0]:
                    members = cols[np.abs(vt[k]) >= 0.3]
                    if members.size >= 2:
                        unidentifiable[members] = True
                        groups.append(sorted(members.tolist()))
    JtJ = J.T @ J
    cov_unit = np.linalg.pinv(JtJ, rcond=1e-12)
    dof = n_values - n
    if dof >= 1:
        s2 = float(np.sum(r ** 2) / dof)
    else:
        s2 = math.nan
        warnings.append(f"{n_values} target value(s) for {n} parameter(s): no residual degrees "
                        "of freedom, so no intervals (give more cells or observations)")
    sig = np.sqrt(np.maximum(np.diag(cov_unit), 0.0) * s2)
    d = np.sqrt(np.maximum(np.diag(cov_unit), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov_unit / np.outer(d, d)
    corr[unconstrained, :] = np.nan
    corr[:, unconstrained] = np.nan
    np.fill_diagonal(corr, 1.0)
    for g in groups:
        warnings.append("the target cannot tell " + " and ".join(setup.names[i] for i in g)
                        + " apart (the Jacobian is rank deficient): only a combination is "
                        "determined; fix all but one of them or add data that separates them")
    ests: list[ParameterEstimate] = []
    for j, name in enumerate(setup.names):
        status = "ok"
        lo_ci = hi_ci = None
        sj: float | None = None
        if unconstrained[j]:
            status = "unconstrained"
            warnings.append(f"{name} is not constrained by the target: the target does not "
                            "depend on it (its value is unchanged from the start or arbitrary "
                            "within the bounds); remove it from --fit")
        elif unidentifiable[j]:
            status = "unidentifiable"
        elif np.isfinite(sig[j]):
            sj = float(sig[j])
            lo_ci = float(values[j] * math.exp(-Z95 * sj))
            hi_ci = float(values[j] * math.exp(Z95 * sj))
            if Z95 * sj > math.log(10.0):
                status = "poorly constrained"
                warnings.append(f"{name} is poorly constrained: its 95 % interval spans more than "
                                "a factor 10 either way")
        span = ub[j] - lb[j]
        if status not in ("unconstrained", "unidentifiable"):
            if x[j] - lb[j] <= 1e-3 * span:
                status = "at lower bound" if status == "ok" else status + ", at lower bound"
                warnings.append(f"{name} ended at its lower bound {setup.low[j]:g}: the interval "
                                "assumes an interior optimum (widen --bounds?)")
            elif ub[j] - x[j] <= 1e-3 * span:
                status = "at upper bound" if status == "ok" else status + ", at upper bound"
                warnings.append(f"{name} ended at its upper bound {setup.high[j]:g}: the interval "
                                "assumes an interior optimum (widen --bounds?)")
        ests.append(ParameterEstimate(name, float(setup.start[j]), float(values[j]),
                                      float(setup.low[j]), float(setup.high[j]), lo_ci, hi_ci,
                                      sj, status))
    for i in range(n):
        for j in range(i + 1, n):
            c = corr[i, j]
            if np.isfinite(c) and abs(c) >= CORRELATION_WARNING and not (
                    unidentifiable[i] and unidentifiable[j]):
                warnings.append(f"the target cannot tell {setup.names[i]} and {setup.names[j]} "
                                f"apart (correlation {c:+.3f}): only a combination of the two is "
                                "determined; fix one of them or add data that separates them")
    return ests, corr, warnings


def calibrate(target: Target, fit: Sequence[str],
              bounds: dict[str, tuple[float, float]] | None = None, *,
              params: ModelParams | None = None, mode: str = "fast", confirm: bool = True,
              tol_m: float = 1e-3, max_nfev: int = 60, executor: Any = None,
              workers: int | None = None, dask_address: Any = None,
              progress: bool = False, use_cache: bool = True,
              cache_dir: str | os.PathLike | None = None) -> CalibrationResult:
    """Fit ``fit`` (dotted names) to ``target`` starting from ``params`` (default: the
    defaults); see the module docstring. ``executor``: an existing Executor (not shut down),
    else one from :func:`solver.sweeps.parallel.make_executor` (``workers``, ``dask_address``).
    ``use_cache``, ``cache_dir``: the on-disk result cache of the model evaluations (default
    ``$TUNNELGYM_CACHE_DIR`` or ``~/.cache/tunnelgym``). Interrupted (KeyboardInterrupt), raises
    :class:`solver.sweeps.driver.SweepInterrupted` saying how many evaluations the cache keeps."""
    base = params if params is not None else ModelParams()
    setup = prepare_fit(base, fit, bounds)
    model = TargetModel(target, mode, tol_m=tol_m)
    _, tv, _ = _items(target)
    n_values = int(np.sum(~np.isnan(tv)))
    store = ResultCache(cache_dir, CACHE_NAMESPACE, enabled=use_cache)

    def run(ex: cf.Executor) -> CalibrationResult:
        obj = _Objective(model, base, setup, ex, progress, store)
        try:
            return fit_with(obj, ex)
        except KeyboardInterrupt:  # (a SweepInterrupted of one batch, too): the whole run's count
            raise obj.interrupted() from None

    def fit_with(obj: _Objective, ex: cf.Executor) -> CalibrationResult:
        t0 = time.perf_counter()
        x0 = np.zeros(len(setup.names))
        before_vals = obj.values([x0])[0]
        res = least_squares(obj.fun, x0, jac=obj.jac, bounds=(obj.lb, obj.ub), method="trf",
                            x_scale=1.0, max_nfev=max_nfev)
        x = np.clip(res.x, obj.lb, obj.ub)
        after_vals = obj.values([x])[0]
        J = obj.jac(x)
        r = obj.fun(x)
        wall_fit = time.perf_counter() - t0
        fitted = obj.params(x)
        ests, corr, warns = _estimates(setup, x, J, r, n_values, obj.lb, obj.ub)
        if not res.success:
            warns.insert(0, f"the optimizer did not converge: {res.message}")
        cap = model.max_depth_m
        confirmed = None
        wall_c = 0.0
        n_sims = 0
        if confirm and model.mode == "fast":
            t1 = time.perf_counter()
            full = TargetModel(target, "full", tol_m=tol_m, max_depth_m=model.max_depth_m)
            start = after_vals if isinstance(target, ThresholdTarget) else None
            results = obj.run(run_item, full.item_tasks(fitted, start), _CONFIRM_UNIT,
                              _item_to_dict, _item_from_dict, progress=progress,
                              desc="full-solver confirmation")
            pred = TargetModel.assemble(results)
            confirmed = fit_quality(target, pred.values, cap)
            n_sims = pred.n_simulations
            warns.extend(pred.notes)
            wall_c = time.perf_counter() - t1
        return CalibrationResult(
            target=target, mode=mode, estimates=ests, correlation=corr, warnings=warns,
            before=fit_quality(target, before_vals, cap), after=fit_quality(target, after_vals, cap),
            confirmed=confirmed, start_params=base, fitted_params=fitted,
            n_evaluations=obj.n_eval, n_iterations=int(getattr(res, "njev", 0) or 0),
            success=bool(res.success), message=str(res.message), wall_fit_s=wall_fit,
            wall_confirm_s=wall_c, n_confirm_simulations=n_sims, executor=executor_kind(ex),
            cap_m=cap, cache_hits=obj.cache_hits, cache_tasks=obj.cache_tasks,
            cache_root=str(store.root) if store.enabled else None)

    if executor is not None:
        return run(executor)
    w = workers
    if w is None and dask_address is None:
        w = default_workers()
    warm_mode = "full" if (mode == "full" or confirm) else "fast"  # kernels loaded per worker
    with make_executor(w, dask_address, initializer=warm_worker,
                       initargs=(base, warm_mode)) as ex:
        return run(ex)


# ----------------------------------------------------------------------------- output file
def write_fitted(result: CalibrationResult, path: Any, command: str | None = None,
                 only_fitted: bool = False) -> None:
    """Write the fitted parameter set atomically, with the fit summarised in comment lines:
    every parameter (default), or with ``only_fitted`` just the fitted ones (a partial file:
    loaded with :func:`solver.params.load_params`, every other parameter takes its default;
    ValueError if the fit did not start from the defaults)."""
    if only_fitted and result.start_params != ModelParams():
        raise ValueError("only the fitted values can be written when the fit starts from the "
                         "defaults (the start set's other values would be lost)")
    lines = [f"# tunnelgym calibrate: fitted to {result.target.source}",
             f"# target: {result.target.describe()}"]
    if command:
        lines.append(f"# command: {command}")
    for e in result.estimates:
        ci = "" if e.ci_low is None else f", 95 % {e.ci_low:.4g} .. {e.ci_high:.4g}"
        lines.append(f"# fitted {e.name} = {e.value:.6g} (start {e.start:.6g}{ci}; {e.status})")
    for name, q in (("start", result.before), (f"fitted ({result.mode})", result.after),
                    ("fitted (full solver)", result.confirmed)):
        if q is not None:
            lines.append(f"# {name}: rms log ratio {q.rms_log:.4f} (x{q.rms_ratio:.3f}), worst "
                         f"ratio {q.worst_ratio:.3f} ({q.worst_item})")
    if only_fitted:
        lines.append("# only the fitted values: every other parameter takes its default. SI units.")
        data: dict[str, Any] = {}
        for e in result.estimates:
            sec, fld = e.name.split(".", 1)
            data.setdefault(sec, {})[fld] = ps.get_value(result.fitted_params, e.name)
    else:
        lines.append("# every other value: the start parameter set. SI units.")
        data = params_to_dict(result.fitted_params)
    atomic_write_text(path, "\n".join(lines) + "\n" + yaml.safe_dump(data, sort_keys=False))
