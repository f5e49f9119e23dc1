"""The works of :mod:`tunnelgym.works` stated in numpy, for the tests (the kernels must give the
same numbers, to the bit), and the rail map's negative-lobe factor the works' tolerance rests on."""

from __future__ import annotations

import numpy as np

from solver.rail_operator import RailDeformationOperator
from tunnelgym.costs import cells_touched


def shim_profile_reference(deviation_m: np.ndarray, old_shim_m: np.ndarray, i0: int, i1: int,
                           reserve_m: float, runout_points: int) -> np.ndarray:
    """:func:`tunnelgym.works.shim_profile`: t = clip(d, 0, H) on [i0, i1); beyond each end,
    k = 1..R samples out, max(h_old, min(e (1 - k / (R + 1)), t)), e = t at that end."""
    new = old_shim_m.copy()
    t = np.clip(deviation_m, 0.0, reserve_m)
    new[i0:i1] = t[i0:i1]
    R = runout_points
    if R > 0:
        ramp = 1.0 - np.arange(1, R + 1) / (R + 1.0)
        lo = max(0, i0 - R)
        new[lo:i0] = np.maximum(old_shim_m[lo:i0], np.minimum(t[i0] * ramp[: i0 - lo][::-1], t[lo:i0]))
        hi = min(new.size, i1 + R)
        new[i1:hi] = np.maximum(old_shim_m[i1:hi], np.minimum(t[i1 - 1] * ramp[: hi - i1], t[i1:hi]))
    return new


def readjust_profile_reference(deviation_m: np.ndarray, old_shim_m: np.ndarray, lo: int, hi: int
                               ) -> np.ndarray:
    """:func:`tunnelgym.works.readjust_profile`: min(h_old, max(d, 0)) on [lo, hi)."""
    new = old_shim_m.copy()
    new[lo:hi] = np.minimum(old_shim_m[lo:hi], np.maximum(deviation_m[lo:hi], 0.0))
    return new


def cells_changed_reference(old_shim_m: np.ndarray, new_shim_m: np.ndarray, hi: int, cell_origin: int,
                            cell_points: int, threshold_m: float) -> int:
    """Cells of ``cell_points`` samples from ``cell_origin`` up to ``hi`` whose shims changed by
    more than the threshold (:func:`tunnelgym.costs.cells_touched`)."""
    return cells_touched((new_shim_m - old_shim_m)[cell_origin:hi], cell_points, threshold_m)


def rail_map_lobe(op: RailDeformationOperator) -> float:
    """lambda = max over output samples i of sum_m max(-K_{m mod p}[i - m], 0): the most the rail
    map's output can fall (the rail rise) per unit of a settlement growth g >= 0 that is at most
    1 everywhere (the negative lobes of the map's kernels)."""
    K, p, L = op.kernels, op.period, op.half_width
    lam = 0.0
    for q in range(p):
        s = sum(max(-K[(q - d) % p, d + L], 0.0) for d in range(-L, L + 1))
        lam = max(lam, s)
    return lam
