"""The model's value of every item of a calibration target, for one parameter set.

:class:`TargetModel` predicts what a :mod:`solver.targets` target holds: a threshold depth
(m) per threshold-table cell, or a peak index per observation (the mean over its seeds).

``mode="fast"`` (:mod:`solver.fast`, the linearised model):

* threshold cells without irregularity: the fast model is linear in the trough depth (the
  rail-on-fasteners deformation is a linear static solve, the response a linear filter), so a
  peak of car-body acceleration or of wheel unloading is proportional to the depth and the
  "first exceeded" threshold is exactly ``limit / index(1 m)``: one evaluation per cell, no
  root-finding tolerance (a smooth function of the parameters, which the least-squares
  Jacobian needs). Q/P is not proportional; its threshold is bracketed on a scan below the
  unloading threshold and found by Brent's method (``xtol`` 1e-6 m). The unit-depth rail
  profiles are computed once per track / geometry parameter set (the slow part: ~0.7 s per
  wavelength) and zero-padded to one length, so one call of
  :meth:`~solver.fast.FastEvaluator.evaluate_rows` evaluates every cell (one frequency
  response per speed and parameter set);
* threshold cells with irregularity: per seed, the excitation of
  :func:`solver.fast.fast_indices` split into ``depth x unit profile + irregularity``, the
  threshold found as in :func:`solver.sweeps.thresholds.find_threshold` (scan, then Brent, ``xtol``
  1e-6 m) on :meth:`~solver.fast.FastEvaluator.evaluate`; mean over the seeds reaching it;
* observations: the excitation :func:`solver.simulate.simulate` builds for that run (same run
  geometry, rail deformation, irregularity sample; a cosine trough as depth x the unit
  trough's rail profile, one rail solve per trough shape), evaluated by the fast evaluator.

``mode="full"`` (the time-domain solver, :func:`solver.simulate.simulate`):

* observations: one simulation per observation and seed;
* threshold cells without irregularity: a secant iteration on ``index(A)/limit - 1``
  (:class:`solver.sweeps.thresholds.DepthEvaluator`), started at the fast model's threshold for the
  same parameters with a ratio step ``A1 = A0 limit / index(A0)`` (exact for a proportional
  index), then secant steps through the last two simulated depths until a step is below
  ``tol_m / 4``: 2-3 simulations per cell, since the full model is nearly linear in the depth
  without irregularity. Where the secant does not
  settle (divergence, contact loss, more than 8 steps) it falls back to
  :func:`solver.sweeps.thresholds.find_threshold` (bracketing scan + Brent, ``tol_m``);
* threshold cells with irregularity: :func:`solver.sweeps.thresholds.threshold_cell` per seed.

A threshold not reached up to ``max_depth_m`` is NaN ("not reached"); the fast closed form
has no such cap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np
from scipy.optimize import brentq

from .exceptions import SolverDivergenceError
from .excitation import build_excitation, run_geometry
from .fast import FastEvaluator, FastResult, evaluator_for
from .irregularity import IrregularityProfile
from .params import ModelParams, params_to_dict
from .settlement import CosineTrough, NoSettlement
from .simulate import cosine_trough, simulate
from .sweeps.parallel import blas_threads
from .sweeps.result_cache import hash_payload, tagged_inputs
from .sweeps.thresholds import (
    CellTask,
    DepthEvaluator,
    Limit,
    default_limits,
    derive_seeds,
    exceedance,
    find_threshold,
    scan_depths,
    threshold_cell,
)
from .targets import ObservationTarget, ThresholdTarget, check_target_mode

__all__ = ["TargetModel", "Prediction", "ItemTask", "run_item", "FAST_XTOL_M", "DEFAULT_TOL_M"]

FAST_XTOL_M = 1e-6
DEFAULT_TOL_M = 1e-3
#: homogeneous (degree one in the depth) fast indices: their threshold is limit / index(1 m)
_PROPORTIONAL = ("car_body_acc_front", "car_body_acc_centre", "wheel_unloading")
_SECANT_MAX_SIMS = 8


@dataclass
class Prediction:
    """Model values, one per target item (NaN: not reached / not available)."""

    values: np.ndarray
    contact_loss: np.ndarray
    n_simulations: int = 0
    notes: list[str] = field(default_factory=list)


def _deformation_key(params: ModelParams) -> tuple:
    """What the unit-depth rail profiles depend on: track, simulation settings, wheel span."""
    v = params.vehicle
    return (params.track, params.simulation, v.half_wheelbase_m, v.half_bogie_distance_m,
            v.car_length_m, v.n_cars)


class TargetModel:
    """Predicts a target's items for parameter sets (see the module docstring).

    Picklable (a task of :func:`solver.sweeps.parallel.run_tasks`): the unit-depth profiles computed
    for the base parameters travel with it; other per-process caches are rebuilt.
    """

    def __init__(self, target: ThresholdTarget | ObservationTarget, mode: str = "fast",
                 tol_m: float = DEFAULT_TOL_M, max_depth_m: float | None = None):
        check_target_mode(target, mode)
        self.target = target
        self.mode = mode
        self.tol_m = float(tol_m)
        if isinstance(target, ThresholdTarget):
            bound = target.null_bound_m or 0.0
            self.max_depth_m = float(max_depth_m) if max_depth_m is not None else max(
                1.0, 2.0 * bound)
        else:
            self.max_depth_m = float(max_depth_m) if max_depth_m is not None else 1.0
        self._profiles: dict = {}
        self._irr: dict = {}

    # ---- pickling: keep the (few) cached profile sets, drop nothing else
    def __getstate__(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["_profiles"] = dict(list(self._profiles.items())[-2:])
        d["_irr"] = dict(self._irr)  # bounded (256 entries): observation and seed profiles
        return d

    def cache_payload(self) -> dict[str, Any]:
        """Every input of this model's predictions besides the parameters, for the keys of the
        on-disk result cache (:mod:`solver.sweeps.result_cache`): the mode, ``tol_m``,
        ``max_depth_m`` and a sha256 of the whole target (every cell or observation with its
        settlement, irregularity, seeds, index and value; comfort index, seeds of a table)
        but its ``source`` label, so the same target read from another file shares the results.
        The digest is computed once per model (a sampled irregularity can be long)."""
        digest = self.__dict__.get("_target_digest")
        if digest is None:
            inputs = tagged_inputs(self.target)
            inputs.pop("source", None)
            digest = hash_payload(inputs)
            self._target_digest = digest
        return {"kind": "target-model", "target_kind": self.target.kind, "n_items": self.n_items,
                "target_sha256": digest, "mode": self.mode, "tol_m": self.tol_m,
                "max_depth_m": self.max_depth_m}

    @property
    def n_items(self) -> int:
        t = self.target
        return len(t.cells) if isinstance(t, ThresholdTarget) else len(t.observations)

    def limits(self) -> tuple[Limit, ...]:
        return default_limits(self.target.comfort_index)

    # ------------------------------------------------------------------ public
    def predict(self, params: ModelParams, start: np.ndarray | None = None) -> Prediction:
        """Values of every item for ``params`` (in this process)."""
        if self.mode == "fast":
            return self.predict_fast(params)
        if start is None and isinstance(self.target, ThresholdTarget):
            start = self.predict_fast(params).values
        out = [run_item(ItemTask(self, params, i, None if start is None else float(start[i])))
               for i in range(self.n_items)]
        return self.assemble(out)

    def item_tasks(self, params: ModelParams, start: np.ndarray | None = None) -> list["ItemTask"]:
        """One task per item (full mode: spread the items of one parameter set over workers)."""
        if start is None and isinstance(self.target, ThresholdTarget):
            start = self.predict_fast(params).values
        return [ItemTask(self, params, i, None if start is None else float(start[i]))
                for i in range(self.n_items)]

    @staticmethod
    def assemble(results: Sequence[tuple]) -> Prediction:
        vals = np.array([r[0] for r in results], float)
        lost = np.array([r[1] for r in results], bool)
        notes = [n for r in results for n in r[3]]
        return Prediction(vals, lost, int(sum(r[2] for r in results)), notes)

    # ------------------------------------------------------------------ fast
    def predict_fast(self, params: ModelParams) -> Prediction:
        with blas_threads(1):
            if isinstance(self.target, ThresholdTarget):
                if self.target.irregularity == "none":
                    return self._fast_thresholds(params)
                return self._fast_thresholds_irregular(params)
            return self._fast_observations(params)

    def _unit_profiles(self, params: ModelParams) -> tuple[float, dict[float, np.ndarray]]:
        """(dx, {wavelength: vertical rail profile of a 1 m deep trough}) on the run grid of
        :func:`solver.fast.fast_indices` (cached per :func:`_deformation_key`)."""
        key = _deformation_key(params)
        hit = self._profiles.get(key)
        waves = self.target.wavelengths_m
        if hit is not None and all(w in hit[1] for w in waves):
            return hit
        model = evaluator_for(params).model
        prof: dict[float, np.ndarray] = {}
        dx = params.simulation.profile_dx_m
        for w in waves:
            trough = cosine_trough(w, 1.0)
            x0, dist = run_geometry(model, trough, None, None, None)
            exc = build_excitation(model, trough, "none", None, x0, dist)
            prof[w] = np.asarray(exc.vertical_left_m, float)
            dx = exc.dx_m
        self._profiles[key] = (dx, prof)
        while len(self._profiles) > 4:
            self._profiles.pop(next(iter(self._profiles)))
        return dx, prof

    def _fast_thresholds(self, params: ModelParams) -> Prediction:
        t = self.target
        dx, prof = self._unit_profiles(params)
        fe = evaluator_for(params)
        pairs = sorted({(c.speed_kmh, c.wavelength_m) for c in t.cells})
        n_x = max(prof[w].size for _, w in pairs)
        rows = np.zeros((len(pairs), 4, n_x))
        for k, (_, w) in enumerate(pairs):
            u = prof[w]
            rows[k, 0, :u.size] = u
            rows[k, 1, :u.size] = u
        res = fe.evaluate_rows(np.array([v for v, _ in pairs]), dx, rows)
        lims = self.limits()
        comfort = lims[0]
        unit = {p: k for k, p in enumerate(pairs)}
        # unloading is proportional to the depth; Q/P grows with it (|Q0 - s tan(l) A dP| /
        # (P0 + A dP), no irregularity) but is not proportional: check it at the unloading
        # threshold of every pair in one call (same speeds and length: cached responses), and
        # bracket it below only where it is already reached there
        a_u = np.array([lims[1].value / u if u > 0 else np.inf for u in res.wheel_unloading])
        a_qp = np.full(len(pairs), np.inf)
        if any(c.group == "safety" for c in t.cells):
            scale = np.where(np.isfinite(a_u), np.minimum(a_u, self.max_depth_m), self.max_depth_m)
            chk = fe.evaluate_rows(np.array([v for v, _ in pairs]), dx,
                                   scale[:, None, None] * rows)
            for k in np.flatnonzero(chk.derailment_coefficient >= lims[2].value):
                a_qp[k] = self._fast_qp_threshold(fe, pairs[k][0], dx, rows[k], lims[2],
                                                  float(scale[k]))
        vals = np.full(len(t.cells), np.nan)
        lost = np.zeros(len(t.cells), bool)
        for i, c in enumerate(t.cells):
            k = unit[(c.speed_kmh, c.wavelength_m)]
            if c.group == "comfort":
                a1 = float(getattr(res, comfort.index)[k])
                vals[i] = comfort.value / a1 if a1 > 0 else np.inf
            else:
                vals[i] = min(a_u[k], a_qp[k])
        return Prediction(vals, lost, 0, [])

    def _fast_qp_threshold(self, fe: FastEvaluator, speed: float, dx: float, unit_row: np.ndarray,
                           limit: Limit, upper: float) -> float:
        """First depth <= ``upper`` at which the fast Q/P reaches its limit (inf if none)."""
        scan = upper * 2.0 ** -np.arange(6, -1, -1)
        r = fe.evaluate_rows(np.full(scan.size, speed), dx, scan[:, None, None] * unit_row[None])
        g = r.derailment_coefficient / limit.value - 1.0
        hit = np.flatnonzero(g >= 0.0)
        if hit.size == 0:
            return math.inf
        j = int(hit[0])
        if j == 0:
            return float(scan[0])

        def f(a: float) -> float:
            rr = fe.evaluate_rows(np.array([speed]), dx, a * unit_row[None])
            return float(rr.derailment_coefficient[0]) / limit.value - 1.0

        return float(brentq(f, scan[j - 1], scan[j], xtol=FAST_XTOL_M))

    def _cell_excitation(self, params: ModelParams, wavelength: float, seed: int):
        """(dx, unit settlement profile (4, n), irregularity (4, n)) of one cell and seed, as
        :func:`solver.fast.fast_indices` builds them."""
        key = (_deformation_key(params), wavelength, seed, self.target.irregularity)
        hit = self._irr.get(key)
        if hit is not None:
            return hit
        model = evaluator_for(params).model
        trough = cosine_trough(wavelength, 1.0)
        x0, dist = run_geometry(model, trough, None, None, None)
        ex = build_excitation(model, trough, "none", None, x0, dist)
        ir = build_excitation(model, NoSettlement(), self.target.irregularity, seed, x0, dist)
        u = np.array([ex.vertical_left_m, ex.vertical_right_m, ex.lateral_left_m,
                      ex.lateral_right_m])
        e = np.array([ir.vertical_left_m, ir.vertical_right_m, ir.lateral_left_m,
                      ir.lateral_right_m])
        out = (ex.dx_m, u, e)
        self._irr[key] = out
        while len(self._irr) > 256:
            self._irr.pop(next(iter(self._irr)))
        return out

    def _fast_thresholds_irregular(self, params: ModelParams) -> Prediction:
        t = self.target
        fe = evaluator_for(params)
        seeds = derive_seeds(t.base_seed, t.n_seeds)
        lims = self.limits()
        scan = np.array(scan_depths(self.max_depth_m))
        cache: dict = {}
        for v, w in sorted({(c.speed_kmh, c.wavelength_m) for c in t.cells}):
            for s in seeds:
                dx, u, e = self._cell_excitation(params, w, s)

                def ev(a: np.ndarray, u: np.ndarray = u, e: np.ndarray = e, v: float = v, dx: float = dx):
                    rows = a[:, None, None] * u[None] + e[None]
                    return fe.evaluate_rows(np.full(a.size, v), dx, rows)

                r = ev(scan)
                found = {}
                for lim in lims:
                    g = getattr(r, lim.index) / lim.value - 1.0
                    if lim.group == "safety":
                        g = np.where(r.contact_loss & (g < 0), 1.0, g)
                    found[lim.name] = self._first_crossing(ev, lim, scan, g, brentq)
                cache[(v, w, s)] = found
        vals = np.full(len(t.cells), np.nan)
        for i, c in enumerate(t.cells):
            names = [lim.name for lim in lims if lim.group == c.group]
            per_seed = [min(cache[(c.speed_kmh, c.wavelength_m, s)][n] for n in names)
                        for s in seeds]
            reached = [d for d in per_seed if np.isfinite(d)]
            vals[i] = float(np.mean(reached)) if reached else np.nan
        return Prediction(vals, np.zeros(len(t.cells), bool), 0, [])

    @staticmethod
    def _first_crossing(ev: Callable[[np.ndarray], FastResult], lim: Limit, scan: np.ndarray, g: np.ndarray,
                        brentq: Callable[..., float]) -> float:
        hit = np.flatnonzero(g >= 0.0)
        if hit.size == 0:
            return math.inf
        j = int(hit[0])

        def f(a: float) -> float:
            r = ev(np.array([a]))
            gg = float(getattr(r, lim.index)[0]) / lim.value - 1.0
            if lim.group == "safety" and bool(r.contact_loss[0]) and gg < 0:
                return 1.0
            return gg

        lo = 0.0 if j == 0 else float(scan[j - 1])
        if j == 0 and f(1e-6) >= 0.0:
            return 0.0
        return float(brentq(f, max(lo, 1e-6), float(scan[j]), xtol=FAST_XTOL_M))

    def _obs_excitations(self, params: ModelParams, i: int):
        """(dx, rows (n_seeds, 4, n)) of observation i: :func:`solver.simulate.simulate`'s
        excitation for each of its seeds."""
        key = (_deformation_key(params), i)
        hit = self._irr.get(key)
        if hit is not None:
            return hit
        o = self.target.observations[i]
        model = evaluator_for(params).model
        prof = o.irregularity if isinstance(o.irregularity, IrregularityProfile) else None
        x0, dist = run_geometry(model, o.settlement, prof, None, None)
        rows = []
        st = o.settlement
        if isinstance(st, CosineTrough) and not st.is_zero():
            # depth x the unit trough's rail profile (linear; one rail solve per trough shape)
            ukey = (_deformation_key(params), "unit", st.wavelength_m, st.centre_m)
            unit = self._irr.get(ukey)
            if unit is None:
                unit = build_excitation(model, CosineTrough(st.wavelength_m, 1.0, st.centre_m),
                                        "none", None, x0, dist).vertical_left_m
                self._irr[ukey] = unit
            for s in o.seeds:
                ir = build_excitation(model, NoSettlement(), o.irregularity, s, x0, dist)
                rows.append([st.depth_m * unit + ir.vertical_left_m,
                             st.depth_m * unit + ir.vertical_right_m, ir.lateral_left_m,
                             ir.lateral_right_m])
        else:
            for s in o.seeds:
                ex = build_excitation(model, o.settlement, o.irregularity, s, x0, dist)
                rows.append([ex.vertical_left_m, ex.vertical_right_m, ex.lateral_left_m,
                             ex.lateral_right_m])
        out = (params.simulation.profile_dx_m, np.array(rows))
        self._irr[key] = out
        while len(self._irr) > 256:
            self._irr.pop(next(iter(self._irr)))
        return out

    def _fast_observations(self, params: ModelParams) -> Prediction:
        fe = evaluator_for(params)
        obs = self.target.observations
        vals = np.full(len(obs), np.nan)
        lost = np.zeros(len(obs), bool)
        for i, o in enumerate(obs):
            dx, rows = self._obs_excitations(params, i)
            r = fe.evaluate(o.speed_kmh, dx_m=dx, vertical_left_m=rows[:, 0],
                            vertical_right_m=rows[:, 1], lateral_left_m=rows[:, 2],
                            lateral_right_m=rows[:, 3])
            vals[i] = float(np.mean(getattr(r, o.index)))
            lost[i] = bool(np.any(r.contact_lost))
        notes = [f"{obs[i].name}: a wheel loses contact in the fast model (the linear model "
                 "does not hold there)" for i in np.flatnonzero(lost)]
        return Prediction(vals, lost, 0, notes)


# ---------------------------------------------------------------------- full-solver items
@dataclass(frozen=True)
class ItemTask:
    """One item of a target for one parameter set (a parallel task in full mode)."""

    model: TargetModel
    params: ModelParams
    item: int
    start_m: float | None = None

    def cache_payload(self) -> dict[str, Any]:
        """Every input of :func:`run_item` on this task (result cache key): the model's
        (:meth:`TargetModel.cache_payload`), the full parameter set, the item and the start depth
        of the secant iteration."""
        return {"kind": "target-item", "model": self.model.cache_payload(),
                "params": params_to_dict(self.params), "item": self.item, "start_m": self.start_m}

    def cost(self) -> float:
        t = self.model.target
        if isinstance(t, ThresholdTarget):
            c = t.cells[self.item]
            return (c.wavelength_m + 60.0) / c.speed_kmh
        o = t.observations[self.item]
        return len(o.seeds) / o.speed_kmh


def run_item(task: ItemTask) -> tuple[float, bool, int, list[str]]:
    """(value, contact lost, simulations, notes) of one item with the full solver."""
    with blas_threads(1):
        if isinstance(task.model.target, ThresholdTarget):
            return _full_threshold_item(task)
        return _full_observation_item(task)


def _full_observation_item(task: ItemTask) -> tuple[float, bool, int, list[str]]:
    o = task.model.target.observations[task.item]
    vals, lost, notes = [], False, []
    for s in o.seeds:
        try:
            res = simulate(o.speed_kmh, settlement=o.settlement, irregularity=o.irregularity,
                           seed=s, params=task.params, mode="full")
        except SolverDivergenceError as exc:
            notes.append(f"{o.name}: the full solver diverged ({exc})")
            return math.nan, True, len(vals) + 1, notes
        vals.append(float(res.indices[o.index]))
        lost = lost or bool(res.contact_lost)
    if lost:
        notes.append(f"{o.name}: a wheel lost contact in the full solver")
    return float(np.mean(vals)), lost, len(vals), notes


def _full_threshold_item(task: ItemTask) -> tuple[float, bool, int, list[str]]:
    m = task.model
    t = m.target
    c = t.cells[task.item]
    lims = [lim for lim in m.limits() if lim.group == c.group]
    scan = scan_depths(m.max_depth_m)
    if t.irregularity != "none":
        depths = []
        sims = 0
        for s in derive_seeds(t.base_seed, t.n_seeds):
            r = threshold_cell(CellTask(c.speed_kmh, c.wavelength_m, s, t.irregularity,
                                        task.params, "full", tuple(lims), m.tol_m, scan))
            sims += r.n_simulations
            ds = [r.depth(lim.name) for lim in lims if r.depth(lim.name) is not None]
            if ds:
                depths.append(min(ds))
        return (float(np.mean(depths)) if depths else math.nan), False, sims, []
    ev = DepthEvaluator(c.speed_kmh, c.wavelength_m, "none", None, task.params, "full")
    best = math.inf
    notes: list[str] = []
    for lim in lims:
        if lim.name == "derailment_coefficient":
            # without irregularity Q/P grows with the depth; it only matters if it reaches its
            # limit at a depth already simulated below the unloading threshold: bracket then
            upto = best if np.isfinite(best) else m.max_depth_m
            if np.isfinite(best) and not any(
                    exceedance(ev(a), lim) >= 0.0 for a in list(ev.cache) if a <= upto):
                continue
            d = find_threshold(ev, lim, scan_depths(upto), m.tol_m).depth_m
        else:
            d = _secant(ev, lim, task.start_m, m.tol_m, m.max_depth_m)
            if d == "fallback":
                d = find_threshold(ev, lim, scan, m.tol_m).depth_m
        if d is not None and d < best:
            best = d
    n = ev.n_simulations
    if any(e.diverged for e in ev.evaluations()):
        notes.append(f"{c.label}: the full solver diverged at some depth (counted as exceeding)")
    return (best if np.isfinite(best) else math.nan), False, n, notes


def _secant(ev: DepthEvaluator, lim: Limit, start: float | None, tol_m: float, max_depth_m: float):
    """Threshold depth by secant from ``start``; None if not reached up to ``max_depth_m``;
    "fallback" where the iteration does not settle."""
    def g(a: float) -> tuple[float, bool]:
        e = ev(a)
        forced = e.diverged or not math.isfinite(e.indices.get(lim.index, math.nan)) or (
            e.contact_lost and lim.group == "safety")
        return exceedance(e, lim), forced

    if start is None or not np.isfinite(start) or start <= 0:
        return "fallback"
    a = float(min(max(start, tol_m), max_depth_m))
    ga, bad = g(a)
    if bad:
        return "fallback"
    pts = [(a, ga)]
    for _ in range(_SECANT_MAX_SIMS):
        if len(pts) == 1:
            b = a / (1.0 + ga) if ga > -1.0 else 2.0 * a
        else:
            (a0, g0), (a1, g1) = pts[-2], pts[-1]
            if g1 == g0:
                return "fallback"
            b = a1 - g1 * (a1 - a0) / (g1 - g0)
        if not np.isfinite(b) or b <= 0:
            return "fallback"
        if b > max_depth_m:
            gm, badm = g(max_depth_m)
            if gm < 0 and not badm:
                return None
            return "fallback"
        if len(pts) >= 2 and abs(b - pts[-1][0]) <= tol_m / 4.0:
            return float(b)  # a secant through two simulated depths, settled
        gb, bad = g(b)
        if bad:
            return "fallback"
        pts.append((b, gb))
    return "fallback"
