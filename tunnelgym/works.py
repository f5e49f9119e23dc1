"""Maintenance works on the line's arrays: fastener shimming and grouting (docs/environment.md, 'Actions and works').

Both act on the *true* state (a precise survey is part of every possession) and are confined to
the section's grid points [i0, i1) plus a run-out or taper beyond its ends. Positive is downward:
S = R + local - U the tunnel settlement net of the grouting uplift U, R the regional level,
r = M S the rail-on-fasteners map of S (:mod:`solver.rail_operator`), h the shims, r - h the
rail. The rail's local dip d = r - R is what shims fill: the target is t = clip(d, 0, H), H the
fastener's adjustment reserve (``shim_reserve_m``).

Shimming section [i0, i1), on the rail map of the month's post-grouting settlement:

    h = t                                          on [i0, i1)
    h = max(h_old, min(e r_k, t)),  r_k = 1 - k / (R + 1)   k = 1..R samples beyond an end
    h = h_old                                      elsewhere

(R = ``shim_runout_m`` / dx, e = t at the section's end sample). The run-out starts from the
section's edge value, never stands above the local dip (min with t) and never removes the shims
that lie beyond the section (max with h_old): it blends into them.

Grouting lifts the tunnel: a campaign uplift u ~ N(mean, sd) clipped to [min, max], applied in
proportion to the local settlement dev(x) = S - R >= 0 (so the deepest point rises by
min(u, max dev) and no point rises above the regional level: no over-lift), faded out with a
half-cosine over ``grout_taper_m`` beyond the section ([lo, hi) = the section and its taper). A
fraction f ~ U(loss_min, loss_max) of it is lost, evenly over n ~ U{months_min..months_max}
months; the troughs centred in the section then grow at r ~ U(rate_min, rate_max) times their
earlier rate. In the same possession the fasteners are readjusted on the rail map d' of the
lifted line: shims come out where the lifted rail would stand above the regional level,

    h = min(h_old, max(d', 0))    on [lo - L, hi + L)  (L: the rail map's half-width)

priced as shimming per 10 m cell changed. Beyond that stretch d' = d (the map reaches L
samples), so :func:`rail_map_stretch` recomputes the map there only. A month's works run in
this order: the groutings (each on the settlement the earlier ones left), the readjustments,
then the shimmings on the lifted rail map.

Invariants (tests/test_works_properties.py). (a) 0 <= h <= H: t, e in [0, H], r_k <= 1.
(b) Continuity: the step of a max or min of two sequences is at most the larger of their steps,
so at every grid step |h[i+1] - h[i]| <= max(|step of h_old|, H / (R + 1), |step of t|) + eps:
the run-out falls by e / (R + 1) per sample, and at a section's end t[i0] is the edge value
itself whenever h_old <= t there (eps: how far h_old stands above t). (c) Right after a work,
h <= max(d, 0) on every sample it set. Between works S - R only grows (troughs deepen, lost
uplift comes back) and d = M(S - R) follows it through the map, whose kernels have small
negative lobes (-1.2 % of the peak tap at +-3 m): d falls (the rail rises) only through them,
by at most lambda = 0.080 of the growth (the sum of the negative taps), 1.4 % of a 10 m cosine
trough's growth beside it, 0.4 % of a 20 m one's. So eps <= the rail's own rise since the shim
was set: the shims never lift the rail above the regional level by more than the settlement
lifts a level rail beside a growing trough (worst measured 0.30 mm in 30 ten-year episodes).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from solver.config import jit
from solver.rail_operator import _polyphase_apply

from .scenario import WorksSpec


@dataclass
class GroutCampaign:
    """An uplift still being partly lost: ``loss_m`` per month on grid points [i0, i1)."""

    i0: int
    loss_m: np.ndarray
    months_left: int


def shim_profile(deviation_m: np.ndarray, old_shim_m: np.ndarray, i0: int, i1: int,
                 reserve_m: float, runout_points: int) -> np.ndarray:
    """New shim profile of the whole line after shimming section [i0, i1) (see module doc):
    t = clip(deviation, 0, H) inside, max(h_old, min(e r_k, t)) over the run-outs.

    deviation_m: d = rail map - regional level on the whole line (read over the section and
    its run-outs); old_shim_m: the shims before (not changed)."""
    dev = np.ascontiguousarray(deviation_m, dtype=float)
    _check_range("i0", i0, "i1", i1, dev.size)
    if not reserve_m >= 0.0:
        raise ValueError(f"reserve_m={reserve_m!r} is out of range: must be >= 0 (m)")
    if int(runout_points) != runout_points or runout_points < 0:
        raise ValueError(f"runout_points={runout_points!r} is invalid: must be an integer >= 0 (samples)")
    new = _checked_shims(old_shim_m, dev)
    _shim_kernel(dev, np.zeros(dev.size), new.copy(), new, i0, i1, reserve_m,
                 shim_ramp(int(runout_points)), 1, 0.0)
    return new


def readjust_profile(deviation_m: np.ndarray, old_shim_m: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """New shim profile of the whole line after readjusting the fasteners of [lo, hi) to the
    rail map of a lifted line: h = min(h_old, max(deviation, 0)) there (see module doc)."""
    dev = np.ascontiguousarray(deviation_m, dtype=float)
    _check_range("lo", lo, "hi", hi, dev.size)
    new = _checked_shims(old_shim_m, dev)
    _readjust_kernel(dev, np.zeros(dev.size), new.copy(), new, lo, hi, lo, 1, 0.0)
    return new


def _checked_shims(old_shim_m: np.ndarray, deviation_m: np.ndarray) -> np.ndarray:
    """A float copy of the shims, checked to lie on the deviation's grid."""
    new = np.array(old_shim_m, dtype=float)
    if new.shape != deviation_m.shape or new.ndim != 1:
        raise ValueError(f"old_shim_m has shape {new.shape}: must be the deviation's "
                         f"{deviation_m.shape}, one value per sample of the line")
    return new


def _check_range(lo_name: str, lo: int, hi_name: str, hi: int, n: int) -> None:
    """Raise unless 0 <= lo < hi <= n (grid indices of a stretch of the line's n samples)."""
    if not 0 <= lo < hi <= n:
        raise ValueError(f"{lo_name}={lo}, {hi_name}={hi} is out of range: must be "
                         f"0 <= {lo_name} < {hi_name} <= {n} (the line's samples)")


def grout_lift(local_m: np.ndarray, i0: int, i1: int, uplift_m: float, taper_points: int) -> tuple[int, np.ndarray]:
    """(first index, uplift profile) of one campaign on section [i0, i1) (see module doc)."""
    lo = max(0, i0 - taper_points)
    hi = min(local_m.size, i1 + taper_points)
    w = np.ones(hi - lo)
    if taper_points > 0:
        t = 0.5 * (1.0 + np.cos(math.pi * np.arange(1, taper_points + 1) / (taper_points + 1.0)))
        nl = i0 - lo
        w[:nl] = t[:nl][::-1]
        nr = hi - i1
        w[w.size - nr:] = t[:nr]
    dev = np.clip(local_m[lo:hi], 0.0, None) * w
    peak = float(dev.max()) if dev.size else 0.0
    if peak <= 0.0:
        return lo, np.zeros(hi - lo)
    return lo, dev * (min(uplift_m, peak) / peak)


def draw_campaign(spec: WorksSpec, rng: np.random.Generator) -> tuple[float, float, int, float]:
    """(uplift m, loss fraction, loss months, resumed-rate factor) of one grouting campaign.

    u ~ N(mean, sd) clipped to [min, max], f ~ U(loss_min, loss_max), n ~ U{months_min..
    months_max}, r ~ U(rate_min, rate_max), drawn in that order. The normal and uniform
    draws are made as numpy's ``rng.normal(loc, scale)`` and ``rng.uniform(low, high)`` make
    them, loc + scale z (z = ``rng.standard_normal()``) and low + (high - low) v
    (v = ``rng.random()``): the same numbers from the same stream, with less per-call overhead
    (tests/test_env_step_speed_kernels.py)."""
    u = spec.grout_uplift_mean_m + spec.grout_uplift_sd_m * rng.standard_normal()
    u = min(max(u, spec.grout_uplift_min_m), spec.grout_uplift_max_m)   # np.clip, on a float
    lo, hi = spec.grout_loss_fraction_min, spec.grout_loss_fraction_max
    f = lo + (hi - lo) * rng.random()
    n = int(rng.integers(spec.grout_loss_months_min, spec.grout_loss_months_max + 1))
    lo, hi = spec.grout_rate_factor_min, spec.grout_rate_factor_max
    r = lo + (hi - lo) * rng.random()
    return u, f, n, r


def draw_campaign_reference(spec: WorksSpec, rng: np.random.Generator
                            ) -> tuple[float, float, int, float]:
    """:func:`draw_campaign` by numpy's ``normal`` / ``uniform`` / ``integers`` (the tests
    compare the two)."""
    u = float(rng.normal(spec.grout_uplift_mean_m, spec.grout_uplift_sd_m))
    u = min(max(u, spec.grout_uplift_min_m), spec.grout_uplift_max_m)
    f = float(rng.uniform(spec.grout_loss_fraction_min, spec.grout_loss_fraction_max))
    n = int(rng.integers(spec.grout_loss_months_min, spec.grout_loss_months_max + 1))
    r = float(rng.uniform(spec.grout_rate_factor_min, spec.grout_rate_factor_max))
    return u, f, n, r


# ---------------------------------------------------------------------- the environment's loop
# Kernels over the line's arrays, with the ramps and tapers computed once: the environment
# calls these every step (grout_lift above and tests/reference/works.py state them in numpy;
# the tests compare, to the bit).


@functools.lru_cache(maxsize=16)
def shim_ramp(runout_points: int) -> np.ndarray:
    """The run-out factors r_k = 1 - k / (runout + 1), k = 1..runout (see module doc)."""
    r = 1.0 - np.arange(1, runout_points + 1) / (runout_points + 1.0)
    r.setflags(write=False)
    return r


@functools.lru_cache(maxsize=64)
def grout_weights(taper_points: int, n_left: int, n_inside: int, n_right: int) -> np.ndarray:
    """The weights w of :func:`grout_lift` over [lo, hi): n_left taper points, the section,
    n_right taper points."""
    w = np.ones(n_left + n_inside + n_right)
    if taper_points > 0:
        t = 0.5 * (1.0 + np.cos(math.pi * np.arange(1, taper_points + 1) / (taper_points + 1.0)))
        w[:n_left] = t[:n_left][::-1]
        w[w.size - n_right:] = t[:n_right]
    w.setflags(write=False)
    return w


@jit
def _cells(change: np.ndarray, cell_points: int, threshold: float):
    """:func:`tunnelgym.costs.cells_touched` of change (cells of ``cell_points`` samples whose
    largest |change| exceeds ``threshold``, a last partial cell included)."""
    n = change.shape[0]
    count = 0
    for c0 in range(0, n, cell_points):
        m = 0.0
        for j in range(c0, min(c0 + cell_points, n)):
            a = abs(change[j])
            if a > m:
                m = a
        if m > threshold:
            count += 1
    return count


@jit
def _target(rail_settled: np.ndarray, regional: np.ndarray, i: int, reserve: float):
    """t = clip(rail_settled[i] - regional[i], 0, reserve): the shim that levels sample i."""
    x = rail_settled[i] - regional[i]
    if x < 0.0:
        x = 0.0
    if x > reserve:
        x = reserve
    return x


@jit
def _cells_between(old: np.ndarray, new: np.ndarray, lo: int, hi: int, c0: int, cell_points: int,
                   threshold: float):
    """Cells [c, c + cell_points), c = c0, c0 + cell_points, ... (c0 <= lo), that hold a sample
    of [lo, hi) with |new - old| > threshold (:func:`tunnelgym.costs.cells_touched` on a cell
    grid that starts at c0)."""
    count = 0
    for c in range(c0, hi, cell_points):
        for j in range(max(c, lo), min(c + cell_points, hi)):
            if abs(new[j] - old[j]) > threshold:
                count += 1
                break
    return count


@jit
def _shim_kernel(rail_settled: np.ndarray, regional: np.ndarray, old: np.ndarray, new: np.ndarray,
                 i0: int, i1: int, reserve: float, ramp: np.ndarray, cell_points: int,
                 threshold: float):
    """new (a copy of old) after shimming [i0, i1) (module doc): t = clip(rail_settled -
    regional, 0, reserve) inside, max(old, min(e ramp[k - 1], t)) at k = 1..len(ramp) samples
    beyond each end, e = t at that end. Returns the cells touched inside the section (of
    new - old, cells of ``cell_points`` from i0)."""
    n = new.shape[0]
    for i in range(i0, i1):
        new[i] = _target(rail_settled, regional, i, reserve)
    R = ramp.shape[0]
    e = new[i0]
    for k in range(1, min(R, i0) + 1):
        i = i0 - k
        v = min(e * ramp[k - 1], _target(rail_settled, regional, i, reserve))
        if v > old[i]:
            new[i] = v
    e = new[i1 - 1]
    for k in range(1, min(R, n - i1) + 1):
        i = i1 - 1 + k
        v = min(e * ramp[k - 1], _target(rail_settled, regional, i, reserve))
        if v > old[i]:
            new[i] = v
    return _cells_between(old, new, i0, i1, i0, cell_points, threshold)


@jit
def _readjust_kernel(rail_settled: np.ndarray, regional: np.ndarray, old: np.ndarray,
                     new: np.ndarray, lo: int, hi: int, c0: int, cell_points: int,
                     threshold: float):
    """new (a copy of old) after readjusting the fasteners of [lo, hi) (module doc):
    new = min(old, max(rail_settled - regional, 0)) there. Returns the cells changed
    (:func:`_cells_between`, cells of ``cell_points`` from c0 <= lo)."""
    for i in range(lo, hi):
        d = rail_settled[i] - regional[i]
        if d < 0.0:
            d = 0.0
        if d < old[i]:
            new[i] = d
    return _cells_between(old, new, lo, hi, c0, cell_points, threshold)


@jit
def _grout_kernel(settlement: np.ndarray, regional: np.ndarray, lo: int, hi: int, w: np.ndarray,
                  uplift: float, lift: np.ndarray):
    """lift = the campaign's uplift over [lo, hi) as :func:`grout_lift` (of the local settlement
    settlement - regional, weights w); returns its largest value."""
    peak = 0.0
    first = True
    for j in range(hi - lo):
        d = settlement[lo + j] - regional[lo + j]
        if d < 0.0:
            d = 0.0
        d = d * w[j]
        lift[j] = d
        if first or d > peak:
            peak = d
            first = False
    if peak <= 0.0:
        lift[:] = 0.0
        return 0.0
    f = min(uplift, peak) / peak
    best = 0.0
    for j in range(hi - lo):
        lift[j] = lift[j] * f
        if j == 0 or lift[j] > best:
            best = lift[j]
    return best


@jit
def _grout_apply(settlement: np.ndarray, regional: np.ndarray, lo: int, hi: int, w: np.ndarray,
                 uplift_m: float, loss_factor: float, i0: int, i1: int, cell_points: int,
                 threshold: float, centre: np.ndarray, x_lo: float, x_hi: float,
                 rate: float, lift: np.ndarray, loss: np.ndarray, uplift: np.ndarray,
                 multiplier: np.ndarray):
    """One grouting campaign on the line's arrays, in one kernel:

    * lift (hi - lo,) = :func:`_grout_kernel` (:func:`grout_lift` of settlement - regional);
    * uplift[lo:hi] += lift, loss = lift x loss_factor (the monthly loss, f / n);
    * multiplier[k] *= rate for the troughs centred in [x_lo, x_hi)
      (:meth:`~tunnelgym.settlement_process.SettlementProcess.troughs_in`);

    returns (largest lift, cells touched inside the section: :func:`_cells` of
    lift[i0 - lo:i1 - lo])."""
    top = _grout_kernel(settlement, regional, lo, hi, w, uplift_m, lift)
    for j in range(hi - lo):
        uplift[lo + j] += lift[j]
        loss[j] = lift[j] * loss_factor
    for k in range(centre.shape[0]):
        if centre[k] >= x_lo and centre[k] < x_hi:
            multiplier[k] *= rate
    return top, _cells(lift[i0 - lo:i1 - lo], cell_points, threshold)


def grout_apply(settlement_m: np.ndarray, regional_m: np.ndarray, uplift_m: np.ndarray,
                i0: int, i1: int, lift_m: float, taper_points: int, loss_factor: float,
                cell_points: int, threshold_m: float, centre_m: np.ndarray, x_lo_m: float,
                x_hi_m: float, rate_factor: float, multiplier: np.ndarray
                ) -> tuple[int, np.ndarray, np.ndarray, float, int]:
    """A grouting campaign on section [i0, i1) (see :func:`_grout_apply`): adds the uplift
    profile of :func:`grout_section` to ``uplift_m`` and multiplies the rate ``multiplier``
    of the troughs centred in [x_lo_m, x_hi_m) by ``rate_factor`` (both in place). Returns
    (first index, uplift profile, its monthly loss = profile x loss_factor, largest uplift,
    cells touched inside the section), the numbers of :func:`grout_section`, numpy's
    in-place add and product and :func:`cells_touched_fast`."""
    lo = max(0, i0 - taper_points)
    hi = min(settlement_m.size, i1 + taper_points)
    w = grout_weights(taper_points, i0 - lo, i1 - i0, hi - i1)
    lift, loss = np.empty(hi - lo), np.empty(hi - lo)
    top, cells = _grout_apply(settlement_m, regional_m, lo, hi, w, lift_m, loss_factor, i0, i1,
                              cell_points, threshold_m, centre_m, x_lo_m, x_hi_m, rate_factor,
                              lift, loss, uplift_m, multiplier)
    return lo, lift, loss, float(top), int(cells)


@jit
def _rail_map_stretch(z: np.ndarray, kg: np.ndarray, period: int, set_step: int, half: int,
                      a: int, b: int, out: np.ndarray):
    """out[a:b] = the rail map of the line's settlement z at samples [a, b): the sums of
    :func:`solver.rail_operator._polyphase_apply` on the whole line, in the same order (so the
    same numbers), taken over z[s0:e0] only. Output i sums the groups of four inputs that start
    at j in [i + half - tg + 1, i + half] (tg = kg.shape[2] taps per group), so s0 is the
    multiple of lcm(4, period) (the groups and their phases as on the whole line) at or below
    a + half - tg + 1 and e0 = b + half + 3, both within the grid. Returns the kernel's flag
    (-1, or 0: a non-finite value in z[s0:e0])."""
    n = z.shape[0]
    tg = kg.shape[2]
    q = period * 4 // math.gcd(period, 4)
    s0 = max(0, a + half - tg + 1) // q * q
    e0 = min(n, b + half + 3)
    seg = np.empty((1, e0 - s0))
    for i in range(s0, e0):
        seg[0, i - s0] = z[i]
    res = np.empty((1, e0 - s0))
    bad = _polyphase_apply(seg, kg, period, set_step, half, res)
    for i in range(a, b):
        out[i] = res[0, i - s0]
    return bad


def rail_map_stretch(settlement_m: np.ndarray, kernel_args: tuple, lo: int, hi: int,
                     out: np.ndarray) -> None:
    """Write the rail map of ``settlement_m`` at samples [lo, hi) into ``out[lo:hi]`` (in place):
    ``RailDeformationOperator.apply(settlement_m)[lo:hi]``, the same numbers, from the
    settlement within a kernel's length of the stretch. kernel_args: the operator's
    :attr:`~solver.rail_operator.RailDeformationOperator.kernel_args`."""
    kg, period, set_step, half = kernel_args
    if _rail_map_stretch(settlement_m, kg, period, set_step, half, lo, hi, out) >= 0:
        raise ValueError(f"settlement_m holds a non-finite value near samples {lo}-{hi}: "
                         "the rail map needs finite settlement")


def shim_section(rail_settled_m: np.ndarray, regional_m: np.ndarray, old_shim_m: np.ndarray,
                 i0: int, i1: int, reserve_m: float, runout_points: int, cell_points: int,
                 threshold_m: float) -> tuple[np.ndarray, int]:
    """(new shim profile, cells touched inside the section) of shimming section [i0, i1) on
    the rail map ``rail_settled_m`` (see module doc; :func:`shim_profile` of
    rail_settled - regional, the same numbers, and
    :func:`~tunnelgym.costs.cells_touched` of the change inside the section)."""
    new = old_shim_m.copy()
    cells = _shim_kernel(rail_settled_m, regional_m, old_shim_m, new, i0, i1, reserve_m,
                         shim_ramp(runout_points), cell_points, threshold_m)
    return new, int(cells)


def readjust_section(rail_settled_m: np.ndarray, regional_m: np.ndarray, old_shim_m: np.ndarray,
                     lo: int, hi: int, cell_origin: int, cell_points: int, threshold_m: float
                     ) -> tuple[np.ndarray, int]:
    """(new shim profile, cells changed) of readjusting the fasteners of [lo, hi) after a
    grouting, on the rail map ``rail_settled_m`` of the lifted line (see module doc;
    :func:`readjust_profile` of rail_settled - regional). Cells of ``cell_points`` samples on
    the grid that starts at ``cell_origin`` <= lo (the sections' cells) count when a shim in
    them changes by more than ``threshold_m``."""
    new = old_shim_m.copy()
    cells = _readjust_kernel(rail_settled_m, regional_m, old_shim_m, new, lo, hi, cell_origin,
                             cell_points, threshold_m)
    return new, int(cells)


def grout_section(settlement_m: np.ndarray, regional_m: np.ndarray, i0: int, i1: int,
                  uplift_m: float, taper_points: int) -> tuple[int, np.ndarray, float]:
    """(first index, uplift profile, its largest value): :func:`grout_lift` of the local
    settlement settlement - regional, the same numbers."""
    lo = max(0, i0 - taper_points)
    hi = min(settlement_m.size, i1 + taper_points)
    w = grout_weights(taper_points, i0 - lo, i1 - i0, hi - i1)
    lift = np.empty(hi - lo)
    top = _grout_kernel(settlement_m, regional_m, lo, hi, w, uplift_m, lift)
    return lo, lift, float(top)


def cells_touched_fast(change_m: np.ndarray, cell_points: int, threshold_m: float) -> int:
    """:func:`tunnelgym.costs.cells_touched` in a kernel (the same count)."""
    return int(_cells(np.ascontiguousarray(change_m, dtype=float), cell_points, threshold_m))
