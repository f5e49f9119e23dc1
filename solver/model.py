"""The assembled coupled model: vehicle, modal track–tunnel, contact constants, static state.

:func:`build_model` turns a :class:`~solver.params.ModelParams` into plain arrays for the
kernels (cached: parameter sets are frozen and hashable), computes the static equilibrium
(each wheel carrying its static load, Hertz compression G P0^(2/3), the track deflected under
the wheels) and the stability limit of the explicit integrator.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from . import kernel as K
from .contact import hertz_compression, hertz_load, hertz_stiffness, hertz_tangent_stiffness, vertical_contact_rows
from .exceptions import StabilityLimitError
from .params import ModelParams
from .track import (
    BASIS_PERIODIC,
    ModalTrack,
    assemble_track,
    condensed_stiffness,
    default_harmonics,
    shape_functions,
    static_modal_deflection,
)
from .vehicle import (
    BODY,
    BOGIE_1,
    BOGIE_2,
    DOF_PER_CAR,
    VERTICAL_BODY_DOFS,
    WS_ROLL,
    WS_SPIN,
    WS_Y,
    WS_YAW,
    WS_Z,
    YAW,
    VehicleMatrices,
    Y,
    assemble_vehicle,
)

#: omega_max * dt allowed for Zhai's method (docs/model.md, 'Time integration': 2 undamped, 1.81 at 5 % damping).
OMEGA_DT_LIMIT = 1.8
#: c/m * dt allowed on the creep-damped wheelset DOFs (explicit two-step scheme on a pure
#: damper is stable for c dt / m < 1; margin 10 %).
CREEP_DT_LIMIT = 0.9

MODES = ("full", "vertical", "rigid")


@dataclass(frozen=True, eq=False)
class CoupledModel:
    """Arrays of one parameter set, ready for the kernel (:func:`solver.simulate.prepare_run`
    packs them into :func:`solver.kernel.simulate_kernel`'s argument groups)."""

    params: ModelParams
    vehicle: VehicleMatrices
    track: ModalTrack
    cpar: np.ndarray
    k_csr: tuple
    c_csr: tuple
    static_wheel_load_N: np.ndarray  # (n_ws, 2)
    static_xv: np.ndarray
    static_xv_rigid: np.ndarray
    hertz_G: float
    tunnel_EI_Nm2: float
    tunnel_mass_kg_m: float
    soil_k_N_m2: float
    soil_mass_kg_m: float

    @property
    def wheelset_x_m(self) -> np.ndarray:
        return self.vehicle.wheelset_x_m


def _csr(a: np.ndarray) -> tuple:
    m = sp.csr_matrix(a)
    return (m.indptr.astype(np.int64), m.indices.astype(np.int64), m.data.astype(np.float64))


def contact_vector(params: ModelParams) -> tuple[np.ndarray, float]:
    """Contact constants packed for the kernel, and the Hertz constant G."""
    vp, cp, tp = params.vehicle, params.contact, params.track
    G = cp.hertz_constant(vp.wheel_radius_m)
    c = np.zeros(K.N_CPAR)
    c[K.C_G] = G
    c[K.C_R0] = vp.wheel_radius_m
    c[K.C_B] = tp.half_contact_distance_m
    c[K.C_LAMBDA] = cp.conicity
    c[K.C_MU] = cp.friction
    c[K.C_F11] = cp.kalker_f11_N
    c[K.C_F22] = cp.kalker_f22_N
    c[K.C_F23] = cp.kalker_f23_Nm
    c[K.C_PREF] = cp.kalker_reference_load_N
    c[K.C_CLEAR] = cp.flange_clearance_m
    c[K.C_KFL] = cp.flange_stiffness_N_m
    c[K.C_HRAIL] = tp.rail_head_height_m
    return c, G


def active_dofs(vm: VehicleMatrices, lateral: bool) -> np.ndarray:
    """Bool mask of the vehicle DOFs integrated in time: all, or without ``lateral`` only the
    vertical-plane ones (bodies: z, roll, pitch; wheelsets: z, roll)."""
    active = np.ones(vm.n_dof, dtype=np.bool_)
    if not lateral:
        for c in range(vm.n_cars):
            o = DOF_PER_CAR * c
            for s in (o + BODY, o + BOGIE_1, o + BOGIE_2):
                active[[s + Y, s + YAW]] = False
        for w in range(vm.wheelset_dof.shape[0]):
            active[vm.wheelset_dof[w, [WS_Y, WS_YAW, WS_SPIN]]] = False
    return active


def vehicle_arrays(model: CoupledModel, lateral: bool) -> K.VehicleArrays:
    """The vehicle group of the kernel for ``model`` (``lateral``: see :func:`active_dofs`)."""
    vm = model.vehicle
    ki, kj, kd = model.k_csr
    ci, cj, cd = model.c_csr
    return K.pack(K.VehicleArrays, minv=1.0 / vm.mass, k_indptr=ki, k_indices=kj, k_data=kd,
                  c_indptr=ci, c_indices=cj, c_data=cd, f_grav=vm.gravity_force,
                  active=active_dofs(vm, lateral), ws_dof=vm.wheelset_dof,
                  ws_x=vm.wheelset_x_m,
                  body_start=np.arange(vm.n_cars, dtype=np.int64) * DOF_PER_CAR,
                  d2=model.params.vehicle.half_bogie_distance_m)


def track_arrays(trk: ModalTrack) -> K.TrackArrays:
    """The track group of the kernel for a modal track."""
    return K.pack(K.TrackArrays, basis=trk.basis, length=trk.length_m, n_harm=trk.n_harmonics,
                  kz=trk.kz, cz=trk.cz, mz_inv=1.0 / trk.mz, dyn=trk.dynamic,
                  smap=trk.static_map, ky=trk.ky, cy=trk.cy, my_inv=1.0 / trk.my, kt=trk.kt,
                  ct=trk.ct, mt_inv=1.0 / trk.mt)


def track_for(params: ModelParams, basis: int = BASIS_PERIODIC, length_m: float | None = None,
              n_harmonics: int | None = None) -> tuple[ModalTrack, dict]:
    """Modal track of the parameter set (the ring by default, or a straight sine-basis track)."""
    tp, sim, tun = params.track, params.simulation, params.tunnel
    L = sim.ring_length_m if length_m is None else float(length_m)
    if n_harmonics is None:
        n_harmonics = sim.n_harmonics
    if n_harmonics is None:
        n_harmonics = default_harmonics(L, tp.fastener_spacing_m)
        if basis != BASIS_PERIODIC:
            n_harmonics = 2 * n_harmonics
    support = tun.foundation()
    sec = tun.section
    info = dict(tunnel_EI_Nm2=sec.bending_stiffness_Nm2, tunnel_mass_kg_m=sec.mass_per_m_kg_m,
                soil_k_N_m2=support.vertical_stiffness_N_m2,
                soil_mass_kg_m=support.vertical_participating_mass_kg_m)
    trk = assemble_track(tp, L, n_harmonics, info["tunnel_EI_Nm2"], info["tunnel_mass_kg_m"],
                         info["soil_k_N_m2"], info["soil_mass_kg_m"], basis=basis,
                         quasi_static_above_hz=sim.quasi_static_above_hz)
    return trk, info


def static_equilibrium(vm: VehicleMatrices, track: ModalTrack | None, cpar: np.ndarray,
                       x_front_m: float, tol_N: float = 1e-6, max_iter: int = 50
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Static state on a smooth track: vehicle displacements, wheel loads, track modal state.

    Vertical-plane DOFs only (lateral statics are trivially zero): solves
    K X = F_g - sum_i P_i T_i^T with P_i = ((T_i X - z_rail,i)/G)^(3/2) by Newton's method,
    z_rail = track flexibility x P updated in an outer fixed-point loop (T_i the contact rows
    of :func:`solver.contact.vertical_contact_rows`, the Hertz law of :mod:`solver.contact`).
    """
    n = vm.n_dof
    G, b = cpar[K.C_G], cpar[K.C_B]
    n_ws = vm.wheelset_dof.shape[0]
    free = np.zeros(n, bool)
    for c in range(vm.n_cars):
        o = DOF_PER_CAR * c
        for s in (o + BODY, o + BOGIE_1, o + BOGIE_2):
            free[[s + d for d in VERTICAL_BODY_DOFS]] = True
    for w in range(n_ws):
        free[vm.wheelset_dof[w, WS_Z]] = free[vm.wheelset_dof[w, WS_ROLL]] = True
    idx = np.flatnonzero(free)
    T = vertical_contact_rows(vm.wheelset_dof, n, b)
    Tf = T[:, idx]
    Kf = vm.stiffness[np.ix_(idx, idx)]
    Ff = vm.gravity_force[idx]
    x_wheels = x_front_m + vm.wheelset_x_m
    x_loads = np.repeat(x_wheels, 2)
    layers = np.tile([0, 1], n_ws)
    P0 = np.full(2 * n_ws, Ff.sum() / (2 * n_ws))
    z_rail = np.zeros(2 * n_ws)
    X = np.zeros(idx.size)
    # initial guess: linearised contact springs
    dz0 = hertz_compression(P0, G)
    kH = hertz_tangent_stiffness(dz0, G)
    X = np.linalg.solve(Kf + Tf.T @ (kH[:, None] * Tf), Ff + Tf.T @ (kH * dz0))
    P = P0
    for _outer in range(max_iter):
        for _inner in range(max_iter):
            dz = Tf @ X - z_rail
            dzp = np.maximum(dz, 1e-12)
            P = hertz_load(dzp, G)
            dP = hertz_tangent_stiffness(dzp, G)
            R = Kf @ X - Ff + Tf.T @ P
            J = Kf + Tf.T @ (dP[:, None] * Tf)
            step = np.linalg.solve(J, -R)
            X = X + step
            if np.max(np.abs(R)) < tol_N:
                break
        if track is None:
            break
        q = static_modal_deflection(track, P, x_loads, layers)
        phi = shape_functions(track.basis, track.length_m, track.n_harmonics,
                              np.mod(x_loads, track.length_m) if track.basis == BASIS_PERIODIC else x_loads)
        z_new = np.einsum("ia,ia->i", phi, q[:, layers].T)
        if np.max(np.abs(z_new - z_rail)) < 1e-13:
            z_rail = z_new
            break
        z_rail = z_new
    xv = np.zeros(n)
    xv[idx] = X
    return xv, P.reshape(n_ws, 2), z_rail.reshape(n_ws, 2)


@functools.lru_cache(maxsize=16)
def build_model(params: ModelParams) -> CoupledModel:
    """Assemble every array of ``params`` (cached per parameter set)."""
    vm = assemble_vehicle(params.vehicle)
    trk, info = track_for(params)
    cpar, G = contact_vector(params)
    xv, P, _ = static_equilibrium(vm, trk, cpar, 0.0)
    xv_rigid, _, _ = static_equilibrium(vm, None, cpar, 0.0)
    return CoupledModel(params=params, vehicle=vm, track=trk, cpar=cpar,
                        k_csr=_csr(vm.stiffness), c_csr=_csr(vm.damping),
                        static_wheel_load_N=P, static_xv=xv, static_xv_rigid=xv_rigid,
                        hertz_G=G, **info)


def max_frequency(model: CoupledModel, track: ModalTrack | None, lateral: bool) -> float:
    """Largest circular frequency (rad/s) of the linearised coupled system (Hertz linearised
    at the static loads, k_H = 3/2 P0^(1/3) / G, :func:`solver.contact.hertz_stiffness`):
    dense eigenvalues of M^-1/2 K M^-1/2."""
    vm = model.vehicle
    nv = vm.n_dof
    G = model.hertz_G
    b = model.cpar[K.C_B]
    n_ws = vm.wheelset_dof.shape[0]
    T = vertical_contact_rows(vm.wheelset_dof, nv, b)
    kh_all = hertz_stiffness(model.static_wheel_load_N, G)  # (n_ws, 2)
    if track is None:
        kk = vm.stiffness.copy()
        mm = vm.mass.copy()
        for w in range(n_ws):
            for side in range(2):
                kh = kh_all[w, side]
                g = T[2 * w + side].copy()
                kk += kh * np.outer(g, g)
    else:
        nm, nz = track.n_modes, track.nz
        half_l = track.length_m / 2
        nt = nm * nz
        n = nv + nt
        kk = np.zeros((n, n))
        mm = np.zeros(n)
        kk[:nv, :nv] = vm.stiffness
        mm[:nv] = vm.mass
        for a in range(nm):
            kdd, D = condensed_stiffness(track, a)
            ids = nv + a * nz + D
            kk[np.ix_(ids, ids)] = kdd * half_l
            mm[ids] = track.mz[D] * half_l
        phi = shape_functions(track.basis, track.length_m, track.n_harmonics,
                              np.mod(vm.wheelset_x_m, track.length_m))
        for w in range(n_ws):
            for side in range(2):
                kh = kh_all[w, side]
                g = np.zeros(n)
                g[:nv] = T[2 * w + side]
                g[nv + side + nz * np.arange(nm)] = -phi[w]
                kk += kh * np.outer(g, g)
    keep = mm > 0
    kk = kk[np.ix_(keep, keep)]
    d = 1 / np.sqrt(mm[keep])
    w2 = np.linalg.eigvalsh(d[:, None] * kk * d[None, :])[-1]
    wmax = float(np.sqrt(max(w2, 0.0)))
    if track is not None and lateral:
        wmax = max(wmax, float(np.sqrt(np.max(track.ky / track.my))),
                   float(np.sqrt(np.max(track.kt / track.mt))))
    return wmax


def creep_rate_limit(model: CoupledModel, speed_m_s: float) -> float:
    """Largest c/m (1/s) that linear creep puts on a wheelset DOF: lateral 2 f22/(v m),
    yaw 2 f11 b^2/(v J_z), spin 2 f11 r0^2/(v J_y)."""
    vp, cp = model.params.vehicle, model.params.contact
    b = model.params.track.half_contact_distance_m
    r0 = vp.wheel_radius_m
    return max(2 * cp.kalker_f22_N / (speed_m_s * vp.wheelset_mass_kg),
               2 * cp.kalker_f11_N * b ** 2 / (speed_m_s * vp.wheelset_yaw_inertia_kgm2),
               2 * cp.kalker_f11_N * r0 ** 2 / (speed_m_s * vp.wheelset_spin_inertia_kgm2))


@functools.lru_cache(maxsize=64)
def _max_frequency_cached(model: CoupledModel, mode: str) -> float:
    track = None if mode == "rigid" else model.track
    return max_frequency(model, track, lateral=(mode == "full"))


def stable_dt_limit(model: CoupledModel, mode: str, speed_m_s: float) -> float:
    """Largest dt (s) the explicit integrator accepts for this model, mode and speed."""
    limit = OMEGA_DT_LIMIT / _max_frequency_cached(model, mode)
    if mode != "vertical":
        limit = min(limit, CREEP_DT_LIMIT / creep_rate_limit(model, speed_m_s))
    return limit


#: Time step used when ``SimulationParams.dt_s`` is None, unless the stability limit is lower.
DEFAULT_DT_S = 1.0e-4


def resolve_dt(model: CoupledModel, mode: str, speed_m_s: float) -> float:
    """The time step of a run: the explicit ``dt_s`` after :func:`check_dt`, or, when it is
    None, min(1e-4 s, 0.95 x the stability limit)."""
    dt = model.params.simulation.dt_s
    if dt is None:
        return min(DEFAULT_DT_S, 0.95 * stable_dt_limit(model, mode, speed_m_s))
    check_dt(model, mode, speed_m_s)
    return float(dt)


def check_dt(model: CoupledModel, mode: str, speed_m_s: float) -> None:
    """Raise :class:`StabilityLimitError` if ``dt_s`` exceeds the stability limit."""
    dt = model.params.simulation.dt_s
    if dt is None:
        return
    limit = stable_dt_limit(model, mode, speed_m_s)
    if dt > limit:
        raise StabilityLimitError(
            f"SimulationParams.dt_s={dt:g} is out of range: must be <= {limit:.4g} s, the "
            f"stability limit of Zhai's explicit method for this model in mode {mode!r} at "
            f"{speed_m_s * 3.6:g} km/h (omega_max dt <= {OMEGA_DT_LIMIT}, creep c dt/m <= "
            f"{CREEP_DT_LIMIT}); reduce dt_s or the number of harmonics")
