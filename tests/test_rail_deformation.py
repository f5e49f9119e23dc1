"""Rail deformation from settlement: influence coefficients, Hetenyi check (spec 9.1),
analytical model versus the independent FE model, wavelength behaviour, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver.rail_deformation import (
    DEFAULT_RAIL_EI_NM2,
    DEFAULT_SLAB_EI_NM2,
    TrackStack,
    rail_layout,
    rail_profile_for,
    rail_profile_from_settlement,
    simply_supported_influence,
    winkler_green,
    winkler_hat_kernel,
)
from solver.settlement import CosineTrough, GaussianTrough, NoSettlement

# tests/ is on sys.path (pytest prepends the test modules' directory)
from analytical.winkler import (
    critical_speed,
    hetenyi_beta,
    hetenyi_deflection,
    moving_load_peak_deflection,
)
from reference.fe_beam import fe_rail_profile_from_settlement, fe_static_point_load

EI_RAIL = 2.059e11 * 3.217e-5
P0 = 75.71e3


def _trough_case(s, A=0.1, dx=0.1, pad=5.0):
    p = CosineTrough(s, A, centre_m=s / 2)
    x = np.arange(-pad, s + pad + 1e-9, dx)
    return p, x


# --------------------------------------------------------------------------- influence matrix
def _textbook_deflection(x, a, l, EI, P=1.0):
    """Simply supported beam, load P at a (b = l - a): Gere & Timoshenko."""
    b = l - a
    x = np.asarray(x, dtype=float)
    left = P * b * x * (l**2 - b**2 - x**2) / (6 * l * EI)
    right = P * a * (l - x) * (l**2 - a**2 - (l - x) ** 2) / (6 * l * EI)
    return np.where(x <= a, left, right)


@pytest.mark.parametrize("a", [0.3, 2.5, 5.0, 7.9])
def test_influence_matches_textbook_point_load(a):
    l, EI = 8.0, 3.0e6
    x = np.linspace(0.0, l, 33)
    R = simply_supported_influence(x, [a], l, EI)[:, 0]
    np.testing.assert_allclose(R, _textbook_deflection(x, a, l, EI), rtol=1e-12, atol=1e-18)
    # mid-span load: P l^3 / (48 EI)
    assert simply_supported_influence([4.0], [4.0], l, EI)[0, 0] == pytest.approx(l**3 / (48 * EI), rel=1e-13)
    assert R[0] == 0.0 and abs(R[-1]) < 1e-18  # simply supported ends


def test_influence_symmetric_and_positive_definite():
    l = 30.0
    xj = np.linspace(0.3, 29.7, 50)
    R = simply_supported_influence(xj, xj, l, EI_RAIL)
    np.testing.assert_allclose(R, R.T, rtol=1e-11, atol=0)
    assert np.all(np.linalg.eigvalsh(R) > 0)
    # load at the support: zero everywhere, no division by zero
    assert np.all(simply_supported_influence(xj, [l], l, EI_RAIL) == 0.0)


def test_influence_validation():
    with pytest.raises(ValueError, match="length_m"):
        simply_supported_influence([1.0], [1.0], -1.0, EI_RAIL)
    with pytest.raises(ValueError, match="EI_Nm2"):
        simply_supported_influence([1.0], [1.0], 2.0, 0.0)
    with pytest.raises(ValueError, match="x_eval_m"):
        simply_supported_influence([3.0], [1.0], 2.0, EI_RAIL)
    with pytest.raises(ValueError, match="x_load_m"):
        simply_supported_influence([1.0], [-0.5], 2.0, EI_RAIL)


def test_winkler_kernels():
    beta, k = 1.07, 1e9
    # the Green's function integrates to 1/k; the hat kernel is G convolved with a hat
    u = np.linspace(-40, 40, 400001)
    g = winkler_green(u, beta, k)
    assert np.trapezoid(g, u) == pytest.approx(1.0 / k, rel=1e-7)
    dx = 0.3
    hat = np.clip(1 - np.abs(u) / dx, 0, None)
    du = u[1] - u[0]
    for u0 in (0.0, 0.1, 0.45, 2.0):
        ref = np.trapezoid(winkler_green(u0 - u, beta, k) * hat, u)
        assert winkler_hat_kernel(u0, dx, beta, k) == pytest.approx(ref, rel=1e-6, abs=1e-9 * du / k)


# --------------------------------------------------------------------------- Hetenyi (spec 9.1)
def test_hetenyi_closed_form_values():
    k = 60e6 / 0.6
    beta = hetenyi_beta(k, EI_RAIL)
    assert beta == pytest.approx(1.394, abs=5e-4)
    w0 = float(hetenyi_deflection(0.0, P0, k, EI_RAIL))
    assert w0 * 1e3 == pytest.approx(0.528, abs=5e-4)
    assert TrackStack().beta_rail_per_m == pytest.approx(beta, rel=1e-12)
    # shape: first zero crossing at beta x = 3 pi / 4
    assert float(hetenyi_deflection(3 * math.pi / 4 / beta, P0, k, EI_RAIL)) == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize("offset", [0.0, 0.3])  # on a fastener, mid-bay
def test_discrete_support_fe_within_5_percent_of_hetenyi(offset):
    k = 60e6 / 0.6
    w0 = float(hetenyi_deflection(0.0, P0, k, EI_RAIL))
    res = fe_static_point_load(P0, rail_EI_Nm2=EI_RAIL, fastener_stiffness_N_m=60e6, fastener_spacing_m=0.6,
                               load_offset_m=offset)
    assert res.load_point_z_m == pytest.approx(w0, rel=0.05)
    assert res.load_point_z_m == pytest.approx(np.max(res.rail_z_m))
    assert np.sum(res.fastener_force_N) == pytest.approx(-P0, rel=1e-9)  # equilibrium
    # the whole deflection line follows Hetenyi (discrete supports: within 5 % of w0)
    xf = res.fastener_x_m
    np.testing.assert_allclose(-res.fastener_force_N / 60e6, hetenyi_deflection(xf - offset, P0, k, EI_RAIL),
                               atol=0.05 * w0)


def test_fe_point_load_validation():
    with pytest.raises(ValueError, match="load_offset_m"):
        fe_static_point_load(P0, load_offset_m=0.31)
    with pytest.raises(ValueError, match="n_fasteners_each_side"):
        fe_static_point_load(P0, n_fasteners_each_side=0)
    with pytest.raises(ValueError, match="load_N"):
        fe_static_point_load(math.nan)
    with pytest.raises(ValueError, match="element_max_m"):
        fe_static_point_load(P0, element_max_m=1.0)
    with pytest.raises(ValueError, match="fastener_stiffness_N_m"):
        fe_static_point_load(P0, fastener_stiffness_N_m=-1.0)


def test_moving_load_closed_form():
    k, m = 1e8, 60.64
    c = critical_speed(k, EI_RAIL, m)
    assert c == pytest.approx((4 * k * EI_RAIL / m**2) ** 0.25)
    w_static = float(hetenyi_deflection(0.0, P0, k, EI_RAIL))
    assert moving_load_peak_deflection(P0, k, EI_RAIL, m, 0.0) == pytest.approx(w_static)
    assert moving_load_peak_deflection(P0, k, EI_RAIL, m, 0.6 * c) == pytest.approx(w_static / 0.8)
    with pytest.raises(ValueError, match="v="):
        moving_load_peak_deflection(P0, k, EI_RAIL, m, c)
    with pytest.raises(ValueError, match="m="):
        critical_speed(k, EI_RAIL, 0.0)


# --------------------------------------------------------------------------- analytical vs FE
# Both models solve the same equations; what separates them is (i) the FE discretisation,
# Hermite cubics with h = l_f/4 = 0.15 m, error O((beta h)^4) ~ 1e-4 of the *deviation* of the rail
# from a rigid-body-like following of Z, and (ii) the FE slab being finite (free ends at the rail
# ends) where the analytical slab is infinite, which the 10/beta margin reduces to ~e^-10.
# Measured: ~6e-8 A at s = 10 m, 2e-9 A at s = 40 m. The tolerance 1e-5 A (1 um for A = 100 mm)
# is far below the 2 % the published check could resolve, yet 100x above what was measured.
@pytest.mark.parametrize("s", [10.0, 40.0])
def test_analytical_matches_fe(s):
    A = 0.1
    p, x = _trough_case(s, A)
    ana = rail_profile_for(p, x)
    fe = fe_rail_profile_from_settlement(x, p(x))
    np.testing.assert_array_equal(ana.fastener_x_m.round(9), fe.fastener_x_m.round(9))
    assert ana.rail_start_m == fe.rail_start_m and ana.rail_end_m == fe.rail_end_m
    assert np.max(np.abs(ana.rail_z_m - fe.rail_z_m)) < 1e-5 * A
    assert np.max(np.abs(ana.slab_z_m - fe.slab_z_m)) < 1e-5 * A
    fmax = np.max(np.abs(ana.fastener_force_N))
    assert np.max(np.abs(ana.fastener_force_N - fe.fastener_force_N)) < 1e-4 * fmax


def test_fe_converges_to_analytical_under_mesh_refinement():
    p, x = _trough_case(10.0)
    ana = rail_profile_for(p, x)
    d = [np.max(np.abs(fe_rail_profile_from_settlement(x, p(x), element_max_m=h).rail_z_m - ana.rail_z_m))
         for h in (0.3, 0.15)]
    assert d[1] < d[0] / 8  # O(h^4) would give 1/16


def test_analytical_matches_fe_non_default_stack():
    # one rail, softer fasteners, grid not aligned with the fasteners, Gaussian trough
    p = GaussianTrough(0.05, 3.0, centre_m=12.0)
    x = np.arange(0.0, 24.0 + 1e-9, 0.25)
    kw = dict(rails_per_slab=1, fastener_stiffness_N_m=25e6, fastener_spacing_m=0.625,
              slab_EI_Nm2=5e8, mortar_modulus_N_m2=4e8, fastener_offset_m=0.1)
    ana = rail_profile_for(p, x, **kw)
    fe = fe_rail_profile_from_settlement(x, p(x), **kw)
    assert np.max(np.abs(ana.rail_z_m - fe.rail_z_m)) < 1e-5 * 0.05
    np.testing.assert_allclose((ana.fastener_x_m - 0.1) / 0.625, np.round((ana.fastener_x_m - 0.1) / 0.625),
                               atol=1e-9)


# --------------------------------------------------------------------------- physics of the result
def test_long_wavelength_rail_follows_settlement():
    A = 0.1
    p, x = _trough_case(80.0, A)
    r = rail_profile_for(p, x)
    assert np.max(np.abs(r.rail_z_m - r.settlement_z_m)) < 0.01 * A
    assert np.max(np.abs(r.slab_z_m - r.settlement_z_m)) < 0.01 * A


@pytest.mark.parametrize("s, min_rel", [(5.0, 0.1), (10.0, 0.02)])
def test_short_wavelength_rail_differs_at_trough_ends(s, min_rel):
    A = 0.1
    p, x = _trough_case(s, A)
    r = rail_profile_for(p, x)
    diff = np.abs(r.rail_z_m - r.settlement_z_m)
    assert diff.max() > min_rel * A
    # the rail bridges the trough: shallower at the bottom, lifted ahead of / beyond the ends
    assert r.rail_z_m[np.argmin(np.abs(x - s / 2))] < A
    assert r.rail_z_m.min() < -1e-4 * A  # rail rises above its level just outside the trough
    # compared with the long-wave case the difference is far larger
    p80, x80 = _trough_case(80.0, A)
    r80 = rail_profile_for(p80, x80)
    assert diff.max() > 20 * np.max(np.abs(r80.rail_z_m - r80.settlement_z_m))


def test_rail_is_smooth_cubic_between_fasteners_and_forces_balance():
    p, x = _trough_case(10.0, dx=0.05)
    r = rail_profile_for(p, x)
    # rail: smooth (no kinks at grid or fastener points): second differences bounded
    d2 = np.diff(r.rail_z_m, 2) / 0.05**2
    assert np.max(np.abs(np.diff(d2))) < 0.05 * np.max(np.abs(d2))
    # fastener forces nearly self-equilibrated (rail end reactions negligible)
    assert abs(np.sum(r.fastener_force_N)) < 1e-5 * np.sum(np.abs(r.fastener_force_N))
    # compatibility F = k_f (slab - rail) at a fastener lying on the grid
    j = np.argmin(np.abs(r.fastener_x_m - 5.4))
    i = np.argmin(np.abs(x - r.fastener_x_m[j]))
    assert abs(x[i] - r.fastener_x_m[j]) < 1e-9
    assert r.fastener_force_N[j] == pytest.approx(60e6 * (r.slab_z_m[i] - r.rail_z_m[i]), rel=1e-6)


def test_uniform_and_zero_settlement():
    x = np.arange(0.0, 40.0, 0.1)
    r = rail_profile_from_settlement(x, np.full_like(x, 0.01))
    mid = slice(150, 250)  # >= 15 m (> 15/beta) from the step at the grid ends
    np.testing.assert_allclose(r.rail_z_m[mid], 0.01, rtol=1e-6)  # rigid-body settlement
    np.testing.assert_allclose(r.slab_z_m[mid], 0.01, rtol=1e-6)
    r0 = rail_profile_for(NoSettlement(), x)
    assert not np.any(r0.rail_z_m) and not np.any(r0.fastener_force_N)


def test_layout_and_margin():
    st = TrackStack()
    assert 0.9 < 1 / st.beta_min_per_m < 1.0
    assert st.default_margin_m == pytest.approx(10 / st.beta_min_per_m)
    assert DEFAULT_SLAB_EI_NM2 == pytest.approx(3.25e10 * 2.6 * 0.3**3 / 12)
    assert DEFAULT_RAIL_EI_NM2 == pytest.approx(EI_RAIL)
    lay = rail_layout(0.0, 20.0, 0.6, 5.0)
    assert lay.rail_start_m <= -5.0 and lay.rail_end_m >= 25.0
    assert lay.rail_length_m == pytest.approx(0.6 * lay.fastener_x_m.size)
    np.testing.assert_allclose(np.diff(lay.fastener_x_m), 0.6)
    r = rail_profile_from_settlement(np.arange(0, 20.01, 0.1), CosineTrough(10, 0.1, 10)(np.arange(0, 20.01, 0.1)),
                                     margin_m=3.0)
    assert r.rail_start_m <= -3.0 and r.rail_start_m > -3.6


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(rail_EI_Nm2=0.0), "rail_EI_Nm2"),
        (dict(fastener_stiffness_N_m=-60e6), "fastener_stiffness_N_m"),
        (dict(fastener_spacing_m=math.nan), "fastener_spacing_m"),
        (dict(slab_EI_Nm2=-1.0), "slab_EI_Nm2"),
        (dict(mortar_modulus_N_m2=0.0), "mortar_modulus_N_m2"),
        (dict(rails_per_slab=0), "rails_per_slab"),
        (dict(rails_per_slab=1.5), "rails_per_slab"),
        (dict(margin_m=-1.0), "margin_m"),
        (dict(margin_m=math.inf), "margin_m"),
        (dict(fastener_offset_m=math.nan), "fastener_offset_m"),
    ],
)
@pytest.mark.parametrize("solver", [rail_profile_from_settlement, fe_rail_profile_from_settlement])
def test_parameter_validation(solver, kwargs, name):
    x = np.arange(0.0, 10.0, 0.1)
    with pytest.raises(ValueError, match=name) as err:
        solver(x, np.zeros_like(x), **kwargs)
    assert "out of range" in str(err.value)


@pytest.mark.parametrize("solver", [rail_profile_from_settlement, fe_rail_profile_from_settlement])
def test_grid_validation(solver):
    x = np.arange(0.0, 10.0, 0.1)
    z = np.zeros_like(x)
    with pytest.raises(ValueError, match="x_m"):
        solver(x[::-1], z)
    with pytest.raises(ValueError, match="x_m"):
        solver(np.r_[x, 10.5], np.r_[z, 0.0])  # uneven spacing
    with pytest.raises(ValueError, match="x_m"):
        solver(x[:1], z[:1])
    with pytest.raises(ValueError, match="x_m"):
        solver(np.r_[x[:-1], np.nan], z)
    with pytest.raises(ValueError, match="settlement_z_m"):
        solver(x, z[:-1])
    with pytest.raises(ValueError, match="settlement_z_m"):
        solver(x, np.r_[z[:-1], np.inf])
    with pytest.raises(ValueError, match="x_m"):
        solver(x[None, :], z)
    if solver is fe_rail_profile_from_settlement:
        with pytest.raises(ValueError, match="element_max_m"):
            solver(x, z, element_max_m=0.0)
