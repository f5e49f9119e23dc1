"""The production kernel (:func:`solver.kernel.simulate_kernel`, the one every simulation runs)
against the Winkler-beam closed forms of docs/model.md, 'Closed-form checks' (checks 1 and 2).

The kernel is generic in its inputs: here the track is two uncoupled rails (layers 0 and 1),
each a CHN60 beam on a continuous Winkler bed (60 MN/m per 0.6 m) on the 120 m periodic ring
with a light bed damping, and the "vehicle" is one free wheelset (vertical DOF only) pressed
down by a fixed force of 2 P0: a fixed load P0 per wheel, carried through the production
Hertz contact. In a steady state the wheel no longer accelerates, so each wheel load is P0
exactly and the rail sees a constant point load (a damper from the wheel to the ground
only shortens the wheel's transient): Hetenyi's static deflection at rest, the
infinite-beam steady state P beta / (2 k sqrt(1 - alpha^2)) when the load moves at
alpha c_cr. Everything runs through the same grouped arrays (:func:`solver.kernel.pack`) and
the same compiled specialisation as :func:`solver.simulate.simulate`.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import solver.kernel as K
from solver.model import contact_vector
from solver.params import ModelParams
from solver.track import BASIS_PERIODIC, mode_wavenumbers, shape_functions

from analytical.winkler import critical_speed, hetenyi_deflection, moving_load_peak_deflection
from analytical.winkler_ring import ring_moving_load_deflection, ring_quasi_static_state

EI_RAIL = 2.059e11 * 3.217e-5
M_RAIL = 60.64
K_BED = 60e6 / 0.6
P0 = 75.71e3
RING_L = 120.0
RING_N = 300
RING_ZETA = 0.02  # of the foundation frequency sqrt(k/m): every mode decays at c/(2m) = 26 1/s
RING_C = 2.0 * RING_ZETA * math.sqrt(K_BED * M_RAIL)
C_CR = critical_speed(K_BED, EI_RAIL, M_RAIL)
WHEELSET_MASS = 2080.0
# viscous damper from the wheelset to the ground, about critical for the wheel bouncing on the
# two rails (point stiffness 2 x 2 k / beta): it damps the wheel's transient and exerts no
# force in a steady state (the wheel does not move vertically)
WHEEL_DAMPER = 2.0 * math.sqrt(2.0 * 2.0 * K_BED / 1.394 * WHEELSET_MASS)


def _winkler_track(n_harm: int = RING_N) -> K.TrackArrays:
    kap = mode_wavenumbers(BASIS_PERIODIC, RING_L, n_harm)
    nm = kap.size
    kz = np.zeros((nm, 2, 2))
    cz = np.zeros((nm, 2, 2))
    for r in range(2):
        kz[:, r, r] = EI_RAIL * kap**4 + K_BED
        cz[:, r, r] = RING_C
    zeros = np.zeros((nm, 2))
    return K.pack(K.TrackArrays, basis=BASIS_PERIODIC, length=RING_L, n_harm=n_harm, kz=kz,
                  cz=cz, mz_inv=np.full(2, 1.0 / M_RAIL), dyn=np.ones((nm, 2), np.bool_),
                  smap=np.zeros((nm, 2, 2)), ky=zeros, cy=zeros, my_inv=np.ones(2), kt=zeros,
                  ct=zeros, mt_inv=np.ones(2))


def _one_wheelset() -> K.VehicleArrays:
    """One wheelset (DOF y, z, roll, yaw, spin), only z free, 2 P0 down, a damper to ground."""
    mass = np.array([WHEELSET_MASS, WHEELSET_MASS, 800.0, 800.0, 100.0])
    f = np.zeros(5)
    f[1] = 2.0 * P0
    active = np.zeros(5, np.bool_)
    active[1] = True
    empty_i = np.zeros(0, np.int64)
    return K.pack(K.VehicleArrays, minv=1.0 / mass, k_indptr=np.zeros(6, np.int64),
                  k_indices=empty_i, k_data=np.zeros(0), c_indptr=np.array([0, 0, 1, 1, 1, 1]),
                  c_indices=np.array([1]), c_data=np.array([WHEEL_DAMPER]), f_grav=f, active=active,
                  ws_dof=np.arange(5, dtype=np.int64).reshape(1, 5), ws_x=np.zeros(1),
                  body_start=empty_i, d2=0.0)


def _run(speed: float, t_end: float, x0: float, from_rest: bool, n_harm: int = RING_N):
    """Production kernel run; returns (t, recorder, final state, track, dt)."""
    trk = _winkler_track(n_harm)
    cpar, G = contact_vector(ModelParams())
    # omega_max dt <= 0.9: the stiffest rail mode plus the Hertz springs (linearised at P0)
    # acting through every mode of both rails
    k_hertz = 1.5 * P0 ** (1.0 / 3.0) / G
    w2 = float(trk.kz[:, 0, 0].max()) / M_RAIL + k_hertz * 2.0 / RING_L * (n_harm + 0.5) / M_RAIL
    dt = 0.9 / math.sqrt(w2)
    n = int(math.ceil(t_end / dt))
    nm = trk.kz.shape[0]
    qz = np.zeros((nm, 2))
    vqz = np.zeros((nm, 2))
    xv = np.zeros(5)
    if not from_rest:
        q, qd = ring_quasi_static_state(P0, K_BED, EI_RAIL, RING_L, n_harm, x0, speed)
        qz[:] = q[:, None]
        vqz[:] = qd[:, None]
        w_under = float(shape_functions(BASIS_PERIODIC, RING_L, n_harm, [x0])[0] @ q)
        xv[1] = w_under + G * P0 ** (2.0 / 3.0)  # resting on the deflected rail at P0
    st = K.pack(K.KernelState, xv=xv, vv=np.zeros(5), qz=qz, vqz=vqz, qy=np.zeros((nm, 2)),
                vqy=np.zeros((nm, 2)), qt=np.zeros((nm, 2)), vqt=np.zeros((nm, 2)))
    rec = K.pack(K.Recorder, t=np.zeros(n), x=np.zeros(n), body=np.zeros((n, 0, K.N_REC_BODY)),
                 P=np.zeros((n, 1, 2)), Q=np.zeros((n, 1, 2)), eta=np.zeros((n, 4)),
                 zrail=np.zeros((n, 2)), counts=np.zeros(K.N_COUNTS, np.int64))
    exc = K.pack(K.ExcitationArrays, x0=0.0, dx=1.0, eta_zl=np.zeros(2), eta_zr=np.zeros(2),
                 eta_yl=np.zeros(2), eta_yr=np.zeros(2))
    run = K.pack(K.RunControl, speed=speed, dt=dt, n_steps=n, x_front0=x0, record_every=1,
                 flexible=True, lateral=False, track_offset=0.0)
    status, done = K.simulate_kernel(_one_wheelset(), cpar, trk, exc, run, st, rec)
    assert (status, done) == (0, n)
    return rec.t, rec, st, trk, dt


def test_fixed_load_at_rest_settles_to_hetenyi():
    """Spec 9.1 through the production kernel: a wheelset released just touching the
    undeflected ring (speed 0) settles, by the kernel's own dynamics, on Hetenyi's static deflection: the rail
    under each wheel at w0 = P0 beta / (2k) = 0.528 mm (the ring's modal series of the same N
    to 1e-6, Hetenyi's infinite beam to 0.2 %: measured 6e-9 and 0.06 %), each wheel load at P0
    (1e-6), and the whole deflected rail (from the final modal state) on Hetenyi's w(x) within
    0.2 % of w0, uplift included."""
    x0 = 60.0
    t, rec, st, trk, _ = _run(0.0, 0.5, x0, from_rest=True)
    w0 = float(hetenyi_deflection(0.0, P0, K_BED, EI_RAIL))
    assert w0 == pytest.approx(0.528e-3, rel=2e-3)
    tail = t >= 0.45
    under = rec.zrail[tail]
    assert np.all(np.isfinite(rec.zrail))
    # it really started from rest: rail undeflected, wheel just touching it (P = 0)
    assert rec.zrail[0, 0] == 0.0 and rec.P[0, 0, 0] == 0.0
    w_ring = float(ring_moving_load_deflection(0.0, P0, K_BED, EI_RAIL, M_RAIL, 0.0, RING_L,
                                               RING_N)[0])
    for side in range(2):
        assert np.max(np.abs(under[:, side] / w_ring - 1.0)) < 1e-6
        assert np.max(np.abs(rec.P[tail, 0, side] / P0 - 1.0)) < 1e-6
        assert abs(under[-1, side] / w0 - 1.0) < 2e-3
    # the deflected shape of the left rail, from the final modal state
    x = x0 + np.linspace(-6.0, 6.0, 241)
    w = shape_functions(BASIS_PERIODIC, RING_L, RING_N, x) @ st.qz[:, 0]
    w_cf = hetenyi_deflection(x - x0, P0, K_BED, EI_RAIL)
    assert np.max(np.abs(w - w_cf)) < 2e-3 * w0
    assert np.min(w) < -0.02 * w0  # the uplift at |x| ~ 3 pi / (4 beta)
    assert np.array_equal(st.qz[:, 0], st.qz[:, 1])  # two identical rails, one symmetric load


@pytest.mark.parametrize("alpha", [0.3, 0.6])
def test_moving_fixed_load_matches_infinite_beam_steady_state(alpha):
    """Spec 9.2 through the production kernel: the wheelset moving at alpha c_cr round the ring
    from the quasi-static state. After 0.4 s (transients damped to ~1e-4) the rail deflection
    under the wheel is steady (1e-5), equals the damped ring's modal steady state of the same
    N (2e-5; measured 3e-6 at alpha = 0.6) and the undamped infinite beam's
    P beta / (2 k sqrt(1 - alpha^2)) (0.2 %; measured 0.09 %), above the static value by the
    dynamic amplification; the wheel load is P0 (2e-5)."""
    v = alpha * C_CR
    t, rec, st, trk, _ = _run(v, 0.4, 10.0, from_rest=False)
    tail = t >= t[-1] - 0.05
    under = rec.zrail[tail, 0]
    mean = float(under.mean())
    assert (under.max() - under.min()) / mean < 1e-5
    w_cf = moving_load_peak_deflection(P0, K_BED, EI_RAIL, M_RAIL, v)
    w_ring = float(ring_moving_load_deflection(0.0, P0, K_BED, EI_RAIL, M_RAIL, v, RING_L,
                                               RING_N, RING_C)[0])
    assert mean == pytest.approx(w_ring, rel=2e-5)
    assert mean == pytest.approx(w_cf, rel=2e-3)
    w_static = moving_load_peak_deflection(P0, K_BED, EI_RAIL, M_RAIL, 0.0)
    assert mean / w_static > 1.0 / math.sqrt(1.0 - alpha**2) - 0.01
    assert np.max(np.abs(rec.P[tail, 0, :] / P0 - 1.0)) < 2e-5
    # the position the kernel recorded is the moving load's
    assert rec.x[-1] == pytest.approx(10.0 + v * t[-1], rel=1e-12)
