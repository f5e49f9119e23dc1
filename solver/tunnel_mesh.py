"""Mesh of the tunnel cross-section in the layered soil box (for :mod:`solver.fe2d`).

* domain: the box cross-section (100 m wide x 40 m deep by default in
  :func:`solver.tunnel.soil_support`), the ground surface at z = 0, z positive downward, the
  tunnel axis at x = 0;
* mesh: an O-grid around the circular opening (radial grading from the element size ``h`` at
  the lining to the square block around it), matched to a graded tensor grid filling the rest
  of the box, whose lines include the layer interfaces; optionally ring elements for the lining;
* boundary: the nodes on the sides and the bottom (fixed by the caller) and the lining's outer
  circle (tied to a rigid body for a rigid lining).

SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from .fe2d import orient

__all__ = ["CrossSectionMesh", "cross_section_mesh"]


def _line_nodes(p: float, q: float, hfun: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """Node positions from p to q (inclusive) with local spacing ~hfun(x)."""
    if q - p <= 1e-12:
        return np.array([p])
    s = np.linspace(p, q, 801)
    inv = 1.0 / hfun(s)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (inv[1:] + inv[:-1]) * np.diff(s))])
    n = max(1, int(math.ceil(cum[-1] - 1e-9)))
    x = np.interp(np.linspace(0.0, cum[-1], n + 1), cum, s)
    x[0], x[-1] = p, q
    return x


def _segmented_line(p: float, q: float, breaks: Sequence[float], hfun: Callable[[np.ndarray], np.ndarray],
                    snap: float) -> np.ndarray:
    """Like ``_line_nodes`` but through the breakpoints strictly inside (p, q) (those closer
    than ``snap`` to an end or to another break are dropped)."""
    pts = [p]
    for b in sorted(breaks):
        if p + snap < b < q - snap and b - pts[-1] > snap:
            pts.append(b)
    pts.append(q)
    parts = [_line_nodes(a, b, hfun) for a, b in zip(pts[:-1], pts[1:])]
    return np.concatenate([parts[0]] + [x[1:] for x in parts[1:]])


@dataclass(frozen=True)
class CrossSectionMesh:
    """Nodes, quadrilateral elements and boundary sets of the tunnel cross-section."""

    nodes: np.ndarray  # (nn, 2) x, z
    elems: np.ndarray  # (ne, 4)
    is_lining: np.ndarray  # (ne,) bool
    fixed_nodes: np.ndarray  # nodes on the sides and the bottom
    circle_nodes: np.ndarray  # nodes on the lining's outer circle


def cross_section_mesh(outer_radius_m: float, inner_radius_m: float, axis_depth_m: float,
                       interfaces: Sequence[float], width: float, depth: float, h: float,
                       with_lining: bool) -> CrossSectionMesh:
    """O-grid around the tunnel inside a square block of half size s, graded tensor grid outside.

    The box is ``width`` x ``depth`` (x from -width/2 to width/2, z from 0 down to depth), the
    tunnel axis at (0, ``axis_depth_m``); ``h`` is the element size at the lining,
    ``interfaces`` the layer depths the grid lines must include; ``with_lining`` adds ring
    elements between the inner and outer radius (else the opening ends at the outer circle).
    """
    a_o, a_i, zc = outer_radius_m, inner_radius_m, axis_depth_m
    s = min(2.0 * a_o, zc, depth - zc)
    n_side = max(4, int(math.ceil(2.0 * math.pi * a_o / (4.0 * h))))
    n_theta = 4 * n_side
    h_sq = 2.0 * s / n_side
    lg = a_o  # grading length: spacing grows as h_sq (1 + d / lg), capped at 4 h_sq

    def h_out(d: np.ndarray):
        return h_sq * np.minimum(1.0 + np.abs(d) / lg, 4.0)

    half = 0.5 * width
    left = _line_nodes(-half, -s, lambda x: h_out(-s - x))
    mid = np.linspace(-s, s, n_side + 1)
    xs = np.concatenate([left[:-1], mid, -left[::-1][1:]])
    top = _segmented_line(0.0, zc - s, interfaces, lambda z: h_out(zc - s - z), 0.3 * h_sq)
    bot = _segmented_line(zc + s, depth, interfaces, lambda z: h_out(z - zc - s), 0.3 * h_sq)
    zs = np.concatenate([top[:-1], zc + mid, bot[1:]])
    nx, nz = xs.size, zs.size
    i0x = left.size - 1  # index of x = -s
    i0z = top.size - 1  # index of z = zc - s
    inside = np.zeros((nz, nx), dtype=bool)
    inside[i0z + 1:i0z + n_side, i0x + 1:i0x + n_side] = True
    idx = -np.ones((nz, nx), dtype=np.int64)
    idx[~inside] = np.arange(np.count_nonzero(~inside))
    XX, ZZ = np.meshgrid(xs, zs)
    coords = [np.column_stack([XX[~inside], ZZ[~inside]])]
    n_count = coords[0].shape[0]
    # tensor-grid cells outside the square
    cell_in = np.zeros((nz - 1, nx - 1), dtype=bool)
    cell_in[i0z:i0z + n_side, i0x:i0x + n_side] = True
    iz, ix = np.nonzero(~cell_in)
    elems = [np.column_stack([idx[iz, ix], idx[iz, ix + 1], idx[iz + 1, ix + 1],
                              idx[iz + 1, ix]])]
    lining_flags = [np.zeros(iz.size, dtype=bool)]
    # square boundary, counter-clockwise in (x, zeta = z - zc) from the corner (s, -s)
    k = np.arange(n_theta)
    side, j = k // n_side, k % n_side
    f = j / n_side
    sq = np.zeros((n_theta, 2))
    sq[side == 0] = np.column_stack([np.full(np.sum(side == 0), s), -s + 2 * s * f[side == 0]])
    sq[side == 1] = np.column_stack([s - 2 * s * f[side == 1], np.full(np.sum(side == 1), s)])
    sq[side == 2] = np.column_stack([np.full(np.sum(side == 2), -s), s - 2 * s * f[side == 2]])
    sq[side == 3] = np.column_stack([-s + 2 * s * f[side == 3], np.full(np.sum(side == 3), -s)])
    jx = np.rint((sq[:, 0] + s) / h_sq).astype(np.int64) + i0x
    jz = np.rint((sq[:, 1] + s) / h_sq).astype(np.int64) + i0z
    sq_ids = idx[jz, jx]
    if np.any(sq_ids < 0):
        raise RuntimeError("O-grid / tensor-grid matching failed")
    phi = -0.25 * math.pi + 2.0 * math.pi * k / n_theta
    circ = a_o * np.column_stack([np.cos(phi), np.sin(phi)])
    # radial grading of the O-grid (along the mid-side ray of length s - a_o)
    L = s - a_o
    w = _line_nodes(0.0, L, lambda r: h + (h_sq - h) * r / L) / L
    levels: list[np.ndarray] = []
    if with_lining:
        n_lin = max(2, int(math.ceil((a_o - a_i) / h)))
        for r in a_i + (a_o - a_i) * np.arange(n_lin) / n_lin:
            coords.append(r * np.column_stack([np.cos(phi), np.sin(phi)]))
            levels.append(n_count + k)
            n_count += n_theta
    n_lin_levels = len(levels)
    for wi in w[:-1]:
        coords.append((1.0 - wi) * circ + wi * sq)
        levels.append(n_count + k)
        n_count += n_theta
    circle_nodes = levels[n_lin_levels]
    levels.append(sq_ids)
    kp = (k + 1) % n_theta
    for lev in range(len(levels) - 1):
        inner, outer = levels[lev], levels[lev + 1]
        elems.append(np.column_stack([inner[k], outer[k], outer[kp], inner[kp]]))
        lining_flags.append(np.full(n_theta, lev < n_lin_levels))
    nodes = np.concatenate(coords)
    nodes[idx.max() + 1:, 1] += zc  # O-grid nodes: zeta -> z
    elems_a = orient(nodes, np.concatenate(elems))
    tol = 1e-9 * max(width, depth)
    fixed = np.flatnonzero((np.abs(np.abs(nodes[:, 0]) - half) < tol)
                           | (np.abs(nodes[:, 1] - depth) < tol))
    return CrossSectionMesh(nodes, elems_a, np.concatenate(lining_flags), fixed, circle_nodes)

