"""Frozen copy of the shimming rule of tunnelgym/works.py at commit 0f7579b: the counter-example
of tests/test_works_example.py (the shims a section gets set outright, the run-out laid whatever
the dip beyond, and no readjustment after grouting). Do not edit: this file is the reference of
what the example must not show."""

from __future__ import annotations

import numpy as np


def legacy_shim_profile(deviation_m: np.ndarray, old_shim_m: np.ndarray, i0: int, i1: int,
                        reserve_m: float, runout_points: int) -> np.ndarray:
    """h = clip(d, 0, H) on [i0, i1), h = max(h_old, h_edge (1 - k / (R + 1))) k samples beyond."""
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
