"""2-D plane-strain finite elements: QM6 quadrilaterals, assembly, constraints, eigenmodes.

The element library behind the tunnel's soil support (:func:`solver.tunnel.soil_support`, mesh
by :mod:`solver.tunnel_mesh`):

* elements: 4-node quadrilaterals with Wilson-Taylor incompatible modes (QM6, 2x2 Gauss,
  statically condensed), plane strain; material (E, nu, density) given at each Gauss point, so
  layer interfaces crossing an element are integrated approximately; lumped (row-sum) mass
  (:func:`element_matrices`, :func:`assemble`);
* constraints: fixed nodes dropped and tied nodes following one rigid body (translation +
  rotation about a centre), as a reduction map from reduced to full dofs (:func:`reduction`);
* eigenmodes: the mode with the largest share of a load's static compliance among the lowest
  modes of ``K phi = omega^2 M phi`` (shift-invert ``eigsh``, :func:`dominant_mode`).

Nodes are (x, z) pairs, dofs ordered x0, z0, x1, z1, ...; element nodes counter-clockwise in
(x, z) (:func:`orient`). SI units.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["assemble", "dominant_mode", "element_matrices", "gauss_points", "orient",
           "reduction"]

_GA = 1.0 / math.sqrt(3.0)
_GXI = np.array([-_GA, _GA, _GA, -_GA])
_GETA = np.array([-_GA, -_GA, _GA, _GA])


def _shape(xi: float, eta: float) -> np.ndarray:
    return 0.25 * np.array([(1 - xi) * (1 - eta), (1 + xi) * (1 - eta),
                            (1 + xi) * (1 + eta), (1 - xi) * (1 + eta)])


def _dshape(xi: float, eta: float) -> np.ndarray:
    return 0.25 * np.array([[-(1 - eta), (1 - eta), (1 + eta), -(1 + eta)],
                            [-(1 - xi), -(1 + xi), (1 + xi), (1 - xi)]])


_N_G = np.stack([_shape(x, e) for x, e in zip(_GXI, _GETA)])  # (gauss, node)
_DN_G = np.stack([_dshape(x, e) for x, e in zip(_GXI, _GETA)])  # (gauss, 2, node)
_DN_0 = _dshape(0.0, 0.0)


def gauss_points(X: np.ndarray) -> np.ndarray:
    """Physical Gauss-point coordinates (ne, 4, 2) of elements X (ne, 4, 2)."""
    return np.einsum("gn,enb->egb", _N_G, X)


def _strain_matrix(d: np.ndarray, ncol: int) -> np.ndarray:
    """B (ne, 3, 2*ncol) from shape-function derivatives d (ne, 2, ncol) (rows d/dx, d/dz)."""
    B = np.zeros((d.shape[0], 3, 2 * ncol))
    B[:, 0, 0::2] = d[:, 0]
    B[:, 1, 1::2] = d[:, 1]
    B[:, 2, 0::2] = d[:, 1]
    B[:, 2, 1::2] = d[:, 0]
    return B


def element_matrices(X: np.ndarray, E: np.ndarray, nu: np.ndarray, rho: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """QM6 stiffness (ne, 8, 8) and row-sum lumped nodal masses (ne, 4).

    K_e = int B^T D B dA with incompatible modes (1 - xi^2), (1 - eta^2) condensed out:
    K = K_cc - K_ci K_ii^-1 K_ic; their derivatives use the centre Jacobian scaled by
    det J0 / det J (Taylor-Beresford-Wilson) so the element passes the patch test.
    D is the plane-strain elasticity matrix of E, nu at each Gauss point.
    """
    ne = X.shape[0]
    J0 = np.einsum("an,enb->eab", _DN_0, X)
    det0 = J0[:, 0, 0] * J0[:, 1, 1] - J0[:, 0, 1] * J0[:, 1, 0]
    inv0 = np.linalg.inv(J0)
    Kcc = np.zeros((ne, 8, 8))
    Kci = np.zeros((ne, 8, 4))
    Kii = np.zeros((ne, 4, 4))
    me = np.zeros((ne, 4))
    for g in range(4):
        J = np.einsum("an,enb->eab", _DN_G[g], X)
        det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
        if np.any(det <= 0.0):
            raise RuntimeError("finite-element mesh has a degenerate or inverted element")
        inv = np.linalg.inv(J)
        B = _strain_matrix(np.einsum("eab,bn->ean", inv, _DN_G[g]), 4)
        dp_nat = np.array([[-2.0 * _GXI[g], 0.0], [0.0, -2.0 * _GETA[g]]])
        dp = np.einsum("eab,bm->eam", inv0, dp_nat) * (det0 / det)[:, None, None]
        Bi = _strain_matrix(dp, 2)
        e, v = E[:, g], nu[:, g]
        c = e / ((1.0 + v) * (1.0 - 2.0 * v))
        D = np.zeros((ne, 3, 3))
        D[:, 0, 0] = D[:, 1, 1] = c * (1.0 - v)
        D[:, 0, 1] = D[:, 1, 0] = c * v
        D[:, 2, 2] = c * (1.0 - 2.0 * v) / 2.0
        DB = np.einsum("eij,ejk->eik", D, B) * det[:, None, None]
        DBi = np.einsum("eij,ejk->eik", D, Bi) * det[:, None, None]
        Kcc += np.einsum("eji,ejk->eik", B, DB)
        Kci += np.einsum("eji,ejk->eik", B, DBi)
        Kii += np.einsum("eji,ejk->eik", Bi, DBi)
        me += (rho[:, g] * det)[:, None] * _N_G[g][None, :]
    Ke = Kcc - np.einsum("eij,ejk->eik", Kci, np.linalg.solve(Kii, np.transpose(Kci, (0, 2, 1))))
    return Ke, me


def assemble(nodes: np.ndarray, elems: np.ndarray, E: np.ndarray, nu: np.ndarray,
              rho: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """Global stiffness (2 nn x 2 nn, dof order x0, z0, x1, ...), nodal lumped masses (nn) and
    element nodal masses (ne, 4)."""
    nn = nodes.shape[0]
    Ke, me = element_matrices(nodes[elems], E, nu, rho)
    dofs = np.empty((elems.shape[0], 8), dtype=np.int64)
    dofs[:, 0::2] = 2 * elems
    dofs[:, 1::2] = 2 * elems + 1
    rows = np.repeat(dofs, 8, axis=1).ravel()
    cols = np.tile(dofs, (1, 8)).ravel()
    K = sp.csr_matrix((Ke.ravel(), (rows, cols)), shape=(2 * nn, 2 * nn))
    K = ((K + K.T) * 0.5).tocsr()
    m = np.bincount(elems.ravel(), me.ravel(), minlength=nn)
    return K, m, me


def orient(nodes: np.ndarray, elems: np.ndarray) -> np.ndarray:
    """Reorder element nodes to positive (counter-clockwise in x, z) orientation."""
    P = nodes[elems]
    x, y = P[..., 0], P[..., 1]
    area2 = np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1)
    out = elems.copy()
    neg = area2 < 0
    out[neg] = out[neg][:, [0, 3, 2, 1]]
    return out


def reduction(nn: int, fixed_nodes: np.ndarray, tied_nodes: np.ndarray | None,
               nodes: np.ndarray, centre: tuple[float, float]) -> tuple[sp.csr_matrix, int]:
    """Map T (2 nn x n_red) from reduced to full dofs: fixed nodes dropped; tied nodes follow a
    rigid body (u_x = U_x - theta (z - z_c), u_z = U_z + theta (x - x_c)) whose three dofs are the
    last three reduced dofs. Returns (T, index of the first master dof or -1)."""
    status = np.zeros(nn, dtype=np.int8)  # 0 free, 1 fixed, 2 tied
    status[fixed_nodes] = 1
    if tied_nodes is not None:
        if np.any(status[tied_nodes] == 1):
            raise RuntimeError("tied nodes must not be fixed")
        status[tied_nodes] = 2
    free_nodes = np.flatnonzero(status == 0)
    n_free = 2 * free_nodes.size
    rows = [2 * free_nodes, 2 * free_nodes + 1]
    cols = [np.arange(0, n_free, 2), np.arange(1, n_free, 2)]
    vals = [np.ones(free_nodes.size), np.ones(free_nodes.size)]
    master = -1
    n_red = n_free
    if tied_nodes is not None:
        master = n_free
        n_red = n_free + 3
        t = np.asarray(tied_nodes)
        dx = nodes[t, 0] - centre[0]
        dz = nodes[t, 1] - centre[1]
        one = np.ones(t.size)
        rows += [2 * t, 2 * t, 2 * t + 1, 2 * t + 1]
        cols += [np.full(t.size, master), np.full(t.size, master + 2),
                 np.full(t.size, master + 1), np.full(t.size, master + 2)]
        vals += [one, -dz, one, dx]
    T = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(2 * nn, n_red))
    return T, master


def dominant_mode(lu: spla.SuperLU, K: sp.csr_matrix, M: sp.csr_matrix, loads: list[np.ndarray],
                   n_modes: int) -> list[tuple[float, float]]:
    """For each load distribution g: (omega, share) of the eigenmode with the largest static
    compliance contribution c_i = (g^T phi_i)^2 / omega_i^2 (phi_i M-normalised) among the
    ``n_modes`` lowest; share = c_i / (g^T K^-1 g)."""
    n = K.shape[0]
    op = spla.LinearOperator((n, n), matvec=lu.solve, dtype=float)
    rng = np.random.default_rng(12345)
    lam, phi = spla.eigsh(K, k=n_modes, M=M, sigma=0.0, which="LM", OPinv=op,
                          v0=rng.standard_normal(n), tol=1e-10)
    mnorm = np.sqrt(np.einsum("ij,ij->j", phi, M @ phi))
    phi = phi / mnorm
    out = []
    for g in loads:
        comp = float(g @ lu.solve(g))
        c = (g @ phi) ** 2 / lam
        i = int(np.argmax(c))
        out.append((math.sqrt(lam[i]), float(c[i] / comp)))
    return out

