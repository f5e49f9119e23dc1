"""Finite-element model of the rail-fastener-slab-mortar stack (check of
:mod:`solver.rail_deformation`; it was solver/fe_beam.py, only the tests use it).

Euler-Bernoulli beams with Hermite cubic elements (2 DOF per node: w, theta = dw/dx; z and w
positive downward), assembled with scipy.sparse and solved directly:

* rail: element stiffness EI/h^3 [[12, 6h, -12, 6h], [6h, 4h^2, -6h, 2h^2], ...];
  the ``rails_per_slab`` identical rails move together, so they are represented by one beam of
  n E_r I_r on fasteners of n k_f (symmetric, equivalent); the force per rail is reported;
* fasteners: discrete springs k_f between the rail node and the slab node at x_j (mesh nodes lie
  exactly on the fasteners);
* slab: Euler beam E_s I_s with free ends, on the mortar, a Winkler foundation with the consistent
  matrix k_m int N^T N dx = k_m h/420 [[156, 22h, 54, -13h], ...] and load k_m int N^T Z dx, the
  piecewise-linear Z integrated exactly (3-point Gauss on every piece between element nodes and
  settlement samples);
* rail ends simply supported (w = 0) at the same rail_start/rail_end as the analytical model.

Mesh: uniform, element length l_f / (2 m) with m = ceil(l_f / (2 h_max)), h_max = l_f/4 by
default; the slab spans the same length as the rail.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from solver.rail_deformation import (
    DEFAULT_RAIL_EI_NM2,
    DEFAULT_SLAB_EI_NM2,
    RailDeformation,
    TrackStack,
    rail_layout,
    validate_grid,
)
from solver.validation import check_finite

__all__ = ["fe_rail_profile_from_settlement", "fe_static_point_load", "PointLoadResult"]

_GAUSS3_X, _GAUSS3_W = np.polynomial.legendre.leggauss(3)


# --------------------------------------------------------------------------- elements
def _hermite_shape(s: np.ndarray, h: np.ndarray) -> np.ndarray:
    """N(s) for s in [0, 1] (rows: N1 (w_a), N2 (theta_a), N3 (w_b), N4 (theta_b)) times h."""
    s2, s3 = s * s, s * s * s
    return np.stack(
        [1.0 - 3.0 * s2 + 2.0 * s3, (s - 2.0 * s2 + s3) * h, 3.0 * s2 - 2.0 * s3, (s3 - s2) * h]
    )


def _beam_blocks(h: np.ndarray, EI: float) -> np.ndarray:
    """Element stiffness matrices, shape (n_el, 4, 4)."""
    c = EI / h**3
    k = np.empty((h.size, 4, 4))
    k[:, 0] = np.stack([12 * c, 6 * h * c, -12 * c, 6 * h * c], axis=1)
    k[:, 1] = np.stack([6 * h * c, 4 * h * h * c, -6 * h * c, 2 * h * h * c], axis=1)
    k[:, 2] = np.stack([-12 * c, -6 * h * c, 12 * c, -6 * h * c], axis=1)
    k[:, 3] = np.stack([6 * h * c, 2 * h * h * c, -6 * h * c, 4 * h * h * c], axis=1)
    return k


def _foundation_blocks(h: np.ndarray, k_found: float) -> np.ndarray:
    """Consistent Winkler foundation matrices k int N^T N dx, shape (n_el, 4, 4)."""
    c = k_found * h / 420.0
    m = np.empty((h.size, 4, 4))
    m[:, 0] = np.stack([156 * c, 22 * h * c, 54 * c, -13 * h * c], axis=1)
    m[:, 1] = np.stack([22 * h * c, 4 * h * h * c, 13 * h * c, -3 * h * h * c], axis=1)
    m[:, 2] = np.stack([54 * c, 13 * h * c, 156 * c, -22 * h * c], axis=1)
    m[:, 3] = np.stack([-13 * h * c, -3 * h * h * c, -22 * h * c, 4 * h * h * c], axis=1)
    return m


def _scatter(blocks: np.ndarray, dof_offset: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """COO triplets of element blocks for a beam whose node i has DOFs offset + 2i, offset + 2i + 1."""
    e = np.arange(blocks.shape[0])
    dofs = dof_offset + 2 * e[:, None] + np.arange(4)[None, :]
    rows = np.repeat(dofs, 4, axis=1).ravel()
    cols = np.tile(dofs, (1, 4)).ravel()
    return rows, cols, blocks.reshape(-1)


def _foundation_load(nodes: np.ndarray, xs: np.ndarray, zs: np.ndarray, k_found: float) -> np.ndarray:
    """k int N^T Z dx for each beam DOF, Z the piecewise-linear interpolant of (xs, zs), zero
    outside [xs[0], xs[-1]]; exact (3-point Gauss on every piece where N and Z are polynomials)."""
    n_nodes = nodes.size
    lo, hi = max(nodes[0], xs[0]), min(nodes[-1], xs[-1])
    f = np.zeros(2 * n_nodes)
    if not hi > lo:
        return f
    brk = np.concatenate((nodes, xs))
    brk = np.unique(brk[(brk >= lo) & (brk <= hi)])
    a, b = brk[:-1], brk[1:]
    keep = b - a > 0.0
    a, b = a[keep], b[keep]
    mid, half = 0.5 * (a + b), 0.5 * (b - a)
    e = np.clip(np.searchsorted(nodes, mid, side="right") - 1, 0, n_nodes - 2)
    h = nodes[e + 1] - nodes[e]
    for gx, gw in zip(_GAUSS3_X, _GAUSS3_W):
        xq = mid + half * gx
        zq = np.interp(xq, xs, zs)
        N = _hermite_shape((xq - nodes[e]) / h, h)  # (4, n_pieces)
        contrib = k_found * gw * half * zq * N
        for r in range(4):
            np.add.at(f, 2 * e + r, contrib[r])
    return f


def _evaluate(nodes: np.ndarray, u: np.ndarray, xq: np.ndarray) -> np.ndarray:
    """FE field w(xq) from nodal (w, theta) in u (length 2 n_nodes)."""
    e = np.clip(np.searchsorted(nodes, xq, side="right") - 1, 0, nodes.size - 2)
    h = nodes[e + 1] - nodes[e]
    N = _hermite_shape((xq - nodes[e]) / h, h)
    return N[0] * u[2 * e] + N[1] * u[2 * e + 1] + N[2] * u[2 * e + 2] + N[3] * u[2 * e + 3]


def _element_max(name: str, value, lf: float) -> float:
    if value is None:
        return lf / 4.0
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} is out of range: must be a number in (0, fastener_spacing_m]") from None
    if not (math.isfinite(v) and 0.0 < v <= lf):
        raise ValueError(f"{name}={value!r} is out of range: must be in (0, fastener_spacing_m={lf!r}]")
    return v


def _uniform_mesh(rail_start: float, n_bays: int, lf: float, h_max: float) -> tuple[np.ndarray, int]:
    """Nodes at rail_start + i lf/(2m); fasteners (mid-bay of the half-bay-offset rail) every 2m."""
    m = max(1, math.ceil(lf / (2.0 * h_max) - 1e-12))
    n_el = 2 * m * n_bays
    return rail_start + (lf / (2 * m)) * np.arange(n_el + 1), m


# --------------------------------------------------------------------------- settlement model
def fe_rail_profile_from_settlement(
    x_m,
    settlement_z_m,
    *,
    rail_EI_Nm2: float = DEFAULT_RAIL_EI_NM2,
    fastener_stiffness_N_m: float = 60e6,
    fastener_spacing_m: float = 0.6,
    slab_EI_Nm2: float = DEFAULT_SLAB_EI_NM2,
    mortar_modulus_N_m2: float = 1.0e9,
    rails_per_slab: int = 2,
    margin_m: float | None = None,
    fastener_offset_m: float = 0.0,
    element_max_m: float | None = None,
) -> RailDeformation:
    """FE counterpart of :func:`solver.rail_deformation.rail_profile_from_settlement` (same
    parameters, layout and outputs). Solves K u = f with
    K = K_rail(n EI_r) + K_slab(EI_s) + k_m int N^T N + sum_j n k_f (e_r,j - e_s,j)(e_r,j - e_s,j)^T,
    f = k_m int N^T Z dx on the slab w DOFs, rail w = 0 at both ends.
    element_max_m: largest element length, default fastener_spacing_m / 4.
    """
    x, z, dx = validate_grid(x_m, settlement_z_m)
    stack = TrackStack(
        rail_EI_Nm2, fastener_stiffness_N_m, fastener_spacing_m, slab_EI_Nm2, mortar_modulus_N_m2, rails_per_slab
    )
    lf, n, kf = stack.fastener_spacing_m, stack.rails_per_slab, stack.fastener_stiffness_N_m
    h_max = _element_max("element_max_m", element_max_m, lf)
    margin = stack.default_margin_m if margin_m is None else margin_m
    lay = rail_layout(x[0], x[-1], lf, margin, fastener_offset_m)
    nodes, m = _uniform_mesh(lay.rail_start_m, lay.fastener_x_m.size, lf, h_max)
    fnode = m + 2 * m * np.arange(lay.fastener_x_m.size)  # node index of each fastener
    nn = nodes.size
    h = np.diff(nodes)

    r1, c1, v1 = _scatter(_beam_blocks(h, n * stack.rail_EI_Nm2), 0)
    r2, c2, v2 = _scatter(_beam_blocks(h, stack.slab_EI_Nm2) + _foundation_blocks(h, stack.mortar_modulus_N_m2), 2 * nn)
    dr, ds = 2 * fnode, 2 * nn + 2 * fnode
    kk = np.full(fnode.size, n * kf)
    rows = np.concatenate((r1, r2, dr, ds, dr, ds))
    cols = np.concatenate((c1, c2, dr, ds, ds, dr))
    vals = np.concatenate((v1, v2, kk, kk, -kk, -kk))
    K = sp.csr_matrix((vals, (rows, cols)), shape=(4 * nn, 4 * nn))

    # settlement load: Z = interpolant of the samples, falling to 0 one step beyond the grid ends
    xs = np.concatenate(([x[0] - dx], x, [x[-1] + dx]))
    zs = np.concatenate(([0.0], z, [0.0]))
    f = np.zeros(4 * nn)
    f[2 * nn :] = _foundation_load(nodes, xs, zs, stack.mortar_modulus_N_m2)

    free = np.setdiff1d(np.arange(4 * nn), [0, 2 * (nn - 1)])  # rail w = 0 at both ends
    u = np.zeros(4 * nn)
    if np.any(f):
        u[free] = spla.spsolve(K[free][:, free].tocsc(), f[free])
    ur, us = u[: 2 * nn], u[2 * nn :]
    force = kf * (us[2 * fnode] - ur[2 * fnode])
    return RailDeformation(
        x_m=x.copy(),
        settlement_z_m=z.copy(),
        rail_z_m=_evaluate(nodes, ur, x),
        slab_z_m=_evaluate(nodes, us, x),
        fastener_x_m=nodes[fnode].copy(),
        fastener_force_N=force,
        rail_start_m=lay.rail_start_m,
        rail_end_m=lay.rail_end_m,
    )


# --------------------------------------------------------------------------- point load, rigid base
@dataclass(frozen=True, eq=False)
class PointLoadResult:
    """Rail on discrete fasteners over a rigid base under a point load at load_x_m.

    x_m: FE node positions; rail_z_m: deflection there (m, down positive); fastener_force_N:
    F_j = -k_f w(x_j) (negative = pushing the rail up); load_point_z_m: deflection under the load.
    """

    x_m: np.ndarray
    rail_z_m: np.ndarray
    fastener_x_m: np.ndarray
    fastener_force_N: np.ndarray
    load_x_m: float
    load_point_z_m: float


def fe_static_point_load(
    load_N: float = 75.71e3,
    *,
    rail_EI_Nm2: float = DEFAULT_RAIL_EI_NM2,
    fastener_stiffness_N_m: float = 60e6,
    fastener_spacing_m: float = 0.6,
    load_offset_m: float = 0.0,
    n_fasteners_each_side: int = 40,
    element_max_m: float | None = None,
) -> PointLoadResult:
    """FE rail (Hermite beams) on fasteners at x_j = j l_f, |j| <= J, rigid base, simply supported
    half a bay beyond the end fasteners; downward load P at x = load_offset_m, 0 <= offset <= l_f/2
    (0: on a fastener, l_f/2: mid-bay). Solves (K_rail + sum_j k_f e_j e_j^T) u = P e_load.
    """
    P = check_finite("load_N", load_N)
    stack = TrackStack(rail_EI_Nm2, fastener_stiffness_N_m, fastener_spacing_m)
    lf, kf = stack.fastener_spacing_m, stack.fastener_stiffness_N_m
    h_max = _element_max("element_max_m", element_max_m, lf)
    try:
        off = float(load_offset_m)
    except (TypeError, ValueError):
        off = math.nan
    if not (math.isfinite(off) and 0.0 <= off <= 0.5 * lf):
        raise ValueError(f"load_offset_m={load_offset_m!r} is out of range: "
                         f"must be in [0, fastener_spacing_m/2={0.5 * lf!r}]")
    J = n_fasteners_each_side
    if isinstance(J, bool) or not isinstance(J, (int, np.integer)) or J < 1:
        raise ValueError(f"n_fasteners_each_side={J!r} is out of range: must be an integer >= 1")
    J = int(J)
    nodes, _ = _uniform_mesh(-(J + 0.5) * lf, 2 * J + 1, lf, h_max)
    if np.min(np.abs(nodes - off)) > 1e-9 * lf:
        nodes = np.union1d(nodes, [off])  # a node under the load
    fnode = np.searchsorted(nodes, -J * lf + lf * np.arange(2 * J + 1) - 1e-9 * lf)
    nn = nodes.size
    h = np.diff(nodes)
    r1, c1, v1 = _scatter(_beam_blocks(h, stack.rail_EI_Nm2), 0)
    rows = np.concatenate((r1, 2 * fnode))
    cols = np.concatenate((c1, 2 * fnode))
    vals = np.concatenate((v1, np.full(fnode.size, kf)))
    K = sp.csr_matrix((vals, (rows, cols)), shape=(2 * nn, 2 * nn))
    iload = int(np.argmin(np.abs(nodes - off)))
    f = np.zeros(2 * nn)
    f[2 * iload] = P
    free = np.setdiff1d(np.arange(2 * nn), [0, 2 * (nn - 1)])
    u = np.zeros(2 * nn)
    u[free] = spla.spsolve(K[free][:, free].tocsc(), f[free])
    w = u[0::2]
    return PointLoadResult(
        x_m=nodes,
        rail_z_m=w.copy(),
        fastener_x_m=nodes[fnode].copy(),
        fastener_force_N=-kf * w[fnode],
        load_x_m=float(nodes[iload]),
        load_point_z_m=float(w[iload]),
    )
