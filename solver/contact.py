"""Wheel–rail contact kinematics and the Hertz law, written once (docs/model.md, 'Contact').

Every wheel is (wheelset w, side s = -1 left / +1 right), wheel index 2 w + side with side 0
left. It touches the rail at the point (0, s b, r0) of its wheelset (b half the distance between
the rolling circles, r0 the wheel radius). For small rotations that point moves by

* vertically       z_c = z_w + s b phi_w        (:func:`contact_z`)
* laterally        y_c = y_w - r0 phi_w         (:func:`contact_y`)
* longitudinally   x_c = r0 beta_w - s b psi_w  (:func:`contact_slip`; beta the spin
  perturbation, whose rate enters the longitudinal creepage)

and the wheelset's yaw psi_w enters the lateral creepage itself (:func:`contact_yaw`). The
contact forces act back through the transpose of these rows (virtual work,
:func:`add_wheel_forces`): the rail's load P pushes the wheel up (-P on z_w, -s b P on phi_w),
Q acts along y_c, F_x along x_c.

Normal contact (Hertz): P = (dz/G)^(3/2) for a compression dz > 0, zero otherwise (loss of
contact) (:func:`hertz_load`); the compression under a load P is G P^(2/3)
(:func:`hertz_compression`); the tangent stiffness dP/d(dz) = 3/2 dz^(1/2) / G^(3/2)
(:func:`hertz_tangent_stiffness`), which at the compression of a load P0 is
k_H = 3/2 P0^(1/3) / G (:func:`hertz_stiffness`, the linearisation of the fast evaluator and
of the stability limit).

The functions on a state are numba kernels over plain arrays (the time-stepping kernel calls
them per wheel and step); every matrix the model and the fast evaluator use is built from those
same functions by :func:`contact_rows` (each row evaluated on unit vectors: the rows are exact
copies of the coefficients the kernel applies), so the kinematics are defined here only. The
Hertz functions are plain functions of a float or an array, used as they are by the model and
the fast evaluator and compiled from the same source for the kernel (:data:`hertz_load_jit`).

Editing this module: numba's on-disk cache of a kernel does not see changes in the functions it
calls from another module, so after a change here delete ``solver/__pycache__/*.nbi`` and
``*.nbc`` (or touch solver/kernel.py) before running.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .config import jit
from .vehicle import N_WHEELSET_DOF, WS_ROLL, WS_SPIN, WS_Y, WS_YAW, WS_Z

#: side sign s of side index 0 (left) and 1 (right)
SIDE_SIGNS = (-1.0, 1.0)


@jit
def side_sign(side: int) -> float:
    """s = -1 for side 0 (left), +1 for side 1 (right)."""
    return -1.0 if side == 0 else 1.0


# --------------------------------------------------------------------------- kinematics
@jit
def contact_z(x: np.ndarray, ws_dof: np.ndarray, w: int, s: float, b: float) -> float:
    """Vertical position of the contact point of wheel (w, s): z_w + s b phi_w (x: the vehicle's
    displacements or velocities; ws_dof (n_ws, 5) the y, z, roll, yaw, spin DOF of each
    wheelset)."""
    return x[ws_dof[w, WS_Z]] + s * b * x[ws_dof[w, WS_ROLL]]


@jit
def contact_y(x: np.ndarray, ws_dof: np.ndarray, w: int, r0: float) -> float:
    """Lateral position of the contact point of wheelset w: y_w - r0 phi_w."""
    return x[ws_dof[w, WS_Y]] - r0 * x[ws_dof[w, WS_ROLL]]


@jit
def contact_slip(x: np.ndarray, ws_dof: np.ndarray, w: int, s: float, b: float, r0: float) -> float:
    """Longitudinal displacement of the contact point of wheel (w, s) relative to rolling:
    r0 beta_w - s b psi_w."""
    return r0 * x[ws_dof[w, WS_SPIN]] - s * b * x[ws_dof[w, WS_YAW]]


@jit
def contact_yaw(x: np.ndarray, ws_dof: np.ndarray, w: int) -> float:
    """Yaw angle psi_w of wheelset w (the lateral creepage's angle of attack)."""
    return x[ws_dof[w, WS_YAW]]


@jit
def add_wheel_forces(gen: np.ndarray, ws_dof: np.ndarray, w: int, s: float, b: float, r0: float, p: float, q: float,
                     fx: float) -> None:
    """gen += the generalised forces of wheel (w, s) carrying the rail's load ``p`` (upward on
    the wheel), lateral force ``q`` and longitudinal creep force ``fx``: the transpose of
    :func:`contact_z` (-p), :func:`contact_y` (q) and :func:`contact_slip` (fx)."""
    gen[ws_dof[w, WS_Y]] += q
    gen[ws_dof[w, WS_Z]] -= p
    gen[ws_dof[w, WS_ROLL]] += -r0 * q - s * b * p
    gen[ws_dof[w, WS_YAW]] += -s * b * fx
    gen[ws_dof[w, WS_SPIN]] += r0 * fx


# --------------------------------------------------------------------------- Hertz law
# Plain functions of a float or an array (numpy arithmetic, as the matrix builders need: numpy's
# vectorised pow and libm's differ in the last bit), each compiled once more for the kernels
# (``*_jit``, the same source).
def hertz_load(dz: np.ndarray | float, G: float) -> np.ndarray | float:
    """Normal load (N) at compression dz (m): (dz/G)^(3/2) for dz > 0, else 0 (contact lost)."""
    return (np.maximum(dz, 0.0) / G) ** 1.5


def hertz_compression(P: np.ndarray | float, G: float) -> np.ndarray | float:
    """Compression (m) under the load P (N): G P^(2/3) (the inverse of :func:`hertz_load`)."""
    return G * P ** (2.0 / 3.0)


def hertz_tangent_stiffness(dz: np.ndarray | float, G: float) -> np.ndarray | float:
    """dP/d(dz) (N/m) at compression dz > 0: 3/2 dz^(1/2) / G^(3/2)."""
    return 1.5 * np.sqrt(dz) / G ** 1.5


def hertz_stiffness(P: np.ndarray | float, G: float) -> np.ndarray | float:
    """Linearised contact stiffness (N/m) at the load P: k_H = 3/2 P^(1/3) / G (the tangent
    stiffness at the compression G P^(2/3))."""
    return 1.5 * P ** (1.0 / 3.0) / G


#: :func:`hertz_load` compiled for the kernels
hertz_load_jit = jit(hertz_load)


# --------------------------------------------------------------------------- matrices
class ContactRows(NamedTuple):
    """Rows (2 n_ws, n_dof) on the vehicle DOFs, wheel index 2 w + side: ``z`` the contact
    point's vertical position, ``y`` its lateral position, ``slip`` its longitudinal
    displacement, ``yaw`` the wheelset yaw; ``sides`` (2 n_ws,) the sign s of each wheel."""

    z: np.ndarray
    y: np.ndarray
    slip: np.ndarray
    yaw: np.ndarray
    sides: np.ndarray


def contact_rows(ws_dof: np.ndarray, n_dof: int, b: float, r0: float) -> ContactRows:
    """The kinematic rows of every wheel, each entry the kernel's own function
    (:func:`contact_z`, :func:`contact_y`, :func:`contact_slip`, :func:`contact_yaw`)
    evaluated on a unit vector of one of its wheelset's DOFs (the functions are linear)."""
    ws_dof = np.ascontiguousarray(ws_dof, dtype=np.int64)
    if ws_dof.ndim != 2 or ws_dof.shape[1] != N_WHEELSET_DOF:
        raise ValueError(f"ws_dof has shape {ws_dof.shape}: must be (n_ws, {N_WHEELSET_DOF})")
    n_ws = ws_dof.shape[0]
    b, r0 = float(b), float(r0)
    rows = [np.zeros((2 * n_ws, n_dof)) for _ in range(4)]
    z, y, slip, yaw = rows
    e = np.zeros(n_dof)
    for w in range(n_ws):
        for j in ws_dof[w]:
            e[j] = 1.0
            for side in range(2):
                s = side_sign(side)
                k = 2 * w + side
                z[k, j] = contact_z(e, ws_dof, w, s, b)
                y[k, j] = contact_y(e, ws_dof, w, r0)
                slip[k, j] = contact_slip(e, ws_dof, w, s, b, r0)
                yaw[k, j] = contact_yaw(e, ws_dof, w)
            e[j] = 0.0
    sides = np.tile(np.array(SIDE_SIGNS), n_ws)
    return ContactRows(z=z, y=y, slip=slip, yaw=yaw, sides=sides)


def vertical_contact_rows(ws_dof: np.ndarray, n_dof: int, b: float) -> np.ndarray:
    """The rows z_w + s b phi_w alone (2 n_ws, n_dof), see :func:`contact_rows`."""
    return contact_rows(ws_dof, n_dof, b, 0.0).z
