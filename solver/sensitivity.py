"""Global sensitivity of thresholds or peak indices to the model parameters (SALib).

:func:`run_sensitivity` samples the varied parameters uniformly within their ranges
(Sobol': Saltelli's scheme through :func:`SALib.sample.sobol.sample`, ``N (D + 2)`` model runs
without second-order indices; Morris: ``N`` trajectories of ``D + 1`` runs on a ``levels``
grid), evaluates the model on every sample through a :func:`solver.sweeps.parallel.make_executor`
executor (local processes or Dask; the samples in chunks), and analyses each output with
:func:`SALib.analyze.sobol.analyze` (first-order ``S1`` and total ``ST`` indices with their
bootstrap 95 % confidence half-widths) or :func:`SALib.analyze.morris.analyze` (``mu*``, its
95 % half-width, ``sigma``).

A model is any picklable object with ``output_names`` and ``evaluate(X) -> Y`` (rows of X: one
value per variable, in the order given; Y: one column per output):

* :class:`ThresholdModel`: the comfort and/or safety threshold depth (m) of a full-wave cosine
  trough over a speed x wavelength grid, or peak indices at a given depth, from the fast
  evaluator (or the full solver) via :class:`solver.target_model.TargetModel`. An output is the
  geometric mean over the grid's cells (``per_cell=True``: one output per cell);
* :class:`Ishigami`: the Ishigami test function with its closed-form indices
  (:meth:`Ishigami.closed_form`), for checking this code path.

The outputs of each chunk of samples are kept in the per-cell on-disk result cache
(:mod:`solver.sweeps.result_cache`, namespace :data:`CACHE_NAMESPACE`) the moment the chunk
returns, through the sweeps' cell driver :func:`solver.sweeps.driver.run_cells`, when the model
has a ``cache_payload()`` (every input of its outputs besides the sample rows: both models here
have one; a model without one runs uncached). A chunk's key holds that payload, the chunk's
sample rows (exact values) and the solver's source fingerprint. The samples and the chunks
depend only on the method, the sample size, the levels and the seed, and a cached value is read
back exactly (JSON floats round-trip), so the same analysis run again (after Ctrl-C, a crash, or
with other outputs of the same model) evaluates only the chunks not kept and gives the same
indices bit for bit; an interrupted analysis raises
:class:`solver.sweeps.driver.SweepInterrupted` saying how many chunks the cache keeps.

SALib (and pandas behind it) is imported only when an analysis runs.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from . import param_space as ps
from .params import ModelParams, params_to_dict
from .settlement import CosineTrough
from .sweeps.driver import run_cells, validate_common
from .sweeps.parallel import blas_threads, chunk
from .sweeps.result_cache import ResultCache
from .sweeps.thresholds import FAST_INDICES
from .target_model import TargetModel
from .targets import (
    OBSERVABLE_INDICES,
    Observation,
    ObservationTarget,
    ThresholdCell,
    ThresholdTarget,
    check_target_mode,
)

__all__ = ["Variable", "Ishigami", "ThresholdModel", "SensitivityResult", "run_sensitivity",
           "METHODS", "DEFAULT_SAMPLES", "parse_variables", "sample_count", "CACHE_NAMESPACE"]

METHODS = ("sobol", "morris")
#: default base sample size: Sobol' N (a power of 2), Morris trajectories
DEFAULT_SAMPLES = {"sobol": 64, "morris": 10}
#: namespace of the chunks' outputs in the on-disk result cache
CACHE_NAMESPACE = "sensitivity-v1"
#: what one cached task is, in the message of an interrupted analysis
_CHUNK_UNIT = "sample chunks"


@dataclass(frozen=True)
class Variable:
    """A varied input: name and uniform range [low, high]."""

    name: str
    low: float
    high: float


def parse_variables(specs: Sequence[str], params: ModelParams | None = None) -> list[Variable]:
    """``["vehicle.secondary_kz_N_m=2e5:6e5", ...]`` -> checked :class:`Variable` list (names
    exist, no duplicates, each end a valid value of its parameter)."""
    params = params if params is not None else ModelParams()
    if not specs:
        raise ValueError("--vary is missing: give at least one NAME=LO:HI")
    out: list[Variable] = []
    for s in specs:
        name, lo, hi = ps.parse_bound(s, "--vary")
        ps.check_bounds(params, name, lo, hi, option="--vary", positive=False)
        if any(v.name == name for v in out):
            raise ValueError(f"--vary: parameter {name!r} is given twice")
        out.append(Variable(name, lo, hi))
    return out


def sample_count(method: str, n: int, d: int) -> int:
    """Model runs of an analysis: Sobol' N (D + 2), Morris N (D + 1)."""
    return n * (d + 2) if method == "sobol" else n * (d + 1)


# ----------------------------------------------------------------------------- models
class Ishigami:
    """f = sin x1 + a sin^2 x2 + b x3^4 sin x1, x_i uniform on [-pi, pi] (a = 7, b = 0.1)."""

    output_names = ["f"]

    def __init__(self, a: float = 7.0, b: float = 0.1):
        self.a = float(a)
        self.b = float(b)

    @staticmethod
    def variables() -> list[Variable]:
        return [Variable(f"x{i}", -math.pi, math.pi) for i in (1, 2, 3)]

    def cache_payload(self) -> dict[str, Any]:
        """Every input of :meth:`evaluate` besides the sample rows (result cache key)."""
        return {"kind": "ishigami", "a": self.a, "b": self.b}

    def evaluate(self, X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, float)
        f = (np.sin(X[:, 0]) + self.a * np.sin(X[:, 1]) ** 2
             + self.b * X[:, 2] ** 4 * np.sin(X[:, 0]))
        return f[:, None]

    def closed_form(self) -> dict[str, np.ndarray]:
        """Exact first-order and total indices {"S1": (3,), "ST": (3,)}."""
        a, b, pi = self.a, self.b, math.pi
        v1 = 0.5 * (1 + b * pi ** 4 / 5) ** 2
        v2 = a ** 2 / 8
        v13 = b ** 2 * pi ** 8 * (1 / 18 - 1 / 50)
        v = v1 + v2 + v13
        return {"S1": np.array([v1, v2, 0.0]) / v, "ST": np.array([v1 + v13, v2, v13]) / v}


class ThresholdModel:
    """Thresholds (or peak indices at ``depth_m``) over a speed x wavelength grid as functions
    of the varied parameters (see the module docstring).

    ``outputs``: ``"comfort"``, ``"safety"`` (threshold depths, m) and/or index names (peaks of
    a ``depth_m`` deep trough, no irregularity). ``mode``: ``"fast"`` or ``"full"``.
    """

    def __init__(self, speeds_kmh: Sequence[float], wavelengths_m: Sequence[float],
                 names: Sequence[str], outputs: Sequence[str] = ("comfort", "safety"),
                 depth_m: float | None = None, params: ModelParams | None = None,
                 mode: str = "fast", per_cell: bool = False,
                 comfort_index: str = "car_body_acc_front"):
        speeds, waves = validate_common(speeds_kmh, wavelengths_m, "full")
        self.names = [ps.check_parameter_name(n, "--vary parameter") for n in names]
        self.base = params if params is not None else ModelParams()
        outs = list(outputs)
        if not outs:
            raise ValueError("--outputs is empty: give comfort, safety and/or index names")
        if len(set(outs)) != len(outs):
            raise ValueError(f"--outputs {outs} has duplicates")
        allowed = ("comfort", "safety") + (FAST_INDICES if mode == "fast" else OBSERVABLE_INDICES)
        bad = [o for o in outs if o not in allowed]
        if bad:
            hint = " (use --mode full for the other indices)" if mode == "fast" and any(
                b in OBSERVABLE_INDICES for b in bad) else ""
            raise ValueError(f"--outputs: unknown output(s) {bad}: must be comfort, safety or "
                             f"one of {list(allowed[2:])}{hint}")
        groups = [o for o in outs if o in ("comfort", "safety")]
        idx = [o for o in outs if o not in ("comfort", "safety")]
        if idx and depth_m is None:
            raise ValueError(f"--outputs {idx}: peak indices need the trough depth --depth M")
        if depth_m is not None:
            if not idx:
                raise ValueError("--depth applies to index outputs only (comfort and safety are "
                                 "threshold depths)")
            if not (isinstance(depth_m, (int, float)) and 0 < depth_m <= 10):
                raise ValueError(f"--depth={depth_m!r} is out of range: must be > 0 and <= 10 m")
        self.outputs = outs
        self.per_cell = bool(per_cell)
        self.mode = mode
        self.cells = [(v, w) for v in speeds for w in waves]
        self.threshold_model = None
        self.index_model = None
        if groups:
            cells = tuple(ThresholdCell(g, v, w, None, f"{v:g}", f"{w:g}")
                          for g in groups for v, w in self.cells)
            tt = ThresholdTarget(cells, max_depth_m=1.0, comfort_index=comfort_index,
                                 source="sensitivity grid")
            check_target_mode(tt, mode)
            self.threshold_model = TargetModel(tt, mode, max_depth_m=1.0)
        if idx:
            obs = tuple(Observation(f"{ind} {v:g} km/h {w:g} m", v, CosineTrough(w, depth_m),
                                    f"cosine {w:g} m x {depth_m * 1e3:g} mm", "none", "none",
                                    (None,), ind, 1.0) for ind in idx for v, w in self.cells)
            self.index_model = TargetModel(ObservationTarget(obs, "sensitivity grid"), mode)
        self._groups, self._idx = groups, idx
        self.depth_m = depth_m

    def cache_payload(self) -> dict[str, Any]:
        """Every input of :meth:`evaluate` besides the sample rows (result cache key): the varied
        names, the outputs and their grid, depth and aggregation, the base parameter set, and
        the target models behind them (:meth:`solver.target_model.TargetModel.cache_payload`:
        mode, limits' comfort index, depth range, tolerance)."""
        return {"kind": "threshold-model", "names": list(self.names), "outputs": list(self.outputs),
                "per_cell": self.per_cell, "mode": self.mode, "cells": [list(c) for c in self.cells],
                "depth_m": self.depth_m, "params": params_to_dict(self.base),
                "threshold_model": None if self.threshold_model is None
                else self.threshold_model.cache_payload(),
                "index_model": None if self.index_model is None else self.index_model.cache_payload()}

    @property
    def output_names(self) -> list[str]:
        if not self.per_cell:
            return list(self.outputs)
        return [f"{o}@{v:g}km/h,{w:g}m" for o in self.outputs for v, w in self.cells]

    def describe_output(self, name: str) -> str:
        base = name.split("@")[0]
        what = (f"{base} threshold depth (m)" if base in ("comfort", "safety") else
                f"peak {base} over a {self.depth_m:g} m trough")
        if "@" in name:
            return f"{what} at {name.split('@')[1]}"
        return f"{what}, geometric mean over {len(self.cells)} cell(s)"

    def _predict(self, params: ModelParams) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        nc = len(self.cells)
        if self.threshold_model is not None:
            vals = self.threshold_model.predict(params).values
            for k, g in enumerate(self._groups):
                v = vals[k * nc:(k + 1) * nc]
                out[g] = np.where(np.isfinite(v), v, self.threshold_model.max_depth_m)
        if self.index_model is not None:
            vals = self.index_model.predict(params).values
            for k, ind in enumerate(self._idx):
                out[ind] = vals[k * nc:(k + 1) * nc]
        return out

    def evaluate(self, X: np.ndarray) -> np.ndarray:
        rows = []
        for x in np.atleast_2d(np.asarray(X, float)):
            p = ps.with_values(self.base, dict(zip(self.names, x)))
            pred = self._predict(p)
            if self.per_cell:
                rows.append(np.concatenate([pred[o] for o in self.outputs]))
            else:
                rows.append([float(np.exp(np.mean(np.log(np.maximum(pred[o], 1e-300)))))
                             for o in self.outputs])
        return np.array(rows, float)


# ----------------------------------------------------------------------------- running
@dataclass(frozen=True)
class _Chunk:
    """Consecutive sample rows ``X`` of one analysis (one cell of
    :func:`solver.sweeps.driver.run_cells`)."""

    model: Any
    X: np.ndarray

    def cache_payload(self) -> dict[str, Any]:
        """The model's payload (its type name where it has none: then the cache is disabled)
        and the sample rows (exact values)."""
        m = self.model
        desc = m.cache_payload() if hasattr(m, "cache_payload") else {"type": type(m).__qualname__}
        return {"kind": "sensitivity-chunk", "model": desc, "X": np.asarray(self.X, float)}

    def cost(self) -> float:
        return float(len(self.X))


def _evaluate_chunk(task: _Chunk) -> np.ndarray:
    with blas_threads(1):
        return task.model.evaluate(task.X)


def _chunk_to_dict(Y: np.ndarray) -> dict[str, Any]:
    """A chunk's outputs as cached JSON (floats exact; NaN and infinities as the cache spells
    them)."""
    Y = np.asarray(Y, float)
    return {"shape": list(Y.shape), "Y": [float(v) for v in Y.ravel()]}


def _chunk_from_dict(d: dict[str, Any]) -> np.ndarray:
    shape = tuple(int(n) for n in d["shape"])
    Y = np.array([float(v) for v in d["Y"]], float)
    if len(shape) != 2 or Y.size != shape[0] * shape[1]:
        raise ValueError(f"cached chunk has {Y.size} value(s) for the shape {shape}")
    return Y.reshape(shape)


@dataclass
class SensitivityResult:
    """Indices per output: Sobol' ``S1``, ``S1_conf``, ``ST``, ``ST_conf``; Morris ``mu_star``,
    ``mu_star_conf``, ``sigma``, ``mu`` (arrays over the variables; conf = 95 % half-width)."""

    method: str
    variables: list[Variable]
    outputs: list[str]
    indices: dict[str, dict[str, np.ndarray]]
    output_stats: dict[str, dict[str, float]]
    n_samples: int
    n_evaluations: int
    wall_time_s: float
    executor: str
    descriptions: dict[str, str] = field(default_factory=dict)
    samples: np.ndarray | None = None
    values: np.ndarray | None = None
    #: sample chunks taken from the on-disk result cache, of ``n_chunks``; ``cache_root``: its
    #: directory (None: disabled, or a model without ``cache_payload()``)
    cache_hits: int = 0
    n_chunks: int = 0
    cache_root: str | None = None

    @property
    def names(self) -> list[str]:
        return [v.name for v in self.variables]

    def to_dict(self) -> dict[str, Any]:
        def clean(a: np.ndarray):
            return [None if not np.isfinite(x) else float(x) for x in np.asarray(a, float)]

        return {"method": self.method,
                "variables": [{"name": v.name, "low": v.low, "high": v.high}
                              for v in self.variables],
                "outputs": {o: {"description": self.descriptions.get(o, o),
                                "stats": self.output_stats[o],
                                "indices": {k: clean(v) for k, v in self.indices[o].items()}}
                            for o in self.outputs},
                "n_samples": self.n_samples, "n_evaluations": self.n_evaluations,
                "wall_time_s": self.wall_time_s, "executor": self.executor,
                "result_cache": {"hits": self.cache_hits, "tasks": self.n_chunks,
                                 "directory": self.cache_root}}

    def format_text(self) -> str:
        lines = []
        for o in self.outputs:
            st = self.output_stats[o]
            lines.append(f"Output {o}: {self.descriptions.get(o, o)}; over the samples mean "
                         f"{st['mean']:.4g}, min {st['min']:.4g}, max {st['max']:.4g}")
            ind = self.indices[o]
            if self.method == "sobol":
                head = ["parameter", "S1", "+/- 95 %", "ST", "+/- 95 %"]
                keys = ("S1", "S1_conf", "ST", "ST_conf")
            else:
                head = ["parameter", "mu*", "+/- 95 %", "sigma", "mu*/max"]
                mx = float(np.nanmax(ind["mu_star"])) if np.any(np.isfinite(ind["mu_star"])) else 1
                ind = dict(ind, rel=ind["mu_star"] / (mx if mx > 0 else 1.0))
                keys = ("mu_star", "mu_star_conf", "sigma", "rel")
            rows = [head]
            for j, n in enumerate(self.names):
                rows.append([n] + [f"{float(ind[k][j]):.4g}" for k in keys])
            w = [max(len(r[c]) for r in rows) for c in range(len(head))]
            lines.append("  ".join(h.ljust(w[c]) if c == 0 else h.rjust(w[c])
                                   for c, h in enumerate(head)))
            lines.append("  ".join("-" * x for x in w))
            for r in rows[1:]:
                lines.append("  ".join(x.ljust(w[c]) if c == 0 else x.rjust(w[c])
                                       for c, x in enumerate(r)))
            lines.append("")
        what = (f"Sobol' (Saltelli sampling, N = {self.n_samples})" if self.method == "sobol"
                else f"Morris ({self.n_samples} trajectories)")
        lines.append(f"{what}: {self.n_evaluations} model evaluations in {self.wall_time_s:.1f} s "
                     f"({self.executor}); +/- = 95 % bootstrap half-width.")
        if self.cache_root is None:
            lines.append("Result cache: not used (every sample evaluated)")
        else:
            lines.append(f"Result cache: {self.cache_hits} of {self.n_chunks} sample chunk(s) read "
                         f"back from {self.cache_root}, the others evaluated and stored")
        return "\n".join(lines)


def run_sensitivity(model: Any, variables: Sequence[Variable], method: str = "sobol",
                    n_samples: int | None = None, *, seed: int = 0, levels: int = 4,
                    executor: Any = None, workers: int | None = None, dask_address: Any = None,
                    progress: bool = False, n_chunks: int | None = None,
                    initializer: Any = None, initargs: tuple = (),
                    keep_samples: bool = False, use_cache: bool = True,
                    cache_dir: str | os.PathLike | None = None) -> SensitivityResult:
    """Sample, evaluate ``model`` on every sample through an executor, analyse (SALib).

    The samples run in ``n_chunks`` chunks (default: ``min(samples, 32)``) on ``executor`` (used,
    not shut down), else on one from :func:`solver.sweeps.parallel.make_executor` (``workers``,
    default one process per core and at most one per chunk to run, or ``dask_address``), made
    only when a chunk is not in the cache, with ``initializer(*initargs)`` in every worker.
    ``use_cache``, ``cache_dir``: the on-disk result cache of the chunks (default
    ``$TUNNELGYM_CACHE_DIR`` or ``~/.cache/tunnelgym``; only for a model with
    ``cache_payload()``). Interrupted (KeyboardInterrupt), raises
    :class:`solver.sweeps.driver.SweepInterrupted` saying how many chunks the cache keeps.
    """
    if method not in METHODS:
        raise ValueError(f"method={method!r} is out of range: must be one of {METHODS}")
    variables = list(variables)
    if not variables:
        raise ValueError("no variables to vary: give at least one")
    n = DEFAULT_SAMPLES[method] if n_samples is None else n_samples
    if isinstance(n, bool) or int(n) != n or n < 2:
        raise ValueError(f"samples={n!r} is out of range: must be an integer >= 2")
    n = int(n)
    if method == "sobol" and n & (n - 1):
        lo = 1 << (n.bit_length() - 1)
        raise ValueError(f"samples={n} is out of range: Sobol' sampling needs a power of 2 "
                         f"(e.g. {lo} or {2 * lo})")
    if method == "morris" and (int(levels) != levels or levels < 2 or levels % 2):
        raise ValueError(f"levels={levels!r} is out of range: Morris needs an even number >= 2")
    if n_chunks is not None and (isinstance(n_chunks, bool) or int(n_chunks) != n_chunks
                                 or n_chunks < 1):
        raise ValueError(f"n_chunks={n_chunks!r} is out of range: must be an integer >= 1")
    problem = {"num_vars": len(variables), "names": [v.name for v in variables],
               "bounds": [[v.low, v.high] for v in variables]}
    t0 = time.perf_counter()
    if method == "sobol":
        from SALib.sample import sobol as sampler

        X = sampler.sample(problem, n, calc_second_order=False, scramble=True, seed=seed)
    else:
        from SALib.sample import morris as sampler

        X = sampler.sample(problem, n, num_levels=int(levels), seed=seed)

    parts = chunk(list(range(len(X))), int(n_chunks) if n_chunks else min(len(X), 32))
    tasks = [_Chunk(model, X[p[0]:p[-1] + 1]) for p in parts]
    cache = ResultCache(cache_dir, CACHE_NAMESPACE,
                        enabled=use_cache and hasattr(model, "cache_payload"))
    out, n_hit, kind = run_cells(
        _evaluate_chunk, tasks, cache=cache, to_dict=_chunk_to_dict, from_dict=_chunk_from_dict,
        executor=executor, workers=workers, dask_address=dask_address, progress=progress,
        desc="sensitivity samples", initializer=initializer, initargs=tuple(initargs),
        unit=_CHUNK_UNIT)
    Y = np.concatenate(out, axis=0)
    names = list(model.output_names)
    if Y.shape != (len(X), len(names)):
        raise ValueError(f"model returned shape {Y.shape}: expected {(len(X), len(names))}")
    bad = ~np.isfinite(Y)
    if bad.any():
        cols = [names[j] for j in np.flatnonzero(bad.any(axis=0))]
        raise ValueError(f"{int(bad.sum())} model value(s) of {cols} are not finite (the model "
                         "diverged or a limit was not reached): narrow the --vary ranges")
    indices: dict[str, dict[str, np.ndarray]] = {}
    stats: dict[str, dict[str, float]] = {}
    for j, o in enumerate(names):
        y = Y[:, j]
        stats[o] = {"mean": float(y.mean()), "std": float(y.std()), "min": float(y.min()),
                    "max": float(y.max())}
        if method == "sobol":
            from SALib.analyze import sobol as analyzer

            if np.ptp(y) == 0.0:
                z = np.zeros(len(variables))
                indices[o] = {"S1": z, "S1_conf": z, "ST": z, "ST_conf": z}
                continue
            # a Generator, not the int: SALib's Sobol' analysis seeds its bootstrap only for a
            # true seed (`if seed:`), so seed 0 drew other resamples on every run; for any other
            # seed default_rng(seed) is the generator SALib makes itself (the same resamples)
            r = analyzer.analyze(problem, y, calc_second_order=False, num_resamples=200,
                                 conf_level=0.95, seed=np.random.default_rng(seed))
            indices[o] = {k: np.asarray(r[k], float) for k in ("S1", "S1_conf", "ST", "ST_conf")}
        else:
            from SALib.analyze import morris as analyzer

            r = analyzer.analyze(problem, X, y, num_resamples=200, conf_level=0.95,
                                 num_levels=int(levels), seed=seed)
            indices[o] = {k: np.asarray(r[k], float) for k in ("mu_star", "mu_star_conf",
                                                                 "sigma", "mu")}
    desc = {o: model.describe_output(o) for o in names} if hasattr(model, "describe_output") \
        else {}
    return SensitivityResult(method, variables, names, indices, stats, n, len(X),
                             time.perf_counter() - t0, kind, desc,
                             X if keep_samples else None, Y if keep_samples else None,
                             cache_hits=n_hit, n_chunks=len(tasks),
                             cache_root=str(cache.root) if cache.enabled else None)
