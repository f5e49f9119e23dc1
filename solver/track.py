"""Track–tunnel structure as beams in a modal basis: periodic (cyclic ring) or sine (straight).

Each beam layer l (mass m_l per m, bending stiffness EI_l) is expanded in shape functions
phi_a(x) with int_0^L phi_a^2 dx = L/2:

* periodic ring of length L: phi_0 = 1/sqrt(2), phi_{2k-1} = cos(k th), phi_{2k} = sin(k th),
  th = 2 pi x / L, wavenumber kappa_k = 2 pi k / L, k = 1..N;
* straight simply supported track of length L: phi_{k-1} = sin(k pi x / L), kappa_k = k pi / L.

Per unit length the modal equations are m_l q'' + c q' + (EI_l kappa^4) q + couplings
= (2/L) sum_w F_w phi_a(x_w). Discrete fasteners of stiffness k_f at spacing l_f couple rail and
slab; with N below half the number of fasteners on the ring, sum_j phi_a(x_j) phi_b(x_j) =
(L / (2 l_f)) delta_ab, so the fastener coupling is diagonal in the mode index with modulus
k_f / l_f (docs/model.md, 'Cyclic model'). One mode a then couples only its own layers:

* vertical group (4 layers): rail left, rail right, slab, tunnel (with participating soil mass)
  — fasteners rail–slab, slab–segment layer slab–tunnel, soil spring tunnel–ground;
* lateral group: each rail's lateral bending on lateral fasteners to the slab (held fixed
  laterally);
* torsion group: each rail's torsion (GK) on the fasteners' torsional stiffness.

Rayleigh damping (alpha m + beta k) acts on slab and tunnel (their bending and the soil
spring); rails are damped by the fastener dampers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import TrackParams

BASIS_PERIODIC = 0
BASIS_SINE = 1


@dataclass(frozen=True)
class ModalTrack:
    """Per-mode matrices of the track–tunnel structure (all per unit length)."""

    basis: int
    length_m: float
    n_harmonics: int
    kappa: np.ndarray  # (n_modes,) wavenumber of each mode, rad/m
    kz: np.ndarray  # (n_modes, nz, nz) vertical stiffness
    cz: np.ndarray  # (n_modes, nz, nz) vertical damping
    mz: np.ndarray  # (nz,) vertical mass per m
    ky: np.ndarray  # (n_modes, 2) lateral stiffness per rail
    cy: np.ndarray  # (n_modes, 2)
    my: np.ndarray  # (2,)
    kt: np.ndarray  # (n_modes, 2) torsion stiffness per rail
    ct: np.ndarray  # (n_modes, 2)
    mt: np.ndarray  # (2,)
    static_map: np.ndarray | None = None  # (n_modes, nz, nz): q_S = G q_D for quasi-static layers
    dynamic: np.ndarray | None = None  # (n_modes, nz) bool: layer integrated in time
    layer_names: tuple = ("rail_left", "rail_right", "slab", "tunnel")

    @property
    def n_modes(self) -> int:
        return self.kappa.shape[0]

    @property
    def nz(self) -> int:
        return self.mz.shape[0]


def mode_wavenumbers(basis: int, length_m: float, n_harmonics: int) -> np.ndarray:
    """kappa_a of every mode in the order of :func:`shape_functions`."""
    k = np.arange(1, n_harmonics + 1, dtype=float)
    if basis == BASIS_PERIODIC:
        kap = np.zeros(2 * n_harmonics + 1)
        kap[1::2] = 2 * np.pi * k / length_m
        kap[2::2] = 2 * np.pi * k / length_m
        return kap
    return np.pi * k / length_m


def shape_functions(basis: int, length_m: float, n_harmonics: int, x: np.ndarray) -> np.ndarray:
    """phi_a(x) for all modes, shape (len(x), n_modes) (NumPy reference of the kernel's recurrence)."""
    x = np.atleast_1d(np.asarray(x, float))
    k = np.arange(1, n_harmonics + 1)
    if basis == BASIS_PERIODIC:
        th = 2 * np.pi * x[:, None] * k[None, :] / length_m
        out = np.empty((x.size, 2 * n_harmonics + 1))
        out[:, 0] = 1 / np.sqrt(2)
        out[:, 1::2] = np.cos(th)
        out[:, 2::2] = np.sin(th)
        return out
    return np.sin(np.pi * x[:, None] * k[None, :] / length_m)


def default_harmonics(length_m: float, fastener_spacing_m: float) -> int:
    """Largest N with N < M/2, M = number of fasteners on the ring (docs/model.md, 'Cyclic model')."""
    m = int(round(length_m / fastener_spacing_m))
    return max(1, (m - 1) // 2)


def assemble_track(
    tp: TrackParams,
    length_m: float,
    n_harmonics: int,
    tunnel_EI_Nm2: float,
    tunnel_mass_kg_m: float,
    soil_k_N_m2: float,
    soil_mass_kg_m: float,
    basis: int = BASIS_PERIODIC,
    quasi_static_above_hz: float = 250.0,
) -> ModalTrack:
    """Modal matrices of rails, slab and tunnel for the given basis (see module docstring).

    Slab and tunnel modes whose uncoupled natural frequency sqrt(K_ii/m_i) exceeds
    ``quasi_static_above_hz`` are treated quasi-statically (no inertia): q_S = -K_SS^-1 K_SD q_D.
    Their short-wave dynamics lie far above the 20 Hz band of the indices, and integrating them
    explicitly would only cut the stable time step (stiff tunnel bending, Rayleigh damping).
    """
    kap = mode_wavenumbers(basis, length_m, n_harmonics)
    nm = kap.size
    lf = tp.fastener_spacing_m
    kf, cf = tp.fastener_kz_N_m / lf, tp.fastener_cz_Ns_m / lf
    kl, cl = tp.layer_k_N_m2, tp.layer_c_Ns_m2
    alpha, beta = tp.rayleigh_coefficients()
    mz = np.array([tp.rail_mass_kg_m, tp.rail_mass_kg_m, tp.slab_mass_kg_m,
                   tunnel_mass_kg_m + soil_mass_kg_m])
    coupling_k = np.array([
        [kf, 0.0, -kf, 0.0],
        [0.0, kf, -kf, 0.0],
        [-kf, -kf, 2 * kf + kl, -kl],
        [0.0, 0.0, -kl, kl + soil_k_N_m2],
    ])
    coupling_c = np.array([
        [cf, 0.0, -cf, 0.0],
        [0.0, cf, -cf, 0.0],
        [-cf, -cf, 2 * cf + cl, -cl],
        [0.0, 0.0, -cl, cl],
    ])
    bend = np.array([tp.rail_EI_vertical_Nm2, tp.rail_EI_vertical_Nm2, tp.slab_EI_Nm2,
                     tunnel_EI_Nm2])
    kz = np.empty((nm, 4, 4))
    cz = np.empty((nm, 4, 4))
    for a in range(nm):
        kb = bend * kap[a] ** 4
        kz[a] = coupling_k + np.diag(kb)
        cz[a] = coupling_c.copy()
        # Rayleigh damping of slab (bending) and tunnel (bending + soil spring)
        cz[a, 2, 2] += alpha * mz[2] + beta * kb[2]
        cz[a, 3, 3] += alpha * mz[3] + beta * (kb[3] + soil_k_N_m2)
    w_cut2 = (2 * np.pi * quasi_static_above_hz) ** 2
    dynamic = np.ones((nm, 4), dtype=np.bool_)
    static_map = np.zeros((nm, 4, 4))
    for a in range(nm):
        for i in (2, 3):
            dynamic[a, i] = kz[a, i, i] / mz[i] <= w_cut2
        S = np.flatnonzero(~dynamic[a])
        D = np.flatnonzero(dynamic[a])
        if S.size:
            static_map[a][np.ix_(S, D)] = -np.linalg.solve(kz[a][np.ix_(S, S)], kz[a][np.ix_(S, D)])
    ky = np.empty((nm, 2))
    cy = np.empty((nm, 2))
    kt = np.empty((nm, 2))
    ct = np.empty((nm, 2))
    for a in range(nm):
        ky[a, :] = tp.rail_EI_lateral_Nm2 * kap[a] ** 4 + tp.fastener_ky_N_m / lf
        cy[a, :] = tp.fastener_cy_Ns_m / lf
        kt[a, :] = tp.rail_torsion_GK_Nm2 * kap[a] ** 2 + tp.fastener_k_torsion_Nm_rad / lf
        ct[a, :] = tp.fastener_c_torsion_Nms_rad / lf
    return ModalTrack(
        basis=basis, length_m=float(length_m), n_harmonics=int(n_harmonics), kappa=kap,
        kz=kz, cz=cz, mz=mz, ky=ky, cy=cy, my=np.full(2, tp.rail_mass_kg_m), kt=kt, ct=ct,
        mt=np.full(2, tp.rail_polar_inertia_kgm2_m), static_map=static_map, dynamic=dynamic,
    )


def static_modal_deflection(track: ModalTrack, loads_z: np.ndarray, x_loads: np.ndarray,
                            layer_of_load: np.ndarray) -> np.ndarray:
    """Static vertical modal coordinates q (n_modes, nz) under point loads (N, downward).

    Solves K_a q_a = (2/L) sum_i P_i phi_a(x_i) e_layer(i) mode by mode.
    """
    phi = shape_functions(track.basis, track.length_m, track.n_harmonics,
                          np.mod(x_loads, track.length_m) if track.basis == BASIS_PERIODIC else x_loads)
    f = np.zeros((track.n_modes, track.nz))
    for i in range(len(loads_z)):
        f[:, layer_of_load[i]] += (2.0 / track.length_m) * loads_z[i] * phi[i]
    return np.linalg.solve(track.kz, f[..., None])[..., 0]


def static_modal_velocity(track: ModalTrack, loads_z: np.ndarray, x_loads: np.ndarray,
                          layer_of_load: np.ndarray, speed_m_s: float) -> np.ndarray:
    """Convected rate dq/dt of the static deflection of loads moving at ``speed_m_s``."""
    h = 1e-4
    qp = static_modal_deflection(track, loads_z, x_loads + h, layer_of_load)
    qm = static_modal_deflection(track, loads_z, x_loads - h, layer_of_load)
    return (qp - qm) / (2 * h) * speed_m_s


def condensed_stiffness(track: ModalTrack, a: int) -> tuple[np.ndarray, np.ndarray]:
    """(K_DD - K_DS K_SS^-1 K_SD, dynamic layer indices) of mode ``a``."""
    D = np.flatnonzero(track.dynamic[a])
    S = np.flatnonzero(~track.dynamic[a])
    k = track.kz[a]
    kdd = k[np.ix_(D, D)]
    if S.size:
        kdd = kdd - k[np.ix_(D, S)] @ np.linalg.solve(k[np.ix_(S, S)], k[np.ix_(S, D)])
    return kdd, D
