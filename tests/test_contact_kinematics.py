"""One definition of the wheel–rail contact (issue 8, item 6): solver/contact.py.

The contact rows (z_w + s b phi_w, y_w - r0 phi_w, r0 beta - s b psi, psi), the Hertz law and
its linearisation k_H = 3/2 P0^(1/3) / G are defined once and used by the model (static
equilibrium, stability limit), the time-stepping kernel and the fast evaluator. Each test below
checks one user against the helper by behaviour: what it computes equals what the helper gives,
and the helper itself against the formulas of docs/model.md, 'Contact' typed here independently.
"""

from __future__ import annotations

import numpy as np
import pytest

import solver.kernel as K
from solver import contact as C
from solver.fast import _contact_rows, frequency_response
from solver.model import build_model, max_frequency, static_equilibrium
from solver.params import ModelParams
from solver.vehicle import (
    BODY,
    BOGIE_1,
    BOGIE_2,
    DOF_PER_CAR,
    N_WHEELSETS_PER_CAR,
    PITCH,
    WHEELSET_1,
    WS_ROLL,
    WS_SPIN,
    WS_Y,
    WS_YAW,
    WS_Z,
    Z,
    dof_names,
    wheelset_start,
)


@pytest.fixture(scope="module")
def model():
    return build_model(ModelParams())


@pytest.fixture(scope="module")
def model2():
    return build_model(ModelParams().replace(vehicle__n_cars=2))


def _rows(m):
    vm = m.vehicle
    return C.contact_rows(vm.wheelset_dof, vm.n_dof, m.params.track.half_contact_distance_m,
                          m.params.vehicle.wheel_radius_m)


# --------------------------------------------------------------------------- the helper
@pytest.mark.parametrize("n_cars", [1, 2])
def test_contact_rows_are_the_spec_kinematics(n_cars, model, model2):
    """Contact point (0, s b, r0) of each wheelset: entries typed from the formulas."""
    m = model if n_cars == 1 else model2
    vm = m.vehicle
    b, r0 = m.params.track.half_contact_distance_m, m.params.vehicle.wheel_radius_m
    rows = _rows(m)
    n_w = 2 * vm.wheelset_dof.shape[0]
    assert n_w == 2 * N_WHEELSETS_PER_CAR * n_cars
    z, y, slip, yaw = (np.zeros((n_w, vm.n_dof)) for _ in range(4))
    for w in range(n_w // 2):
        car, j = divmod(w, N_WHEELSETS_PER_CAR)
        o = wheelset_start(car, j)
        for side, s in enumerate((-1.0, 1.0)):
            k = 2 * w + side
            z[k, o + WS_Z], z[k, o + WS_ROLL] = 1.0, s * b
            y[k, o + WS_Y], y[k, o + WS_ROLL] = 1.0, -r0
            slip[k, o + WS_SPIN], slip[k, o + WS_YAW] = r0, -s * b
            yaw[k, o + WS_YAW] = 1.0
    for got, want in zip(rows[:4], (z, y, slip, yaw)):
        assert np.array_equal(got, want)
    assert np.array_equal(rows.sides, np.tile([-1.0, 1.0], n_w // 2))
    assert np.array_equal(C.vertical_contact_rows(vm.wheelset_dof, vm.n_dof, b), z)


def test_named_dof_indices_match_the_layout():
    """The named offsets of solver/vehicle.py are the model's layout (35 DOF per car)."""
    assert DOF_PER_CAR == 35 and WHEELSET_1 == 15 and (BODY, BOGIE_1, BOGIE_2) == (0, 5, 10)
    names = dof_names(2)
    assert len(names) == 2 * DOF_PER_CAR
    assert names[BODY + Z] == "car0.body.z" and names[BOGIE_2 + PITCH] == "car0.bogie2.pitch"
    assert names[DOF_PER_CAR + BOGIE_1 + Z] == "car1.bogie1.z"
    assert names[wheelset_start(1, 3) + WS_SPIN] == "car1.ws4.spin"
    vm = build_model(ModelParams().replace(vehicle__n_cars=2)).vehicle
    for w in range(vm.wheelset_dof.shape[0]):
        car, j = divmod(w, N_WHEELSETS_PER_CAR)
        for col, name in ((WS_Y, "y"), (WS_Z, "z"), (WS_ROLL, "roll"), (WS_YAW, "yaw"),
                          (WS_SPIN, "spin")):
            assert vm.wheelset_dof[w, col] == wheelset_start(car, j) + col
            assert names[vm.wheelset_dof[w, col]] == f"car{car}.ws{j + 1}.{name}"


def test_hertz_law_and_its_linearisation():
    G = ModelParams().contact.hertz_constant(0.42)
    P0 = ModelParams().vehicle.static_wheel_load_N
    dz0 = C.hertz_compression(P0, G)
    assert dz0 == pytest.approx(93.1e-6, rel=2e-3)  # spec 9.5
    assert C.hertz_load(dz0, G) == pytest.approx(P0, rel=1e-14)
    assert C.hertz_load(-1e-6, G) == 0.0 and C.hertz_load(0.0, G) == 0.0
    dz = np.array([-1e-5, 0.0, 5e-5, dz0])
    np.testing.assert_array_equal(C.hertz_load(dz, G),
                                  [0.0, 0.0, (5e-5 / G) ** 1.5, (dz0 / G) ** 1.5])
    # the kernels' compilation of the same source
    for d in dz:
        assert C.hertz_load_jit(float(d), G) == pytest.approx(C.hertz_load(d, G), rel=1e-15)
    # k_H = dP/d(dz) at the static compression = 3/2 P0^(1/3) / G (central difference)
    h = 1e-9
    fd = (C.hertz_load(dz0 + h, G) - C.hertz_load(dz0 - h, G)) / (2 * h)
    assert C.hertz_stiffness(P0, G) == pytest.approx(fd, rel=1e-7)
    assert C.hertz_stiffness(P0, G) == pytest.approx(1.5 * P0 ** (1 / 3) / G, rel=1e-15)
    assert C.hertz_tangent_stiffness(dz0, G) == pytest.approx(C.hertz_stiffness(P0, G),
                                                              rel=1e-14)


# --------------------------------------------------------------------------- the model
@pytest.mark.parametrize("flexible", [False, True])
def test_static_equilibrium_is_the_helpers_contact(model2, flexible):
    """K X = F_g - T^T P with T the helper's rows and P its Hertz law of T X - z_rail."""
    m = model2
    vm = m.vehicle
    xv, P, z_rail = static_equilibrium(vm, m.track if flexible else None, m.cpar, 0.0)
    T = _rows(m).z
    # flexible: z_rail is the outer fixed-point iterate after P (|change| < 1e-13 m, i.e.
    # k_H x 1e-13 m ~ 1.5e-4 N ~ 2e-9 P0); rigid: z_rail = 0 and P the Newton iterate itself
    np.testing.assert_allclose(P.ravel(), C.hertz_load(T @ xv - z_rail.ravel(), m.hertz_G),
                               rtol=1e-8 if flexible else 1e-12)
    resid = vm.stiffness @ xv - vm.gravity_force + T.T @ P.ravel()
    vertical = np.abs(vm.gravity_force).max()
    assert np.max(np.abs(resid)) < 1e-9 * vertical


def test_stability_limit_uses_the_helpers_linearised_contact(model):
    """max_frequency on rigid track = the top eigenvalue of K + sum k_H g g^T, assembled here
    from the helper's rows and k_H."""
    vm = model.vehicle
    T = _rows(model).z
    kh = C.hertz_stiffness(model.static_wheel_load_N.ravel(), model.hertz_G)
    kk = vm.stiffness + T.T @ (kh[:, None] * T)
    d = 1 / np.sqrt(vm.mass)
    w_ref = np.sqrt(np.linalg.eigvalsh(d[:, None] * kk * d[None, :])[-1])
    assert max_frequency(model, None, False) == pytest.approx(w_ref, rel=1e-12)


# --------------------------------------------------------------------------- the kernel
def _random_state(m, seed):
    vm = m.vehicle
    rng = np.random.default_rng(seed)
    n_ws = vm.wheelset_dof.shape[0]
    xv = rng.normal(scale=1e-3, size=vm.n_dof)
    vv = rng.normal(scale=1e-2, size=vm.n_dof)
    dz0 = C.hertz_compression(m.params.vehicle.static_wheel_load_N, m.hertz_G)
    xv[vm.wheelset_dof[:, WS_Z]] = dz0 + rng.normal(scale=2e-5, size=n_ws)
    xv[vm.wheelset_dof[:, WS_ROLL]] = rng.normal(scale=2e-5, size=n_ws)
    shape = (n_ws, 2)
    z_rail = rng.normal(scale=1e-5, size=shape)
    eta_z = rng.normal(scale=1e-5, size=shape)
    eta_z[0, 0] = 1.0  # this wheel has lost contact
    y_rail, eta_y, deta_y = (rng.normal(scale=s, size=shape) for s in (1e-4, 1e-3, 1e-3))
    return xv, vv, z_rail, eta_z, y_rail, eta_y, deta_y


def test_kernel_wheel_forces_use_the_helpers_kinematics(model2):
    """P, Q, F_x of the kernel's wheel_forces against a numpy evaluation of the same law with
    the helper's rows (Kalker creep, Shen–Hedrick–Elkins saturation, coned tread, flange)."""
    m = model2
    vm = m.vehicle
    cp = m.cpar
    speed = 25.0
    xv, vv, z_rail, eta_z, y_rail, eta_y, deta_y = _random_state(m, 3)
    n_ws = vm.wheelset_dof.shape[0]
    P, Q, Fx = (np.zeros((n_ws, 2)) for _ in range(3))
    nc, ns = K.wheel_forces(z_rail, y_rail, eta_z, eta_y, deta_y, xv, vv, vm.wheelset_dof, cp,
                            speed, True, P, Q, Fx)
    rows = _rows(m)
    G, r0, lam, mu = cp[K.C_G], cp[K.C_R0], cp[K.C_LAMBDA], cp[K.C_MU]
    s = rows.sides
    P_ref = C.hertz_load(rows.z @ xv - z_rail.ravel() - eta_z.ravel(), G)
    np.testing.assert_allclose(P.ravel(), P_ref, rtol=1e-12, atol=0)
    assert nc == 1 and P[0, 0] == 0.0
    y_rel = rows.y @ xv - y_rail.ravel() - eta_y.ravel()
    xi_x = -s * lam * y_rel / r0 + rows.slip @ vv / speed
    xi_y = (rows.y @ vv - speed * deta_y.ravel()) / speed - rows.yaw @ xv
    xi_sp = -rows.yaw @ vv / speed + s * lam / r0
    ratio = P_ref / cp[K.C_PREF]
    fx = -cp[K.C_F11] * ratio ** (2 / 3) * xi_x
    fy = -cp[K.C_F22] * ratio ** (2 / 3) * xi_y - cp[K.C_F23] * ratio * xi_sp
    fres = np.hypot(fx, fy)
    with np.errstate(divide="ignore", invalid="ignore"):
        eps = fres / (mu * P_ref)
        sat = np.where(eps < 3, mu * P_ref * (eps - eps ** 2 / 3 + eps ** 3 / 27), mu * P_ref)
        scale = np.where((fres > 0) & (P_ref > 0), sat / fres, 0.0)
    assert ns == int(np.sum((eps >= 3) & (P_ref > 0)))
    q = fy * scale - s * P_ref * np.tan(lam)
    over = s * y_rel - cp[K.C_CLEAR]
    q = q - np.where(over > 0, s * cp[K.C_KFL] * over, 0.0)
    np.testing.assert_allclose(Fx.ravel(), fx * scale, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(Q.ravel(), q, rtol=1e-9, atol=1e-9)


def test_kernel_wheel_loads_act_through_the_transposed_rows(model2):
    """The generalised forces the kernel applies are T^T of the helper's rows (virtual work):
    Yc^T Q - Tz^T P + Xs^T F_x."""
    m = model2
    vm = m.vehicle
    rng = np.random.default_rng(5)
    n_ws = vm.wheelset_dof.shape[0]
    P, Q, Fx = (rng.normal(scale=1e4, size=(n_ws, 2)) for _ in range(3))
    n = vm.n_dof
    zero = np.zeros(n)
    gen, av = np.zeros(n), np.zeros(n)
    K.vehicle_accelerations(zero, np.ones(n), np.ones(n, np.bool_), vm.wheelset_dof,
                            m.cpar[K.C_R0], m.cpar[K.C_B], P, Q, Fx, zero, zero, gen, av)
    rows = _rows(m)
    ref = rows.y.T @ Q.ravel() - rows.z.T @ P.ravel() + rows.slip.T @ Fx.ravel()
    np.testing.assert_allclose(av, ref, rtol=1e-12, atol=1e-9)


# --------------------------------------------------------------------------- fast evaluator
def test_fast_evaluator_uses_the_helpers_rows_and_stiffness(model):
    """Its rows are the helper's; at a frequency far above every wheel and rail resonance the
    wheel and rail stand still and dP per unit vertical input is the Hertz spring alone,
    -k_H = -3/2 P0^(1/3) / G of the helper."""
    for got, want in zip(_contact_rows(model), _rows(model)):
        assert np.array_equal(got, want)
    H = frequency_response(model, 25.0, np.array([1e6]))
    n_w = 2 * model.vehicle.wheelset_dof.shape[0]
    dP = H[0, 2:2 + n_w, :n_w]  # dP of every wheel per unit eta_z of every wheel
    kh = C.hertz_stiffness(model.static_wheel_load_N.ravel(), model.hertz_G)
    np.testing.assert_allclose(np.diag(dP).real, -kh, rtol=1e-3)
    off = dP - np.diag(np.diag(dP))
    assert np.max(np.abs(off)) < 1e-3 * kh.min()
