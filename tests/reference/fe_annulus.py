"""FE stiffness of a rigid disc in a clamped annulus (check of :mod:`solver.fe2d`).

The same QM6 elements (:func:`solver.fe2d.assemble`) and rigid tie (:func:`solver.fe2d.reduction`)
as :func:`solver.tunnel.soil_support`, on a polar mesh; the closed form is
:func:`analytical.tunnel_support.annulus_inclusion_stiffness_exact`. It was in
solver/tunnel.py; only the tests use it.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse.linalg as spla

from solver.fe2d import assemble, orient, reduction
from solver.validation import check_range

__all__ = ["annulus_inclusion_stiffness_fe"]


def annulus_inclusion_stiffness_fe(inner_radius_m: float, outer_radius_m: float,
                                   youngs_modulus_Pa: float, poisson: float,
                                   n_theta: int = 64) -> float:
    """FE (same QM6 elements and rigid tie as ``soil_support``) stiffness per unit length of a
    rigid disc of radius a translating in an annulus clamped at R; compare with
    ``annulus_inclusion_stiffness_exact``. Polar mesh, radii graded geometrically so elements
    are near-square: r_j = a (R/a)^(j/n_r), n_r = ceil(ln(R/a) n_theta / (2 pi))."""
    a = check_range("inner_radius_m", inner_radius_m, 0.0, None, low_inclusive=False)
    R = check_range("outer_radius_m", outer_radius_m, a, None, low_inclusive=False)
    E0 = check_range("youngs_modulus_Pa", youngs_modulus_Pa, 0.0, None, low_inclusive=False)
    nu0 = check_range("poisson", poisson, 0.0, 0.5, high_inclusive=False)
    if isinstance(n_theta, bool) or int(n_theta) != n_theta or n_theta < 8:
        raise ValueError(f"n_theta={n_theta!r} is out of range: must be an integer >= 8")
    n_theta = int(n_theta)
    n_r = max(2, int(math.ceil(math.log(R / a) * n_theta / (2.0 * math.pi))))
    r = a * (R / a) ** (np.arange(n_r + 1) / n_r)
    th = 2.0 * math.pi * np.arange(n_theta) / n_theta
    rr, tt = np.meshgrid(r, th, indexing="ij")
    nodes = np.column_stack([(rr * np.cos(tt)).ravel(), (rr * np.sin(tt)).ravel()])
    k = np.arange(n_theta)
    kp = (k + 1) % n_theta
    elems = np.concatenate([np.column_stack([j * n_theta + k, (j + 1) * n_theta + k,
                                             (j + 1) * n_theta + kp, j * n_theta + kp])
                            for j in range(n_r)])
    elems = orient(nodes, elems)
    ne = elems.shape[0]
    K, _, _ = assemble(nodes, elems, np.full((ne, 4), E0), np.full((ne, 4), nu0), np.ones((ne, 4)))
    T, master = reduction(nodes.shape[0], n_r * n_theta + k, k, nodes, (0.0, 0.0))
    Kr = (T.T @ K @ T).tocsc()
    g = np.zeros(T.shape[1])
    g[master] = 1.0
    return 1.0 / float(spla.spsolve(Kr, g)[master])
