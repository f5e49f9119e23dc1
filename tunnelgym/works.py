"""Maintenance works on the line's arrays: fastener shimming and grouting (spec section 3).

Both act on the *true* state (a precise survey is part of every possession); both are confined
to the section's grid points [i0, i1) plus a run-out beyond its ends, so that no work leaves a
step in the rail.

Shimming (fastener height adjustment) sets the shims inside the section to
h(x) = clip(d(x), 0, H), d = rail deformation - regional level (the local dip of the rail),
H the fastener's adjustment reserve; beyond the section the correction runs out linearly over
``shim_runout_m`` (h = max(h_old, h_edge (1 - |x - edge| / runout))). Shims are never thicker
than H, so the reserve is never exceeded; the section's remaining reserve is H - max h.

Grouting lifts the tunnel: a campaign uplift u ~ N(mean, sd) clipped to [min, max], applied in
proportion to the local settlement dev(x) = S - U - R >= 0 (so the deepest point rises by
min(u, max dev) and no point rises above the regional level: no over-lift), faded out with a
half-cosine over ``grout_taper_m`` beyond the section. A fraction f ~ U(loss_min, loss_max) of
it is lost, evenly over n ~ U{months_min..months_max} months; the troughs centred in the
section then grow at r ~ U(rate_min, rate_max) times their earlier rate.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from solver.config import jit

from .scenario import WorksSpec


@dataclass
class GroutCampaign:
    """An uplift still being partly lost: ``loss_m`` per month on grid points [i0, i1)."""

    i0: int
    loss_m: np.ndarray
    months_left: int


def shim_profile(deviation_m: np.ndarray, old_shim_m: np.ndarray, i0: int, i1: int,
                 reserve_m: float, runout_points: int, *, section_only: bool = False) -> np.ndarray:
    """New shim profile of the whole line after shimming section [i0, i1) (see module doc).

    Only deviation_m[i0:i1] is read; ``section_only=True``: deviation_m is that slice."""
    new = old_shim_m.copy()
    inside = np.clip(deviation_m if section_only else deviation_m[i0:i1], 0.0, reserve_m)
    new[i0:i1] = inside
    if runout_points > 0:
        ramp = 1.0 - np.arange(1, runout_points + 1) / (runout_points + 1.0)
        lo = max(0, i0 - runout_points)
        left = inside[0] * ramp[: i0 - lo][::-1]
        new[lo:i0] = np.maximum(new[lo:i0], left)
        hi = min(new.size, i1 + runout_points)
        right = inside[-1] * ramp[: hi - i1]
        new[i1:hi] = np.maximum(new[i1:hi], right)
    return new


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
# The same arithmetic as shim_profile / grout_lift / costs.cells_touched above, in kernels and
# with the ramps and tapers computed once: the environment calls these every step.


@functools.lru_cache(maxsize=16)
def shim_ramp(runout_points: int) -> np.ndarray:
    """The run-out factors 1 - k / (runout + 1), k = 1..runout, of :func:`shim_profile`."""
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
def _shim_kernel(dev: np.ndarray, old: np.ndarray, new: np.ndarray, i0: int, i1: int,
                 reserve: float, ramp: np.ndarray, cell_points: int, threshold: float):
    """new (a copy of old) after shimming [i0, i1) as :func:`shim_profile`; returns the cells
    touched inside the section (of new - old)."""
    for j in range(i1 - i0):
        x = dev[j]
        if x < 0.0:
            x = 0.0
        if x > reserve:
            x = reserve
        new[i0 + j] = x
    R = ramp.shape[0]
    if R > 0:
        lo = max(0, i0 - R)
        m = i0 - lo
        e = new[i0]
        for k in range(m):
            v = e * ramp[m - 1 - k]
            if v > new[lo + k]:
                new[lo + k] = v
        hi = min(new.shape[0], i1 + R)
        e = new[i1 - 1]
        for k in range(hi - i1):
            v = e * ramp[k]
            if v > new[i1 + k]:
                new[i1 + k] = v
    change = np.empty(i1 - i0)
    for j in range(i1 - i0):
        change[j] = new[i0 + j] - old[i0 + j]
    return _cells(change, cell_points, threshold)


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


def shim_section(rail_settled_m: np.ndarray, regional_m: np.ndarray, old_shim_m: np.ndarray,
                 i0: int, i1: int, reserve_m: float, runout_points: int, cell_points: int,
                 threshold_m: float) -> tuple[np.ndarray, int]:
    """(new shim profile, cells touched): :func:`shim_profile` of the deviation
    rail_settled - regional on [i0, i1) and :func:`~tunnelgym.costs.cells_touched` of the
    change inside the section, the same numbers."""
    dev = rail_settled_m[i0:i1] - regional_m[i0:i1]
    new = old_shim_m.copy()
    cells = _shim_kernel(dev, old_shim_m, new, i0, i1, reserve_m, shim_ramp(runout_points),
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
