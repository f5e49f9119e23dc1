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

import math
from dataclasses import dataclass

import numpy as np

from .scenario import WorksSpec


@dataclass
class GroutCampaign:
    """An uplift still being partly lost: ``loss_m`` per month on grid points [i0, i1)."""

    i0: int
    loss_m: np.ndarray
    months_left: int


def shim_profile(deviation_m: np.ndarray, old_shim_m: np.ndarray, i0: int, i1: int,
                 reserve_m: float, runout_points: int) -> np.ndarray:
    """New shim profile of the whole line after shimming section [i0, i1) (see module doc)."""
    new = old_shim_m.copy()
    inside = np.clip(deviation_m[i0:i1], 0.0, reserve_m)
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
    """(uplift m, loss fraction, loss months, resumed-rate factor) of one grouting campaign."""
    u = float(np.clip(rng.normal(spec.grout_uplift_mean_m, spec.grout_uplift_sd_m),
                      spec.grout_uplift_min_m, spec.grout_uplift_max_m))
    f = float(rng.uniform(spec.grout_loss_fraction_min, spec.grout_loss_fraction_max))
    n = int(rng.integers(spec.grout_loss_months_min, spec.grout_loss_months_max + 1))
    r = float(rng.uniform(spec.grout_rate_factor_min, spec.grout_rate_factor_max))
    return u, f, n, r
