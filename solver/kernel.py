"""Time-stepping kernel (numba): vehicle + modal track + wheel–rail contact, Zhai's method.

Zhai's explicit two-step method (docs/model.md, 'Time integration'), psi = phi = 1/2 (psi = phi = 0 on the first
step), written once in :func:`zhai_step` and used for every state group (vehicle, vertical,
lateral and torsional track modes) and by the test-only kernels (tests/reference/kernels.py):

    X_{n+1} = X_n + V_n dt + (1/2 + psi) A_n dt^2 - psi A_{n-1} dt^2
    V_{n+1} = V_n + (1 + phi) A_n dt - phi A_{n-1} dt

Contact at each wheel (side s = -1 left, +1 right; contact point (0, s b, r0) of the wheelset;
kinematics and Hertz law from :mod:`solver.contact`, shared with the model and the fast
evaluator):

* normal: dz = z_w + s b phi_w - z_rail - eta_z, P = (dz/G)^(3/2) for dz > 0 else 0 (Hertz,
  loss of contact allowed);
* tangential: creepages of a conical wheel with equivalent conicity lambda,
  xi_x = -s lambda y_rel / r0 + (r0 beta_w' - s b psi_w') / v,
  xi_y = (y_c' - v eta_y') / v - psi_w, xi_sp = -psi_w'/v + s lambda / r0;
  (the rail head's own lateral velocity is left out of xi_y: as a creep damper f22/v on the
  few-kg modal point mass of the rail head it would need dt < 1e-5 s; the rail's lateral
  displacement does enter the rolling radius and the flange clearance, and Q loads the rail);
  Kalker linear forces F_x = -f11 xi_x, F_y = -f22 xi_y - f23 xi_sp (coefficients scaled by
  the load), saturated by Shen–Hedrick–Elkins: eps = |F|/(mu P),
  |F|' = mu P (eps - eps^2/3 + eps^3/27) for eps < 3, mu P beyond; the spin creep moment
  (f23 xi_y - f33 xi_sp on the wheelset's yaw) is not modelled;
* lateral force on the wheel Q = F_y - s P tan(lambda) (normal-force component of the coned
  tread, pointing to the track centre) + flange spring beyond the clearance.

Interface: :func:`simulate_kernel` takes seven groups, each a namedtuple of plain arrays and
scalars (numba types them as heterogeneous tuples): :class:`VehicleArrays`, the contact vector
``cpar`` (indices ``C_*``), :class:`TrackArrays`, :class:`ExcitationArrays`,
:class:`RunControl`, :class:`KernelState` (in/out) and :class:`Recorder` (outputs). Build them
with :func:`pack` (which checks and converts every field: arrays C-contiguous of the declared
dtype and rank, scalars to float/int/bool, so that one compiled specialisation serves every
call). Inside, the groups are unpacked once and the per-step helpers take plain arrays: a
helper taking whole groups would pass (and reference-count) every member on every step.
Status codes: 0 ok, 1 non-finite or runaway state (divergence: |x| >= 10 m or rad,
|v| >= 100 m/s).
"""

from __future__ import annotations

from collections import namedtuple
from typing import Any, TypeVar

import numpy as np

from .config import jit
from .contact import add_wheel_forces, contact_slip, contact_y, contact_yaw, contact_z, hertz_load_jit, side_sign
from .vehicle import PITCH, ROLL, Y, Z

_T = TypeVar("_T")

# indices into the contact parameter vector ``cpar``
C_G, C_R0, C_B, C_LAMBDA, C_MU, C_F11, C_F22, C_F23, C_PREF, C_CLEAR, C_KFL, C_HRAIL = range(12)
N_CPAR = 12

# runaway bounds of the divergence check (m or rad; m/s or rad/s)
DIVERGENCE_DISPLACEMENT = 10.0
DIVERGENCE_VELOCITY = 100.0

# columns of the recorded body signals (per car)
REC_ACC_FRONT, REC_ACC_CENTRE, REC_ROLL_ACC, REC_LAT_ACC, REC_ACC_REAR = range(5)
N_REC_BODY = 5

# entries of Recorder.counts (wheel-steps: one per wheel and time step)
COUNT_NO_CONTACT, COUNT_CREEP_SATURATED = range(2)
N_COUNTS = 2

#: Zhai's parameters after the first step (docs/model.md, 'Time integration'); the first step uses 0, 0.
ZHAI_PSI = 0.5
ZHAI_PHI = 0.5

# --------------------------------------------------------------------------- argument groups
#: Vehicle (n_v DOF, n_ws wheelsets, n_cars cars): 1/M (n_v,); K and C in CSR form (indptr,
#: indices, data); gravity load (n_v,); ``active`` (n_v,) bool, False freezes a DOF (zero
#: acceleration); ``ws_dof`` (n_ws, 5) the y, z, roll, yaw, spin DOF of each wheelset;
#: ``ws_x`` (n_ws,) wheelset positions relative to the front one (m); ``body_start``
#: (n_cars,) first DOF of each car body; ``d2`` half bogie distance (m, for the recorded
#: accelerations above the bogies).
VehicleArrays = namedtuple("VehicleArrays", (
    "minv", "k_indptr", "k_indices", "k_data", "c_indptr", "c_indices", "c_data", "f_grav",
    "active", "ws_dof", "ws_x", "body_start", "d2"))

#: Modal track (n_m modes, nz vertical layers, layers 0 and 1 the left and right rail):
#: ``basis`` 0 periodic ring / 1 sine, ``length`` (m), ``n_harm``; per unit length kz, cz
#: (n_m, nz, nz), 1/mz (nz,); ``dyn`` (n_m, nz) bool (False: quasi-static layer, q_S =
#: smap q_D with ``smap`` (n_m, nz, nz)); lateral ky, cy (n_m, 2), 1/my (2,); torsion kt, ct
#: (n_m, 2), 1/mt (2,).
TrackArrays = namedtuple("TrackArrays", (
    "basis", "length", "n_harm", "kz", "cz", "mz_inv", "dyn", "smap", "ky", "cy", "my_inv",
    "kt", "ct", "mt_inv"))

#: Excitation on an even grid x0 + dx i (m): vertical left/right, lateral left/right (m).
ExcitationArrays = namedtuple("ExcitationArrays", (
    "x0", "dx", "eta_zl", "eta_zr", "eta_yl", "eta_yr"))

#: Run control: speed (m/s), dt (s), number of steps, front-wheelset position at t = 0 (m),
#: record every n-th step, ``flexible`` (False: rigid track), ``lateral`` (False: vertical
#: plane only), ``track_offset`` (m: line position x sits at track position x - offset on a
#: sine-basis track).
RunControl = namedtuple("RunControl", (
    "speed", "dt", "n_steps", "x_front0", "record_every", "flexible", "lateral",
    "track_offset"))

#: State (in/out): vehicle displacements and velocities (n_v,), vertical modal coordinates and
#: rates (n_m, nz), lateral and torsional ones (n_m, 2).
KernelState = namedtuple("KernelState", ("xv", "vv", "qz", "vqz", "qy", "vqy", "qt", "vqt"))

#: Outputs, one row per recorded step: time t (n_rec,), front-wheelset position x (n_rec,),
#: car-body signals body (n_rec, n_cars, 5: columns REC_*), wheel loads P and lateral forces Q
#: (n_rec, n_ws, 2), excitation under the front wheelset eta (n_rec, 4: vertical L/R, lateral
#: L/R), rail deflection under it zrail (n_rec, 2); ``counts`` (N_COUNTS,) int64 wheel-steps
#: without contact (P = 0) and with saturated creep (eps >= 3), accumulated (not reset).
Recorder = namedtuple("Recorder", ("t", "x", "body", "P", "Q", "eta", "zrail", "counts"))

_F8, _I8, _B1 = np.float64, np.int64, np.bool_
#: field -> float / int / bool (scalars) or (dtype, ndim) (arrays) of every group
FIELD_TYPES: dict[type, dict[str, Any]] = {
    VehicleArrays: dict(minv=(_F8, 1), k_indptr=(_I8, 1), k_indices=(_I8, 1), k_data=(_F8, 1),
                        c_indptr=(_I8, 1), c_indices=(_I8, 1), c_data=(_F8, 1),
                        f_grav=(_F8, 1), active=(_B1, 1), ws_dof=(_I8, 2), ws_x=(_F8, 1),
                        body_start=(_I8, 1), d2=float),
    TrackArrays: dict(basis=int, length=float, n_harm=int, kz=(_F8, 3), cz=(_F8, 3),
                      mz_inv=(_F8, 1), dyn=(_B1, 2), smap=(_F8, 3), ky=(_F8, 2), cy=(_F8, 2),
                      my_inv=(_F8, 1), kt=(_F8, 2), ct=(_F8, 2), mt_inv=(_F8, 1)),
    ExcitationArrays: dict(x0=float, dx=float, eta_zl=(_F8, 1), eta_zr=(_F8, 1),
                           eta_yl=(_F8, 1), eta_yr=(_F8, 1)),
    RunControl: dict(speed=float, dt=float, n_steps=int, x_front0=float, record_every=int,
                     flexible=bool, lateral=bool, track_offset=float),
    KernelState: dict(xv=(_F8, 1), vv=(_F8, 1), qz=(_F8, 2), vqz=(_F8, 2), qy=(_F8, 2),
                      vqy=(_F8, 2), qt=(_F8, 2), vqt=(_F8, 2)),
    Recorder: dict(t=(_F8, 1), x=(_F8, 1), body=(_F8, 3), P=(_F8, 3), Q=(_F8, 3),
                   eta=(_F8, 2), zrail=(_F8, 2), counts=(_I8, 1)),
}
#: groups the kernel writes into: their arrays are used as given, never copied
IN_OUT = (KernelState, Recorder)


def pack(cls: type[_T], **values: Any) -> _T:
    """A ``cls`` group (one of FIELD_TYPES) from keyword values, each checked and converted:
    scalars to float/int/bool, arrays to C-contiguous arrays of the declared dtype and rank
    (copied if needed; for the in/out groups KernelState and Recorder an array that would need
    a copy raises ValueError, since the kernel's writes would be lost)."""
    spec = FIELD_TYPES[cls]
    missing = sorted(set(spec) - set(values))
    extra = sorted(set(values) - set(spec))
    if missing or extra:
        raise ValueError(f"{cls.__name__}: missing field(s) {missing}, unknown field(s) {extra}")
    out = {}
    for name, kind in spec.items():
        v = values[name]
        where = f"{cls.__name__}.{name}"
        if kind in (float, int, bool):
            out[name] = kind(v)
            continue
        dtype, ndim = kind
        if cls in IN_OUT:
            if not (isinstance(v, np.ndarray) and v.dtype == dtype and v.ndim == ndim
                    and v.flags.c_contiguous and v.flags.writeable):
                raise ValueError(f"{where} must be a writeable C-contiguous {np.dtype(dtype)} "
                                 f"array of rank {ndim} (the kernel writes into it)")
            out[name] = v
            continue
        a = np.ascontiguousarray(v, dtype=dtype)
        if a.ndim != ndim:
            raise ValueError(f"{where} has shape {a.shape}: must be of rank {ndim}")
        out[name] = a
    return cls(**out)


# --------------------------------------------------------------------------- building blocks
@jit
def zhai_step(x: np.ndarray, v: np.ndarray, a: np.ndarray, a_prev: np.ndarray, dt: float, psi: float,
              phi: float) -> None:
    """One step of Zhai's method on flat arrays: x, v advanced in place from the accelerations
    a (of this step) and a_prev (of the previous one), then a_prev = a."""
    dt2 = dt * dt
    for i in range(x.shape[0]):
        x[i] += v[i] * dt + (0.5 + psi) * a[i] * dt2 - psi * a_prev[i] * dt2
        v[i] += (1.0 + phi) * a[i] * dt - phi * a_prev[i] * dt
        a_prev[i] = a[i]


@jit
def zhai_parameters(step: int) -> tuple[float, float]:
    """(psi, phi) of step ``step``: 0, 0 on the first (a single-step start), 1/2, 1/2 after."""
    if step == 0:
        return 0.0, 0.0
    return ZHAI_PSI, ZHAI_PHI


@jit
def shapes_at(basis: int, length: float, n_harm: int, x: float, out: np.ndarray) -> None:
    """phi_a(x) for every mode by the recurrence cos((k+1)t) = cos kt cos t - sin kt sin t."""
    if basis == 0:
        t = 2.0 * np.pi * x / length
        c1 = np.cos(t)
        s1 = np.sin(t)
        out[0] = 0.7071067811865476
        ck = c1
        sk = s1
        for k in range(n_harm):
            out[2 * k + 1] = ck
            out[2 * k + 2] = sk
            cn = ck * c1 - sk * s1
            sk = sk * c1 + ck * s1
            ck = cn
    else:
        t = np.pi * x / length
        c1 = np.cos(t)
        s1 = np.sin(t)
        ck = c1
        sk = s1
        for k in range(n_harm):
            out[k] = sk
            cn = ck * c1 - sk * s1
            sk = sk * c1 + ck * s1
            ck = cn


@jit
def interp_profile(arr: np.ndarray, x0: float, dx: float, x: float) -> tuple[float, float]:
    """Linear interpolation of an evenly sampled profile and its slope; zero outside."""
    u = (x - x0) / dx
    i = int(np.floor(u))
    n = arr.shape[0]
    if i < 0 or i >= n - 1:
        return 0.0, 0.0
    f = u - i
    return arr[i] * (1.0 - f) + arr[i + 1] * f, (arr[i + 1] - arr[i]) / dx


@jit
def csr_matvec(indptr: np.ndarray, indices: np.ndarray, data: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    """out = A x for A in CSR form."""
    for i in range(indptr.shape[0] - 1):
        s = 0.0
        for j in range(indptr[i], indptr[i + 1]):
            s += data[j] * x[indices[j]]
        out[i] = s


@jit
def wheel_forces(z_rail: np.ndarray, y_rail: np.ndarray, eta_z: np.ndarray, eta_y: np.ndarray,
                 deta_y: np.ndarray, xv: np.ndarray, vv: np.ndarray, ws_dof: np.ndarray, cpar: np.ndarray,
                 speed: float, lateral: bool, P_out: np.ndarray, Q_out: np.ndarray,
                 Fx_out: np.ndarray) -> tuple[int, int]:
    """Contact forces at every wheel (see module docstring). Arrays (n_ws, 2), side 0 = left.
    Returns (wheels without contact, wheels with saturated creep)."""
    G = cpar[C_G]
    r0 = cpar[C_R0]
    b = cpar[C_B]
    lam = cpar[C_LAMBDA]
    mu = cpar[C_MU]
    pref = cpar[C_PREF]
    tanl = np.tan(lam)
    no_contact = 0
    saturated = 0
    for w in range(ws_dof.shape[0]):
        for side in range(2):
            s = side_sign(side)
            dz = contact_z(xv, ws_dof, w, s, b) - z_rail[w, side] - eta_z[w, side]
            P = hertz_load_jit(dz, G)
            if not dz > 0.0:
                no_contact += 1
            P_out[w, side] = P
            if not lateral:
                Q_out[w, side] = 0.0
                Fx_out[w, side] = 0.0
                continue
            y_c = contact_y(xv, ws_dof, w, r0)
            vy_c = contact_y(vv, ws_dof, w, r0)
            y_rel = y_c - y_rail[w, side] - eta_y[w, side]
            xi_x = -s * lam * y_rel / r0 + contact_slip(vv, ws_dof, w, s, b, r0) / speed
            xi_y = (vy_c - speed * deta_y[w, side]) / speed - contact_yaw(xv, ws_dof, w)
            xi_sp = -contact_yaw(vv, ws_dof, w) / speed + s * lam / r0
            ratio = P / pref
            sc2 = ratio ** (2.0 / 3.0)
            fx = -cpar[C_F11] * sc2 * xi_x
            fy = -cpar[C_F22] * sc2 * xi_y - cpar[C_F23] * ratio * xi_sp
            fres = np.sqrt(fx * fx + fy * fy)
            if fres > 0.0:
                if P > 0.0:
                    eps = fres / (mu * P)
                    if eps < 3.0:
                        fsat = mu * P * (eps - eps * eps / 3.0 + eps * eps * eps / 27.0)
                    else:
                        fsat = mu * P
                        saturated += 1
                    scale = fsat / fres
                else:
                    scale = 0.0
                fx *= scale
                fy *= scale
            q = fy - s * P * tanl
            over = s * y_rel - cpar[C_CLEAR]
            if over > 0.0:
                q -= s * cpar[C_KFL] * over
            Q_out[w, side] = q
            Fx_out[w, side] = fx
    return no_contact, saturated


@jit
def rail_under_wheels(t: float, x_front0: float, speed: float, ws_x: np.ndarray, lateral: bool, basis: int,
                      length: float, n_harm: int, track_offset: float, hr: float, qz: np.ndarray,
                      qy: np.ndarray, qt: np.ndarray, phi: np.ndarray, z_rail: np.ndarray,
                      y_rail: np.ndarray) -> None:
    """At time t (flexible track): shapes under every wheelset (phi (n_ws, n_m)) and the rail
    displacement under each wheel (z_rail, y_rail (n_ws, 2), side 0 left; lateral = rail +
    rail-head height hr x torsion, with ``lateral`` only)."""
    n_m = qz.shape[0]
    for w in range(ws_x.shape[0]):
        xw = x_front0 + speed * t + ws_x[w]
        if basis == 0:
            xs = xw - length * np.floor(xw / length)
        else:
            xs = xw - track_offset
        shapes_at(basis, length, n_harm, xs, phi[w])
        zl = 0.0
        zr = 0.0
        yl = 0.0
        yr = 0.0
        for a in range(n_m):
            p = phi[w, a]
            zl += p * qz[a, 0]
            zr += p * qz[a, 1]
            if lateral:
                yl += p * (qy[a, 0] + hr * qt[a, 0])
                yr += p * (qy[a, 1] + hr * qt[a, 1])
        z_rail[w, 0] = zl
        z_rail[w, 1] = zr
        y_rail[w, 0] = yl
        y_rail[w, 1] = yr


@jit
def excitation_under_wheels(t: float, x_front0: float, speed: float, ws_x: np.ndarray, x0: float, dx: float,
                            eta_zl: np.ndarray, eta_zr: np.ndarray, eta_yl: np.ndarray,
                            eta_yr: np.ndarray, eta_z: np.ndarray, eta_y: np.ndarray,
                            deta_y: np.ndarray) -> None:
    """At time t: excitation under each wheel and its lateral slope (eta_z, eta_y, deta_y
    (n_ws, 2), side 0 left) from the profiles sampled at x0 + dx i."""
    for w in range(ws_x.shape[0]):
        xw = x_front0 + speed * t + ws_x[w]
        e, de = interp_profile(eta_zl, x0, dx, xw)
        eta_z[w, 0] = e
        e, de = interp_profile(eta_zr, x0, dx, xw)
        eta_z[w, 1] = e
        e, de = interp_profile(eta_yl, x0, dx, xw)
        eta_y[w, 0] = e
        deta_y[w, 0] = de
        e, de = interp_profile(eta_yr, x0, dx, xw)
        eta_y[w, 1] = e
        deta_y[w, 1] = de


@jit
def vehicle_accelerations(f_grav: np.ndarray, minv: np.ndarray, active: np.ndarray, ws_dof: np.ndarray,
                          r0: float, b: float, P: np.ndarray, Q: np.ndarray, Fx: np.ndarray,
                          kx: np.ndarray, cv: np.ndarray, gen: np.ndarray, av: np.ndarray) -> None:
    """av = M^-1 (F_g - K x - C v + wheel forces) on the active DOFs, zero on the others;
    kx = K x, cv = C v; wheel forces P, Q, Fx (n_ws, 2) at the contact points (0, s b, r0) of
    each wheelset."""
    n_v = av.shape[0]
    for i in range(n_v):
        gen[i] = f_grav[i] - kx[i] - cv[i]
    for w in range(ws_dof.shape[0]):
        for side in range(2):
            add_wheel_forces(gen, ws_dof, w, side_sign(side), b, r0, P[w, side], Q[w, side],
                             Fx[w, side])
    for i in range(n_v):
        av[i] = gen[i] * minv[i] if active[i] else 0.0


@jit
def modal_wheel_loads(length: float, phi: np.ndarray, P: np.ndarray, Q: np.ndarray, fz: np.ndarray,
                      fy: np.ndarray) -> None:
    """Modal loads (2/L) sum_w F_w phi_a(x_w) of the wheel loads on the rails: vertical P
    (fz, downward) and lateral -Q (fy, the reaction of the wheel's lateral force); (n_m, 2)."""
    n_m = fz.shape[0]
    two_over_l = 2.0 / length
    for a in range(n_m):
        fz[a, 0] = 0.0
        fz[a, 1] = 0.0
        fy[a, 0] = 0.0
        fy[a, 1] = 0.0
    for w in range(P.shape[0]):
        pl = two_over_l * P[w, 0]
        pr = two_over_l * P[w, 1]
        ql = -two_over_l * Q[w, 0]
        qr = -two_over_l * Q[w, 1]
        for a in range(n_m):
            p = phi[w, a]
            fz[a, 0] += p * pl
            fz[a, 1] += p * pr
            fy[a, 0] += p * ql
            fy[a, 1] += p * qr


@jit
def vertical_track_accelerations(kz: np.ndarray, cz: np.ndarray, mz_inv: np.ndarray, dyn: np.ndarray,
                                 fz: np.ndarray, qz: np.ndarray, vqz: np.ndarray, aqz: np.ndarray) -> None:
    """aqz of every dynamic layer (zero on the quasi-static ones), loads fz on layers 0, 1."""
    nz = kz.shape[1]
    for a in range(kz.shape[0]):
        for i in range(nz):
            if not dyn[a, i]:
                aqz[a, i] = 0.0
                continue
            s = 0.0
            if i < 2:
                s = fz[a, i]
            for j in range(nz):
                s -= kz[a, i, j] * qz[a, j] + cz[a, i, j] * vqz[a, j]
            aqz[a, i] = s * mz_inv[i]


@jit
def lateral_track_accelerations(ky: np.ndarray, cy: np.ndarray, my_inv: np.ndarray, kt: np.ndarray,
                                ct: np.ndarray, mt_inv: np.ndarray, hr: float, fy: np.ndarray,
                                qy: np.ndarray, vqy: np.ndarray, qt: np.ndarray, vqt: np.ndarray,
                                aqy: np.ndarray, aqt: np.ndarray) -> None:
    """Lateral bending (aqy) and torsion (aqt, the load fy acting hr above the shear centre)
    of each rail."""
    for a in range(ky.shape[0]):
        for r in range(2):
            aqy[a, r] = (fy[a, r] - ky[a, r] * qy[a, r] - cy[a, r] * vqy[a, r]) * my_inv[r]
            aqt[a, r] = (hr * fy[a, r] - kt[a, r] * qt[a, r] - ct[a, r] * vqt[a, r]) * mt_inv[r]


@jit
def quasi_static_layers(dyn: np.ndarray, smap: np.ndarray, qz: np.ndarray, vqz: np.ndarray) -> None:
    """q_S = smap q_D (and the same for the rates) on every quasi-static layer."""
    nz = qz.shape[1]
    for a in range(qz.shape[0]):
        for i in range(nz):
            if not dyn[a, i]:
                sq = 0.0
                sv = 0.0
                for j in range(nz):
                    if dyn[a, j]:
                        sq += smap[a, i, j] * qz[a, j]
                        sv += smap[a, i, j] * vqz[a, j]
                qz[a, i] = sq
                vqz[a, i] = sv


@jit
def record_sample(i: int, t: float, x_front: float, body_start: np.ndarray, d2: float, av: np.ndarray,
                  P: np.ndarray, Q: np.ndarray, eta_z: np.ndarray, eta_y: np.ndarray, z_rail: np.ndarray,
                  rec_t: np.ndarray, rec_x: np.ndarray, rec_body: np.ndarray, rec_P: np.ndarray,
                  rec_Q: np.ndarray, rec_eta: np.ndarray, rec_zrail: np.ndarray) -> None:
    """Row i of the outputs (the accelerations of this step belong to the state of this step)."""
    rec_t[i] = t
    rec_x[i] = x_front
    for c in range(body_start.shape[0]):
        o = body_start[c]
        rec_body[i, c, REC_ACC_FRONT] = av[o + Z] - d2 * av[o + PITCH]
        rec_body[i, c, REC_ACC_CENTRE] = av[o + Z]
        rec_body[i, c, REC_ROLL_ACC] = av[o + ROLL]
        rec_body[i, c, REC_LAT_ACC] = av[o + Y]
        rec_body[i, c, REC_ACC_REAR] = av[o + Z] + d2 * av[o + PITCH]
    for w in range(P.shape[0]):
        for side in range(2):
            rec_P[i, w, side] = P[w, side]
            rec_Q[i, w, side] = Q[w, side]
    rec_eta[i, 0] = eta_z[0, 0]
    rec_eta[i, 1] = eta_z[0, 1]
    rec_eta[i, 2] = eta_y[0, 0]
    rec_eta[i, 3] = eta_y[0, 1]
    rec_zrail[i, 0] = z_rail[0, 0]
    rec_zrail[i, 1] = z_rail[0, 1]


@jit
def diverged(xv: np.ndarray, vv: np.ndarray, flexible: bool, qz: np.ndarray) -> bool:
    """Non-finite or runaway state: a vehicle DOF at |x| >= 10 m or rad or |v| >= 100 m/s or
    rad/s (far beyond any settlement the model takes, reached within steps by an unstable
    integration), or (flexible track) a left-rail mode at |q| >= 1 m."""
    for i in range(xv.shape[0]):
        if not (abs(xv[i]) < DIVERGENCE_DISPLACEMENT) or not (abs(vv[i]) < DIVERGENCE_VELOCITY):
            return True
    if flexible:
        for a in range(qz.shape[0]):
            if not (abs(qz[a, 0]) < 1.0):
                return True
    return False


@jit
def scratch_arrays(n_v: int, n_ws: int, n_m: int, nz: int) -> tuple[np.ndarray, ...]:
    """Zeroed work arrays of one run: vehicle accelerations (this and the previous step), K x,
    C v, generalised forces (n_v,); vertical modal accelerations (n_m, nz, two); lateral and
    torsional ones (n_m, 2, two each); modal loads fz, fy (n_m, 2); shapes under the wheelsets
    (n_ws, n_m); rail displacement, excitation, lateral slope and contact forces P, Q, Fx
    under the wheels (n_ws, 2 each)."""
    return (np.zeros(n_v), np.zeros(n_v), np.zeros(n_v), np.zeros(n_v), np.zeros(n_v),
            np.zeros((n_m, nz)), np.zeros((n_m, nz)), np.zeros((n_m, 2)), np.zeros((n_m, 2)),
            np.zeros((n_m, 2)), np.zeros((n_m, 2)), np.zeros((n_m, 2)), np.zeros((n_m, 2)),
            np.zeros((n_ws, n_m)), np.zeros((n_ws, 2)), np.zeros((n_ws, 2)),
            np.zeros((n_ws, 2)), np.zeros((n_ws, 2)), np.zeros((n_ws, 2)), np.zeros((n_ws, 2)),
            np.zeros((n_ws, 2)), np.zeros((n_ws, 2)))


# --------------------------------------------------------------------------- the kernel
@jit
def simulate_kernel(veh: VehicleArrays, cpar: np.ndarray, trk: TrackArrays, exc: ExcitationArrays,
                    run: RunControl, st: KernelState, rec: Recorder) -> tuple[int, int]:
    """Integrate the coupled system for ``run.n_steps`` steps; returns (status, steps_done).

    Groups: see :class:`VehicleArrays`, :class:`TrackArrays`, :class:`ExcitationArrays`,
    :class:`RunControl`, :class:`KernelState` (advanced in place) and :class:`Recorder`
    (row i_rec written every ``run.record_every`` steps while rows remain; ``counts``
    accumulated every step). Each step: contact inputs (:func:`rail_under_wheels`,
    :func:`excitation_under_wheels`), contact forces (:func:`wheel_forces`), vehicle and track
    accelerations, record and divergence check every ``record_every`` steps, then
    :func:`zhai_step` on every state group (the vertical modes followed by the quasi-static
    layers).
    """
    # the groups' members as locals, once: the loop below touches plain arrays only (a tuple
    # member taken inside the loop costs a reference-count pair on every step)
    (minv, k_indptr, k_indices, k_data, c_indptr, c_indices, c_data, f_grav, active, ws_dof,
     ws_x, body_start, d2) = veh
    basis, length, n_harm, kz, cz, mz_inv, dyn, smap, ky, cy, my_inv, kt, ct, mt_inv = trk
    x0, dx, eta_zl, eta_zr, eta_yl, eta_yr = exc
    speed, dt, n_steps, x_front0, record_every, flexible, lateral, track_offset = run
    xv, vv, qz, vqz, qy, vqy, qt, vqt = st
    rec_t, rec_x, rec_body, rec_P, rec_Q, rec_eta, rec_zrail, counts = rec
    n_v = xv.shape[0]
    n_ws = ws_dof.shape[0]
    n_m = kz.shape[0]
    nz = kz.shape[1]
    hr = cpar[C_HRAIL]
    r0 = cpar[C_R0]
    b = cpar[C_B]
    n_rec = rec_t.shape[0]
    (av, av_prev, tmp_k, tmp_c, gen, aqz, aqz_prev, aqy, aqy_prev, aqt, aqt_prev, fz, fy, phi,
     z_rail, y_rail, eta_z, eta_y, deta_y, P, Q, Fx) = scratch_arrays(n_v, n_ws, n_m, nz)
    # flat views of the modal state groups for zhai_step (same memory)
    nq = n_m * nz
    nl = n_m * 2
    qz_f, vqz_f, aqz_f, aqz_prev_f = (qz.reshape(nq), vqz.reshape(nq), aqz.reshape(nq),
                                      aqz_prev.reshape(nq))
    qy_f, vqy_f, aqy_f, aqy_prev_f = (qy.reshape(nl), vqy.reshape(nl), aqy.reshape(nl),
                                      aqy_prev.reshape(nl))
    qt_f, vqt_f, aqt_f, aqt_prev_f = (qt.reshape(nl), vqt.reshape(nl), aqt.reshape(nl),
                                      aqt_prev.reshape(nl))
    n_no_contact = 0
    n_saturated = 0
    i_rec = 0
    for n in range(n_steps):
        t = n * dt
        if flexible:
            rail_under_wheels(t, x_front0, speed, ws_x, lateral, basis, length, n_harm,
                              track_offset, hr, qz, qy, qt, phi, z_rail, y_rail)
        excitation_under_wheels(t, x_front0, speed, ws_x, x0, dx, eta_zl, eta_zr, eta_yl,
                                eta_yr, eta_z, eta_y, deta_y)
        nc, ns = wheel_forces(z_rail, y_rail, eta_z, eta_y, deta_y, xv, vv, ws_dof, cpar,
                              speed, lateral, P, Q, Fx)
        n_no_contact += nc
        n_saturated += ns
        csr_matvec(k_indptr, k_indices, k_data, xv, tmp_k)
        csr_matvec(c_indptr, c_indices, c_data, vv, tmp_c)
        vehicle_accelerations(f_grav, minv, active, ws_dof, r0, b, P, Q, Fx, tmp_k, tmp_c, gen,
                              av)
        if flexible:
            modal_wheel_loads(length, phi, P, Q, fz, fy)
            vertical_track_accelerations(kz, cz, mz_inv, dyn, fz, qz, vqz, aqz)
            if lateral:
                lateral_track_accelerations(ky, cy, my_inv, kt, ct, mt_inv, hr, fy, qy, vqy, qt,
                                            vqt, aqy, aqt)
        if n % record_every == 0 and i_rec < n_rec:
            record_sample(i_rec, t, x_front0 + speed * t, body_start, d2, av, P, Q, eta_z,
                          eta_y, z_rail, rec_t, rec_x, rec_body, rec_P, rec_Q, rec_eta,
                          rec_zrail)
            i_rec += 1
            if diverged(xv, vv, flexible, qz):
                counts[COUNT_NO_CONTACT] += n_no_contact
                counts[COUNT_CREEP_SATURATED] += n_saturated
                return 1, n
        psi, ph = zhai_parameters(n)
        zhai_step(xv, vv, av, av_prev, dt, psi, ph)
        if flexible:
            zhai_step(qz_f, vqz_f, aqz_f, aqz_prev_f, dt, psi, ph)
            quasi_static_layers(dyn, smap, qz, vqz)
            if lateral:
                zhai_step(qy_f, vqy_f, aqy_f, aqy_prev_f, dt, psi, ph)
                zhai_step(qt_f, vqt_f, aqt_f, aqt_prev_f, dt, psi, ph)
    counts[COUNT_NO_CONTACT] += n_no_contact
    counts[COUNT_CREEP_SATURATED] += n_saturated
    return 0, n_steps
