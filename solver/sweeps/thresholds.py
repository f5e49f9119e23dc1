"""Settlement-depth thresholds of ride comfort and running safety, by root-finding on the solver.

For a speed v and a trough wavelength s, the threshold of a limit is the smallest cosine-trough
depth A (m) at which a peak index reaches its limit (docs/model.md, 'Indices and limits': car-body vertical
acceleration 1.3 m/s^2 for comfort; wheel unloading 0.6 and derailment coefficient 0.8 for
safety). None where no depth up to ``max_depth_m`` reaches it (a dash in the published tables,
docs/model.md, 'What the published study reports').

Method ("first exceeded"), per (speed, wavelength, seed) cell:

1. Scan the depths ``max_depth * 2**-k`` (k = n_scan-1 .. 0, ascending) until the limit is
   exceeded; the first exceeded depth and the depth evaluated just below it (any depth already
   simulated for this cell counts) bracket the threshold. If even the smallest evaluated depth
   is exceeded, the depth is quartered down to ``tol_m``; exceeded there too -> threshold 0.0
   (status ``"at_min_depth"``: irregularity alone reaches the limit).
2. ``scipy.optimize.brentq`` on g(A) = index(A)/limit - 1 inside the bracket, ``xtol=tol_m``
   (default 1 mm): the returned depth is within ``tol_m`` of the crossing.

Every simulation gives all indices: one cell's evaluations are cached per depth and shared by
its limits. A run that raises :class:`~solver.exceptions.SolverDivergenceError` counts as
exceeding every limit there (no index is available; the response is unbounded); a run with
contact loss (:func:`solver.indices.contact_lost`: a low-passed wheel load below
:data:`solver.indices.CONTACT_LOSS_LOAD_N`, the same definition for ``mode="fast"``) counts as
exceeding the safety limits: its unloading is 1 and its Q/P undefined (NaN), which counts as
exceeded, and it is not a divergence. Both are recorded
(``CellResult.diverged_depths``, ``contact_lost_depths``) and the threshold's ``cause`` says
what made the bracket's upper end exceed: ``"index"``, ``"contact_loss"`` or ``"divergence"``.

With random irregularity, each cell is repeated over ``n_seeds`` irregularity samples whose
seeds derive reproducibly from ``base_seed`` (``numpy.random.SeedSequence(base_seed).spawn``);
tables report the mean over the seeds that reach the limit, the sample standard deviation, min,
max and the count. The irregularity sample of one seed is the same at every depth of a cell
(the run geometry depends on the wavelength only).

"safety" is, per seed, the smaller of the unloading and derailment-coefficient depths;
"comfort" the car-body acceleration depth (``car_body_acc_front`` by default).

Results are cached on disk per cell (:mod:`solver.sweeps.result_cache`), keyed by a sha256 of
every input (full parameter dict, speed, wavelength, seed, irregularity, limits, max depth,
tolerance, scan, mode, solver source fingerprint). Cells run in parallel on
:mod:`solver.sweeps.parallel` executors (local processes or Dask) through the generic cell
driver :func:`solver.sweeps.driver.run_cells`.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import os
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from scipy.optimize import brentq

from .. import indices as ix
from ..exceptions import SolverDivergenceError
from ..fast import fast_indices
from ..params import ModelParams, params_to_dict
from ..simulate import cosine_trough, simulate
from ..validation import check_int_range, check_range
from .driver import run_cells, validate_common
from .parallel import blas_threads
from .result_cache import ResultCache, atomic_write_json, atomic_write_text, load_json

__all__ = [
    "Limit", "COMFORT_INDICES", "default_limits", "derive_seeds", "scan_depths",
    "canonical_irregularity", "Evaluation", "DepthEvaluator", "exceedance", "LimitThreshold",
    "find_threshold", "CellTask", "CellResult", "threshold_cell", "ThresholdTable",
    "compute_thresholds", "GROUPS", "CACHE_NAMESPACE", "DEFAULT_MAX_DEPTH_M", "DEFAULT_TOL_M",
    "DEFAULT_N_SCAN",
]

CACHE_NAMESPACE = "thresholds-v1"
DEFAULT_MAX_DEPTH_M = 1.0
DEFAULT_TOL_M = 1e-3
DEFAULT_N_SCAN = 6
#: indices that may serve as the comfort criterion
COMFORT_INDICES = ("car_body_acc_front", "car_body_acc_centre", "car_body_acc_rear")
GROUPS = ("comfort", "safety")
#: g(A) given to the root finder where the limit counts as exceeded without the index saying so
#: (divergence; contact loss below the safety limit): a step of order one, so that Brent's
#: interpolation across the jump lands near the middle of the bracket (bisection-like)
_FORCED_EXCEEDANCE = 1.0
_IRREGULARITY = {"none": "none", None: "none", "german-low": "german-low", "low": "german-low",
                 "german-high": "german-high", "high": "german-high"}


# ----------------------------------------------------------------------------- limits
@dataclass(frozen=True)
class Limit:
    """A limit on one peak index: exceeded where ``indices[index] >= value``."""

    name: str
    index: str
    value: float
    group: str  # "comfort" or "safety"

    def __post_init__(self) -> None:
        check_range(f"Limit({self.name}).value", self.value, 0.0, None, low_inclusive=False)
        if self.group not in GROUPS:
            raise ValueError(f"Limit.group={self.group!r} is out of range: must be one of {GROUPS}")


#: ``mode="fast"``: every depth is judged by the fast evaluator (:mod:`solver.fast`) on the same
#: excitation as the full solver, instead of a time-domain simulation.
FAST_MODE = "fast"
FAST_INDICES = ix.FAST_INDEX_NAMES


def default_limits(comfort_index: str = "car_body_acc_front",
                   comfort_m_s2: float = ix.CAR_BODY_ACC_LIMIT_M_S2,
                   unloading: float = ix.WHEEL_UNLOADING_LIMIT,
                   derailment: float = ix.DERAILMENT_COEFFICIENT_LIMIT) -> tuple[Limit, ...]:
    """The published limits (docs/model.md, 'Indices and limits'): comfort, wheel unloading, derailment coefficient."""
    if comfort_index not in COMFORT_INDICES:
        raise ValueError(f"comfort_index={comfort_index!r} is out of range: must be one of "
                         f"{COMFORT_INDICES}")
    return (Limit("comfort", comfort_index, float(comfort_m_s2), "comfort"),
            Limit("wheel_unloading", "wheel_unloading", float(unloading), "safety"),
            Limit("derailment_coefficient", "derailment_coefficient", float(derailment), "safety"))


def canonical_irregularity(irregularity: str | None) -> str:
    try:
        return _IRREGULARITY[irregularity]
    except (KeyError, TypeError):
        raise ValueError(f"irregularity={irregularity!r} is out of range: must be one of "
                         "'none', 'german-low', 'german-high'") from None


def derive_seeds(base_seed: int, n_seeds: int) -> list[int]:
    """``n_seeds`` irregularity seeds from ``base_seed`` via ``numpy.random.SeedSequence``.

    Reproducible: the same (base_seed, n) gives the same list, and the first k seeds do not
    depend on n.
    """
    check_int_range("base_seed", base_seed, 0)
    check_int_range("n_seeds", n_seeds, 1, 10_000)
    children = np.random.SeedSequence(int(base_seed)).spawn(int(n_seeds))
    return [int(c.generate_state(1, dtype=np.uint32)[0]) for c in children]


def scan_depths(max_depth_m: float, n_scan: int = DEFAULT_N_SCAN) -> tuple[float, ...]:
    """Ascending scan ``max_depth * 2**-k``, k = n_scan-1 .. 0 (ends at ``max_depth_m``)."""
    check_range("max_depth_m", max_depth_m, 0.0, None, low_inclusive=False)
    check_int_range("n_scan", n_scan, 1, 40)
    return tuple(float(max_depth_m) * 2.0 ** -k for k in range(n_scan - 1, -1, -1))


# ----------------------------------------------------------------------------- one cell
@dataclass
class Evaluation:
    """The peak indices of one simulation at ``depth_m`` (empty when it diverged)."""

    depth_m: float
    indices: dict[str, float]
    contact_lost: bool = False
    diverged: bool = False
    message: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"depth_m": self.depth_m, "indices": dict(self.indices),
                "contact_lost": self.contact_lost, "diverged": self.diverged,
                "message": self.message}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Evaluation":
        return cls(depth_m=float(d["depth_m"]), indices={k: float(v) for k, v in d["indices"].items()},
                   contact_lost=bool(d["contact_lost"]), diverged=bool(d["diverged"]),
                   message=d.get("message"))


class DepthEvaluator:
    """Simulates one (speed, wavelength, irregularity seed) cell at given depths, cached per depth."""

    def __init__(self, speed_kmh: float, wavelength_m: float, irregularity: str = "none",
                 seed: int | None = None, params: ModelParams | None = None, mode: str = "full"):
        self.speed_kmh = float(speed_kmh)
        self.wavelength_m = float(wavelength_m)
        self.irregularity = canonical_irregularity(irregularity)
        self.seed = seed
        self.params = params if params is not None else ModelParams()
        self.mode = mode
        self.cache: dict[float, Evaluation] = {}
        self.n_simulations = 0

    def __call__(self, depth_m: float) -> Evaluation:
        d = float(depth_m)
        ev = self.cache.get(d)
        if ev is None:
            ev = self._simulate(d)
            self.cache[d] = ev
        return ev

    def _simulate(self, depth_m: float) -> Evaluation:
        self.n_simulations += 1
        if self.mode == FAST_MODE:
            res = fast_indices(self.speed_kmh, cosine_trough(self.wavelength_m, depth_m),
                               self.irregularity,
                               self.seed if self.irregularity != "none" else None, self.params)
            sec = res.section(0)   # as the full solver reports them (Q/P NaN if contact lost)
            vals = {k: float(sec[k]) for k in FAST_INDICES}
            return Evaluation(depth_m, vals, bool(sec[ix.CONTACT_LOST_NAME]), False, None)
        try:
            res = simulate(self.speed_kmh, settlement=cosine_trough(self.wavelength_m, depth_m),
                           irregularity=self.irregularity,
                           seed=self.seed if self.irregularity != "none" else None,
                           params=self.params, mode=self.mode)
        except SolverDivergenceError as exc:
            return Evaluation(depth_m, {}, contact_lost=False, diverged=True, message=str(exc))
        vals = {k: float(v) for k, v in res.indices.items()}
        bad = [k for k, v in vals.items() if not math.isfinite(v)
               and not (res.contact_lost and k in ix.UNDEFINED_WHEN_CONTACT_LOST)]
        if bad:
            return Evaluation(depth_m, vals, bool(res.contact_lost), True,
                              f"non-finite indices {bad}")
        return Evaluation(depth_m, vals, bool(res.contact_lost), False, None)

    def evaluations(self) -> list[Evaluation]:
        return [self.cache[d] for d in sorted(self.cache)]


def exceedance(ev: Evaluation, limit: Limit) -> float:
    """g = index/limit - 1 (>= 0: limit reached); forced positive by divergence (any limit), by
    an undefined index (Q/P where contact is lost) and by contact loss (safety limits)."""
    if ev.diverged:
        return _FORCED_EXCEEDANCE
    v = ev.indices.get(limit.index)
    if v is None or not math.isfinite(v):
        return _FORCED_EXCEEDANCE
    g = v / limit.value - 1.0
    if ev.contact_lost and limit.group == "safety" and g < 0.0:
        return _FORCED_EXCEEDANCE
    return g


def _cause(ev: Evaluation, limit: Limit) -> str:
    if ev.diverged:
        return "divergence"
    v = ev.indices.get(limit.index, math.nan)
    if ev.contact_lost and limit.group == "safety" and not v >= limit.value:
        return "contact_loss"
    return "index"


@dataclass
class LimitThreshold:
    """Threshold depth of one limit in one cell.

    ``status``: ``"found"`` (root-found, within ``tol_m``), ``"not_reached"`` (no depth up to the
    maximum reaches the limit; ``depth_m`` None) or ``"at_min_depth"`` (already exceeded at
    ``tol_m``; ``depth_m`` 0.0). ``lower_m`` / ``upper_m``: the closest simulated depths below
    (limit not reached) and above (reached) the crossing. ``value_at_upper``: the index there.
    """

    limit: str
    depth_m: float | None
    status: str
    cause: str | None = None
    lower_m: float | None = None
    upper_m: float | None = None
    value_at_upper: float | None = None
    n_iterations: int = 0

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "LimitThreshold":
        return cls(**d)


def find_threshold(evaluator: DepthEvaluator, limit: Limit, scan: Sequence[float],
                   tol_m: float = DEFAULT_TOL_M) -> LimitThreshold:
    """First-exceeded threshold of ``limit`` (see the module docstring) using ``evaluator``."""
    def g(d: float) -> float:
        return exceedance(evaluator(d), limit)

    first = None
    for d in sorted(scan):
        if g(d) >= 0.0:
            first = d
            break
    if first is None:
        return LimitThreshold(limit.name, None, "not_reached")
    # tightest bracket from every depth already simulated in this cell (up to `first`)
    lo, hi = None, None
    for d in sorted(x for x in evaluator.cache if x <= first):
        if g(d) >= 0.0:
            hi = d
            break
        lo = d
    min_depth = float(tol_m)
    while lo is None:
        d = max(hi / 4.0, min_depth)
        if g(d) >= 0.0:
            hi = d
            if d <= min_depth:
                ev = evaluator(hi)
                return LimitThreshold(limit.name, 0.0, "at_min_depth", _cause(ev, limit), None,
                                      hi, ev.indices.get(limit.index))
        else:
            lo = d
    root, info = brentq(g, lo, hi, xtol=float(tol_m), full_output=True, disp=False)
    inside = sorted(x for x in evaluator.cache if lo <= x <= hi)
    upper = next(x for x in inside if g(x) >= 0.0)
    lower = max(x for x in inside if x < upper and g(x) < 0.0)
    ev = evaluator(upper)
    return LimitThreshold(limit.name, float(root), "found", _cause(ev, limit), float(lower),
                          float(upper), ev.indices.get(limit.index), int(info.function_calls))


@dataclass(frozen=True)
class CellTask:
    """Inputs of one (speed, wavelength, seed) cell (picklable; one parallel task)."""

    speed_kmh: float
    wavelength_m: float
    seed: int | None
    irregularity: str
    params: ModelParams
    mode: str
    limits: tuple[Limit, ...]
    tol_m: float
    scan_depths_m: tuple[float, ...]

    def cache_payload(self) -> dict[str, Any]:
        return {"kind": "threshold-cell", "params": params_to_dict(self.params),
                "speed_kmh": self.speed_kmh, "wavelength_m": self.wavelength_m,
                "seed": self.seed, "irregularity": self.irregularity, "mode": self.mode,
                "limits": [dataclasses.asdict(lim) for lim in self.limits],
                "tol_m": self.tol_m, "scan_depths_m": list(self.scan_depths_m),
                "max_depth_m": max(self.scan_depths_m)}

    def cost(self) -> float:
        """Relative run time (distance / speed) for scheduling the longest cells first."""
        return (self.wavelength_m + 60.0) / self.speed_kmh


@dataclass
class CellResult:
    speed_kmh: float
    wavelength_m: float
    seed: int | None
    thresholds: dict[str, LimitThreshold]
    evaluations: list[Evaluation]
    wall_time_s: float = 0.0

    @property
    def n_simulations(self) -> int:
        return len(self.evaluations)

    @property
    def diverged_depths(self) -> list[float]:
        return [e.depth_m for e in self.evaluations if e.diverged]

    @property
    def contact_lost_depths(self) -> list[float]:
        return [e.depth_m for e in self.evaluations if e.contact_lost]

    def depth(self, limit: str) -> float | None:
        return self.thresholds[limit].depth_m

    def to_dict(self) -> dict[str, Any]:
        return {"speed_kmh": self.speed_kmh, "wavelength_m": self.wavelength_m, "seed": self.seed,
                "thresholds": {k: v.to_dict() for k, v in self.thresholds.items()},
                "evaluations": [e.to_dict() for e in self.evaluations],
                "wall_time_s": self.wall_time_s}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "CellResult":
        return cls(speed_kmh=float(d["speed_kmh"]), wavelength_m=float(d["wavelength_m"]),
                   seed=d["seed"],
                   thresholds={k: LimitThreshold.from_dict(v) for k, v in d["thresholds"].items()},
                   evaluations=[Evaluation.from_dict(e) for e in d["evaluations"]],
                   wall_time_s=float(d.get("wall_time_s", 0.0)))


def threshold_cell(task: CellTask) -> CellResult:
    """Thresholds of every limit in one cell (the parallel task; runs many simulations)."""
    t0 = time.perf_counter()
    ev = DepthEvaluator(task.speed_kmh, task.wavelength_m, task.irregularity, task.seed,
                        task.params, task.mode)
    with blas_threads(1):  # faster, and bit-identical results whatever the executor
        out = {lim.name: find_threshold(ev, lim, task.scan_depths_m, task.tol_m)
               for lim in task.limits}
    return CellResult(task.speed_kmh, task.wavelength_m, task.seed, out, ev.evaluations(),
                      time.perf_counter() - t0)


# ----------------------------------------------------------------------------- the table
def _fmt_label(v: float) -> str:
    return f"{v:g}"


@dataclass
class ThresholdTable:
    """Threshold depths over speeds x wavelengths (x seeds), with every cell's record."""

    speeds_kmh: list[float]
    wavelengths_m: list[float]
    seeds: list[int | None]
    limits: tuple[Limit, ...]
    max_depth_m: float
    tol_m: float
    irregularity: str
    mode: str
    cells: list[CellResult]
    base_seed: int | None = None
    key: str | None = None
    n_cached: int = 0
    wall_time_s: float = 0.0
    executor: str | None = None
    _grid: dict = field(default_factory=dict, repr=False, compare=False)

    # ---- lookup
    def cell(self, speed_kmh: float, wavelength_m: float, seed: int | None = None) -> CellResult:
        if not self._grid:
            self._grid = {(c.speed_kmh, c.wavelength_m, c.seed): c for c in self.cells}
        if seed is None and len(self.seeds) == 1:
            seed = self.seeds[0]
        return self._grid[(float(speed_kmh), float(wavelength_m), seed)]

    @property
    def from_cache(self) -> bool:
        return bool(self.cells) and self.n_cached == len(self.cells)

    @property
    def n_simulations(self) -> int:
        return sum(c.n_simulations for c in self.cells)

    def limit(self, name: str) -> Limit:
        for lim in self.limits:
            if lim.name == name:
                return lim
        raise KeyError(name)

    @property
    def groups(self) -> tuple[str, ...]:
        """The groups ("comfort", "safety") that have at least one limit."""
        return tuple(g for g in GROUPS if any(lim.group == g for lim in self.limits))

    def _members(self, name: str) -> list[str]:
        """Limit names behind ``name``: a group's limits, else the limit itself."""
        group = [lim.name for lim in self.limits if lim.group == name]
        if group:
            return group
        if name in [lim.name for lim in self.limits]:
            return [name]
        raise KeyError(f"unknown limit or group {name!r}; have "
                       f"{[lim.name for lim in self.limits]} and {GROUPS}")

    def depths(self, name: str) -> np.ndarray:
        """(speeds, wavelengths, seeds) array of one limit's (or group's) depths, NaN = none.

        ``name``: a limit name (``"comfort"``, ``"wheel_unloading"``, ``"derailment_coefficient"``)
        or a group (``"comfort"``, ``"safety"``: per seed the smallest depth of its limits).
        """
        members = self._members(name)
        out = np.full((len(self.speeds_kmh), len(self.wavelengths_m), len(self.seeds)), np.nan)
        for i, v in enumerate(self.speeds_kmh):
            for j, s in enumerate(self.wavelengths_m):
                for k, seed in enumerate(self.seeds):
                    c = self.cell(v, s, seed)
                    vals = [c.depth(m) for m in members if c.depth(m) is not None]
                    if vals:
                        out[i, j, k] = min(vals)
        return out

    def causes(self, name: str) -> np.ndarray:
        """(speeds, wavelengths, seeds) array of the cause strings ('' where none reached)."""
        d = self.depths(name)
        members = self._members(name)
        out = np.full(d.shape, "", dtype=object)
        for i, v in enumerate(self.speeds_kmh):
            for j, s in enumerate(self.wavelengths_m):
                for k, seed in enumerate(self.seeds):
                    if np.isnan(d[i, j, k]):
                        continue
                    c = self.cell(v, s, seed)
                    for m in members:
                        t = c.thresholds[m]
                        if t.depth_m is not None and t.depth_m == d[i, j, k]:
                            out[i, j, k] = t.cause or ""
                            break
        return out

    def stats(self, name: str) -> dict[str, np.ndarray]:
        """Over seeds: mean, std (sample, 0 for one seed), min, max of the seeds reaching the
        limit, and n_reached; NaN where no seed reaches it."""
        d = self.depths(name)
        n = np.sum(~np.isnan(d), axis=2)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN slices -> NaN
            mean = np.nanmean(d, axis=2)
            std = np.where(n >= 2, np.nanstd(d, axis=2, ddof=1), np.where(n == 1, 0.0, np.nan))
            lo = np.nanmin(d, axis=2)
            hi = np.nanmax(d, axis=2)
        return {"mean": mean, "std": std, "min": lo, "max": hi, "n_reached": n}

    # ---- outputs
    def summary(self, speed_labels: Sequence[str] | None = None,
                wavelength_labels: Sequence[str] | None = None,
                groups: Sequence[str] | None = None, digits: int = 6) -> dict[str, Any]:
        """``{"comfort": {"<speed>": {"<wavelength>": depth_m or None}}, "safety": {...}}``.

        Depths are means over seeds (rounded to ``digits`` decimals), None where no depth up to
        the maximum reaches the limit. Labels default to ``f"{value:g}"``.
        """
        sl = list(speed_labels) if speed_labels is not None else [_fmt_label(v) for v in self.speeds_kmh]
        wl = list(wavelength_labels) if wavelength_labels is not None else [
            _fmt_label(s) for s in self.wavelengths_m]
        if len(sl) != len(self.speeds_kmh) or len(wl) != len(self.wavelengths_m):
            raise ValueError("speed/wavelength labels do not match the table's axes")
        out: dict[str, Any] = {}
        for g in (self.groups if groups is None else groups):
            mean = self.stats(g)["mean"]
            out[g] = {sl[i]: {wl[j]: (None if np.isnan(mean[i, j]) else round(float(mean[i, j]), digits))
                              for j in range(len(wl))} for i in range(len(sl))}
        return out

    def csv_rows(self, speed_labels: Sequence[str] | None = None,
                 wavelength_labels: Sequence[str] | None = None) -> list[dict[str, Any]]:
        """One row per (speed, wavelength, limit or group): mean/std/min/max over seeds."""
        sl = list(speed_labels) if speed_labels is not None else [_fmt_label(v) for v in self.speeds_kmh]
        wl = list(wavelength_labels) if wavelength_labels is not None else [
            _fmt_label(s) for s in self.wavelengths_m]
        rows = []
        names = [lim.name for lim in self.limits]
        entries = [(lim.name, lim) for lim in self.limits]
        for g in self.groups:
            if g not in names:
                entries.append((g, None))
        for name, lim in entries:
            st = self.stats(name)
            d = self.depths(name)
            cz = self.causes(name)
            for i, _v in enumerate(self.speeds_kmh):
                for j, _s in enumerate(self.wavelengths_m):
                    def num(x: float):
                        return "" if not np.isfinite(x) else f"{float(x):.6g}"
                    per_seed = ";".join("" if np.isnan(x) else f"{x:.6g}" for x in d[i, j])
                    causes = sorted({c for c in cz[i, j] if c})
                    rows.append({
                        "speed_kmh": sl[i], "wavelength_m": wl[j],
                        "limit": name,
                        "index": lim.index if lim else "+".join(
                            x.index for x in self.limits if x.group == name),
                        "limit_value": f"{lim.value:g}" if lim else "",
                        "group": lim.group if lim else name,
                        "n_seeds": len(self.seeds), "n_reached": int(st["n_reached"][i, j]),
                        "mean_m": num(st["mean"][i, j]), "std_m": num(st["std"][i, j]),
                        "min_m": num(st["min"][i, j]), "max_m": num(st["max"][i, j]),
                        "cause": ";".join(causes),
                        "seeds": ";".join("" if x is None else str(x) for x in self.seeds),
                        "depth_per_seed_m": per_seed,
                        "max_depth_m": f"{self.max_depth_m:g}", "tol_m": f"{self.tol_m:g}",
                        "irregularity": self.irregularity, "mode": self.mode,
                    })
        return rows

    def to_csv(self, speed_labels: Sequence[str] | None = None,
               wavelength_labels: Sequence[str] | None = None) -> str:
        rows = self.csv_rows(speed_labels, wavelength_labels)
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(rows[0]) if rows else ["speed_kmh"],
                           lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
        return buf.getvalue()

    def write_csv(self, path: str | os.PathLike, speed_labels: Sequence[str] | None = None,
                  wavelength_labels: Sequence[str] | None = None) -> None:
        atomic_write_text(path, self.to_csv(speed_labels, wavelength_labels))

    def format_text(self, speed_labels: Sequence[str] | None = None,
                    wavelength_labels: Sequence[str] | None = None,
                    groups: Sequence[str] | None = None) -> str:
        """Readable tables (rows: wavelength, columns: speed), depth in m; '-' = not reached;
        '*' = the limit counted as exceeded through solver divergence; mean +/- std over seeds."""
        sl = list(speed_labels) if speed_labels is not None else [_fmt_label(v) for v in self.speeds_kmh]
        wl = list(wavelength_labels) if wavelength_labels is not None else [
            _fmt_label(s) for s in self.wavelengths_m]
        multi = len(self.seeds) > 1
        lines: list[str] = []
        any_div = False
        for g in (self.groups if groups is None else groups):
            st = self.stats(g)
            cz = self.causes(g)
            members = [lim for lim in self.limits if lim.group == g]
            desc = ", ".join(f"{lim.index} >= {lim.value:g}" for lim in members)
            title = {"comfort": "Comfort", "safety": "Safety"}.get(g, g)
            lines.append(f"{title} threshold depth (m): {desc}")
            header = ["wavelength (m)"] + [f"{s} km/h" for s in sl]
            body = []
            for j, w in enumerate(wl):
                row = [w]
                for i in range(len(sl)):
                    m = st["mean"][i, j]
                    if np.isnan(m):
                        cell = "-"
                    else:
                        cell = f"{m:.3f}"
                        if multi:
                            cell += f" +/- {st['std'][i, j]:.3f}"
                            if st["n_reached"][i, j] < len(self.seeds):
                                cell += f" ({st['n_reached'][i, j]}/{len(self.seeds)})"
                        if "divergence" in set(cz[i, j, :]):
                            cell += "*"
                            any_div = True
                    row.append(cell)
                body.append(row)
            widths = [max(len(r[c]) for r in [header] + body) for c in range(len(header))]
            lines.append("  ".join(h.rjust(widths[c]) for c, h in enumerate(header)))
            lines.append("  ".join("-" * wd for wd in widths))
            for r in body:
                lines.append("  ".join(x.rjust(widths[c]) for c, x in enumerate(r)))
            lines.append("")
        seeds = ("no irregularity" if self.irregularity == "none" else
                 f"irregularity {self.irregularity}, {len(self.seeds)} seed(s) from base seed "
                 f"{self.base_seed} (mean +/- sample std over the seeds reaching the limit)")
        lines.append(f"'-': not reached up to {self.max_depth_m:g} m. Tolerance {self.tol_m:g} m; "
                     f"mode {self.mode}; {seeds}.")
        if any_div:
            lines.append("'*': the limit counted as exceeded because the solver diverged there "
                         "(SolverDivergenceError).")
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        return {"speeds_kmh": list(self.speeds_kmh), "wavelengths_m": list(self.wavelengths_m),
                "seeds": list(self.seeds), "base_seed": self.base_seed,
                "limits": [dataclasses.asdict(lim) for lim in self.limits],
                "max_depth_m": self.max_depth_m, "tol_m": self.tol_m,
                "irregularity": self.irregularity, "mode": self.mode, "key": self.key,
                "cells": [c.to_dict() for c in self.cells]}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "ThresholdTable":
        return cls(speeds_kmh=[float(v) for v in d["speeds_kmh"]],
                   wavelengths_m=[float(v) for v in d["wavelengths_m"]], seeds=list(d["seeds"]),
                   limits=tuple(Limit(**lim) for lim in d["limits"]),
                   max_depth_m=float(d["max_depth_m"]), tol_m=float(d["tol_m"]),
                   irregularity=d["irregularity"], mode=d["mode"],
                   cells=[CellResult.from_dict(c) for c in d["cells"]],
                   base_seed=d.get("base_seed"), key=d.get("key"))

    def save(self, path: str | os.PathLike) -> None:
        atomic_write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | os.PathLike) -> "ThresholdTable":
        return cls.from_dict(load_json(path))

    def same_thresholds(self, other: "ThresholdTable") -> bool:
        """True if every cell's threshold depths and statuses are identical (ignores timings)."""
        if (self.speeds_kmh, self.wavelengths_m, self.seeds) != (
                other.speeds_kmh, other.wavelengths_m, other.seeds):
            return False
        for c in self.cells:
            o = other.cell(c.speed_kmh, c.wavelength_m, c.seed)
            for name, t in c.thresholds.items():
                u = o.thresholds[name]
                if (t.depth_m, t.status, t.cause) != (u.depth_m, u.status, u.cause):
                    return False
        return True


# ----------------------------------------------------------------------------- the sweep
def compute_thresholds(
    speeds_kmh: Sequence[float],
    wavelengths_m: Sequence[float],
    *,
    max_depth_m: float = DEFAULT_MAX_DEPTH_M,
    tol_m: float = DEFAULT_TOL_M,
    limits: Sequence[Limit] | None = None,
    comfort_index: str = "car_body_acc_front",
    irregularity: str = "none",
    n_seeds: int = 1,
    base_seed: int = 0,
    params: ModelParams | None = None,
    mode: str = "full",
    n_scan: int = DEFAULT_N_SCAN,
    executor: Any = None,
    workers: int | None = None,
    dask_address: Any = None,
    use_cache: bool = True,
    cache_dir: str | os.PathLike | None = None,
    progress: bool = False,
) -> ThresholdTable:
    """Threshold depths of every limit for every speed x wavelength (x seed) cell.

    Parameters
    ----------
    speeds_kmh, wavelengths_m : the grid (km/h, m); duplicates rejected.
    max_depth_m : deepest trough studied (default 1.0 m); a limit not reached up to it -> None.
    tol_m : root-finding tolerance on the depth (default 1e-3 m).
    limits : default :func:`default_limits` (``comfort_index`` picks the comfort acceleration).
    irregularity : ``"none"`` (default: settlement only, one deterministic run per depth),
        ``"german-low"`` or ``"german-high"``; then ``n_seeds`` samples from ``base_seed``.
    n_scan : number of scan depths (``max_depth * 2**-k``).
    executor : an existing Executor to use (not shut down); else one from
        :func:`solver.sweeps.parallel.make_executor` with ``workers`` (default: one process per core,
        at most one per cell; 1 = in-process) or ``dask_address``.
    use_cache, cache_dir : per-cell on-disk cache (default ``$TUNNELGYM_CACHE_DIR`` or
        ``~/.cache/tunnelgym``).
    """
    t0 = time.perf_counter()
    speeds, waves = validate_common(speeds_kmh, wavelengths_m, mode, extra_modes=(FAST_MODE,))
    if mode == FAST_MODE and comfort_index not in FAST_INDICES:
        raise ValueError(f"comfort_index={comfort_index!r} is out of range: mode 'fast' has "
                         f"{[k for k in FAST_INDICES if k.startswith('car_body')]}")
    max_depth_m = check_range("max_depth_m", max_depth_m, 0.0, 10.0, low_inclusive=False)
    tol_m = check_range("tol_m", tol_m, 1e-7, max_depth_m, low_inclusive=True)
    irregularity = canonical_irregularity(irregularity)
    n_seeds = check_int_range("n_seeds", n_seeds, 1, 10_000)
    base_seed = check_int_range("base_seed", base_seed, 0)
    params = params if params is not None else ModelParams()
    lims = tuple(limits) if limits is not None else default_limits(comfort_index)
    if not lims:
        raise ValueError("limits is empty")
    if len({lim.name for lim in lims}) != len(lims):
        raise ValueError(f"limit names must be unique, got {[lim.name for lim in lims]}")
    scan = scan_depths(max_depth_m, n_scan)
    seeds: list[int | None] = [None] if irregularity == "none" else derive_seeds(base_seed, n_seeds)

    tasks = [CellTask(v, s, seed, irregularity, params, mode, lims, tol_m, scan)
             for v in speeds for s in waves for seed in seeds]
    cache = ResultCache(cache_dir, CACHE_NAMESPACE, enabled=use_cache)
    table_payload = {"kind": "threshold-table", "params": params_to_dict(params),
                     "speeds_kmh": speeds, "wavelengths_m": waves,
                     "limits": [dataclasses.asdict(lim) for lim in lims],
                     "max_depth_m": max_depth_m, "tol_m": tol_m, "scan_depths_m": list(scan),
                     "irregularity": irregularity, "seeds": seeds,
                     "base_seed": base_seed if irregularity != "none" else None, "mode": mode}
    cells, n_hit, kind = run_cells(
        threshold_cell, tasks, cache=cache, executor=executor, workers=workers,
        dask_address=dask_address, progress=progress, desc="threshold cells", params=params,
        mode=mode, to_dict=CellResult.to_dict, from_dict=CellResult.from_dict)
    return ThresholdTable(speeds_kmh=speeds, wavelengths_m=waves, seeds=seeds, limits=lims,
                          max_depth_m=max_depth_m, tol_m=tol_m, irregularity=irregularity,
                          mode=mode, cells=cells,
                          base_seed=base_seed if irregularity != "none" else None,
                          key=cache.key_for(table_payload), n_cached=n_hit,
                          wall_time_s=time.perf_counter() - t0, executor=kind)
