"""Vehicle model: car body, two bogies, four wheelsets per car; M, C, K of M X'' + C X' + K X = F.

Degrees of freedom (35 per car), axes x forward, y right, z down (right-handed):

* car body and each bogie (5 each): lateral y, vertical z, roll phi (about x), pitch beta
  (about y), yaw psi (about z);
* each wheelset (5): lateral y, vertical z, roll phi, yaw psi, and a spin perturbation beta
  (rotation about the axle on top of the nominal rolling speed v/r0; it enters only through
  the longitudinal creepage).

A suspension element joins a point of body A and the same point of body B. For small
rotations theta = (phi, beta, psi), a point at r = (rx, ry, rz) from a body's centre of gravity
moves by u = (beta rz - psi ry, y + psi rx - phi rz, z + phi ry - beta rx). With T_d the row
that maps X to the relative displacement in direction d, the element adds k_d T_d^T T_d to K
and c_d T_d^T T_d to C (energy method), which gives every coupling of the published matrices.
M is diagonal (axes through the centres of gravity). Cars are independent blocks.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.linalg import eigh

from .params import GRAVITY_M_S2, VehicleParams

#: DOF of the car body and of each bogie frame (y, z, roll, pitch, yaw) and of each wheelset
#: (y, z, roll, yaw, spin); wheelsets per car
N_BODY_DOF = 5
N_WHEELSET_DOF = 5
N_WHEELSETS_PER_CAR = 4
#: first DOF of the car body, the front and the rear bogie frame and the front wheelset inside
#: a car's block; the car's block size (35)
BODY, BOGIE_1, BOGIE_2 = 0, N_BODY_DOF, 2 * N_BODY_DOF
WHEELSET_1 = 3 * N_BODY_DOF
DOF_PER_CAR = WHEELSET_1 + N_WHEELSETS_PER_CAR * N_WHEELSET_DOF
# offsets of the 5 DOF inside a body block
Y, Z, ROLL, PITCH, YAW = 0, 1, 2, 3, 4
# wheelset blocks: y, z, roll, yaw, spin
WS_Y, WS_Z, WS_ROLL, WS_YAW, WS_SPIN = 0, 1, 2, 3, 4
VERTICAL_BODY_DOFS = (Z, ROLL, PITCH)
DOF_NAMES_BODY = ("y", "z", "roll", "pitch", "yaw")
DOF_NAMES_WHEELSET = ("y", "z", "roll", "yaw", "spin")


def wheelset_start(car: int, w: int) -> int:
    """Index of the first DOF of wheelset ``w`` (0..3, front first) of car ``car``."""
    return car * DOF_PER_CAR + WHEELSET_1 + N_WHEELSET_DOF * w


def dof_names(n_cars: int = 1) -> list[str]:
    """Human-readable names of every vehicle DOF, e.g. ``car0.body.z``, ``car0.ws2.spin``."""
    names = []
    for c in range(n_cars):
        for part in ("body", "bogie1", "bogie2"):
            names += [f"car{c}.{part}.{n}" for n in DOF_NAMES_BODY]
        for w in range(N_WHEELSETS_PER_CAR):
            names += [f"car{c}.ws{w + 1}.{n}" for n in DOF_NAMES_WHEELSET]
    return names


def _point_rows(n: int, start: int, r: tuple[float, float, float], wheelset: bool) -> np.ndarray:
    """3 x n matrix mapping X to the (x, y, z) displacement of point r of the body at ``start``."""
    rx, ry, rz = r
    t = np.zeros((3, n))
    if wheelset:
        iy, iz, iphi, ipsi, ibeta = (start + WS_Y, start + WS_Z, start + WS_ROLL,
                                     start + WS_YAW, start + WS_SPIN)
    else:
        iy, iz, iphi, ibeta, ipsi = start + Y, start + Z, start + ROLL, start + PITCH, start + YAW
    # ux = beta rz - psi ry
    t[0, ibeta] += rz
    t[0, ipsi] += -ry
    # uy = y + psi rx - phi rz
    t[1, iy] += 1.0
    t[1, ipsi] += rx
    t[1, iphi] += -rz
    # uz = z + phi ry - beta rx
    t[2, iz] += 1.0
    t[2, iphi] += ry
    t[2, ibeta] += -rx
    return t


@dataclass(frozen=True)
class VehicleMatrices:
    """Assembled vehicle: mass (diagonal), damping, stiffness, gravity load, wheel geometry.

    ``wheelset_x_m[i]``: longitudinal position of wheelset i relative to the front wheelset
    (0, -2 d1, -2 d2, -2 d2 - 2 d1, ..., minus car spacing for following cars).
    """

    mass: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray
    gravity_force: np.ndarray
    wheelset_x_m: np.ndarray
    wheelset_dof: np.ndarray  # (n_ws, 5) indices of y, z, roll, yaw, spin (columns WS_*)
    n_cars: int

    @property
    def n_dof(self) -> int:
        return self.mass.shape[0]


def assemble_vehicle(p: VehicleParams) -> VehicleMatrices:
    """Build M, C, K for ``p.n_cars`` cars (block diagonal), gravity load and wheel geometry."""
    n = DOF_PER_CAR * p.n_cars
    m = np.zeros(n)
    k = np.zeros((n, n))
    c = np.zeros((n, n))
    fg = np.zeros(n)
    d1, d2 = p.half_wheelbase_m, p.half_bogie_distance_m
    ws_x = []
    ws_dof = []

    def add(tA: np.ndarray | None, tB: np.ndarray, kd: tuple, cd: tuple) -> None:
        t = tB if tA is None else tB - tA
        for d in range(3):
            if kd[d]:
                k[:] += kd[d] * np.outer(t[d], t[d])
            if cd[d]:
                c[:] += cd[d] * np.outer(t[d], t[d])

    kp = (p.primary_kx_N_m, p.primary_ky_N_m, p.primary_kz_N_m)
    cp = (p.primary_cx_Ns_m, p.primary_cy_Ns_m, p.primary_cz_Ns_m)
    ks = (p.secondary_kx_N_m, p.secondary_ky_N_m, p.secondary_kz_N_m)
    cs = (p.secondary_cx_Ns_m, p.secondary_cy_Ns_m, p.secondary_cz_Ns_m)
    for car in range(p.n_cars):
        o = car * DOF_PER_CAR
        body = (p.car_body_mass_kg, p.car_body_roll_inertia_kgm2, p.car_body_pitch_inertia_kgm2,
                p.car_body_yaw_inertia_kgm2)
        bogie = (p.bogie_mass_kg, p.bogie_roll_inertia_kgm2, p.bogie_pitch_inertia_kgm2,
                 p.bogie_yaw_inertia_kgm2)
        for start, (mass, jx, jy, jz) in ((o + BODY, body), (o + BOGIE_1, bogie), (o + BOGIE_2, bogie)):
            m[start + Y] = m[start + Z] = mass
            m[start + ROLL], m[start + PITCH], m[start + YAW] = jx, jy, jz
            fg[start + Z] = mass * GRAVITY_M_S2
        for w in range(N_WHEELSETS_PER_CAR):
            s = wheelset_start(car, w)
            m[s + WS_Y] = m[s + WS_Z] = p.wheelset_mass_kg
            m[s + WS_ROLL] = p.wheelset_roll_inertia_kgm2
            m[s + WS_YAW] = p.wheelset_yaw_inertia_kgm2
            m[s + WS_SPIN] = p.wheelset_spin_inertia_kgm2
            fg[s + WS_Z] = p.wheelset_mass_kg * GRAVITY_M_S2
        # secondary suspension: body <-> bogie j at x = +-d2, y = +-ds
        for j, (bstart, xb) in enumerate(((o + BOGIE_1, d2), (o + BOGIE_2, -d2))):
            for side in (-1.0, 1.0):
                ry = side * p.secondary_half_span_m
                tA = _point_rows(n, o + BODY, (xb, ry, p.h_body_secondary_m), False)
                tB = _point_rows(n, bstart, (0.0, ry, -p.h_bogie_secondary_m), False)
                add(tA, tB, ks, cs)
            # primary suspension: bogie <-> wheelsets at +-d1
            for i, xw in enumerate((d1, -d1)):
                w = 2 * j + i
                s = wheelset_start(car, w)
                for side in (-1.0, 1.0):
                    ry = side * p.primary_half_span_m
                    tA = _point_rows(n, bstart, (xw, ry, p.h_bogie_primary_m), False)
                    tB = _point_rows(n, s, (0.0, ry, 0.0), True)
                    add(tA, tB, kp, cp)
                x_front = -car * p.car_length_m
                ws_x.append(x_front + xb + xw)
                ws_dof.append([s + q for q in (WS_Y, WS_Z, WS_ROLL, WS_YAW, WS_SPIN)])
    # positions relative to the front wheelset of the first car
    ws_x_arr = np.array(ws_x) - ws_x[0]
    return VehicleMatrices(mass=m, damping=c, stiffness=k, gravity_force=fg,
                           wheelset_x_m=ws_x_arr, wheelset_dof=np.array(ws_dof, dtype=np.int64),
                           n_cars=p.n_cars)


def vertical_frequencies_fixed_wheels(p: VehicleParams) -> dict[str, float]:
    """Natural frequencies (Hz) of body bounce/pitch and bogie bounce/pitch with wheelsets held.

    Solves the generalised eigenproblem K u = w^2 M u restricted to the vertical-plane DOFs
    (z, pitch) of car body and bogies; modes are labelled by their dominant DOF.
    """
    vm = assemble_vehicle(dataclasses.replace(p, n_cars=1))
    idx = [BODY + Z, BODY + PITCH, BOGIE_1 + Z, BOGIE_1 + PITCH, BOGIE_2 + Z, BOGIE_2 + PITCH]
    kk = vm.stiffness[np.ix_(idx, idx)]
    mm = np.diag(vm.mass[idx])
    w2, vecs = eigh(kk, mm)
    out: dict[str, float] = {}
    labels = ["body_bounce", "body_pitch", "bogie_bounce", "bogie_pitch",
              "bogie_bounce", "bogie_pitch"]
    for i in range(len(w2)):
        f = float(np.sqrt(max(w2[i], 0.0)) / (2 * np.pi))
        energy = vecs[:, i] ** 2 * np.diag(mm)
        dom = int(np.argmax(energy))
        # bogie modes come in pairs (in phase/anti-phase); keep the lower one
        key = labels[dom]
        if key not in out:
            out[key] = f
    return out
