"""Tests of solver.tunnel (FE library solver.fe2d, mesher solver.tunnel_mesh): the tunnel section
and its soil foundation derived by 2D FE."""

from __future__ import annotations

import dataclasses
import math
import time

import pytest

from solver.tunnel import (
    DEFAULT_SOIL_LAYERS,
    SoilLayer,
    SoilSupport,
    TunnelSection,
    _soil_support_cached,
    soil_support,
)

# tests/ is on sys.path (pytest prepends the test modules' directory)
from analytical.tunnel_support import (
    annulus_inclusion_stiffness_exact,
    equivalent_soil_layer,
    vesic_foundation_modulus,
    vesic_support_estimate,
)
from reference.fe_annulus import annulus_inclusion_stiffness_fe


def _scaled(layers, factor_E=1.0):
    return tuple(dataclasses.replace(x, youngs_modulus_Pa=x.youngs_modulus_Pa * factor_E)
                 for x in layers)


# ------------------------------------------------------------------ data and section properties


def test_default_layers_are_the_spec_table_in_SI():
    t = [(x.thickness_m, x.density_kg_m3, x.youngs_modulus_Pa, x.poisson)
         for x in DEFAULT_SOIL_LAYERS]
    assert t == [(5.0, 1800.0, 7.0e6, 0.32), (10.0, 1780.0, 5.0e6, 0.32),
                 (15.0, 1890.0, 3.9e6, 0.32), (5.0, 1910.0, 6.6e6, 0.35),
                 (5.0, 1890.0, 4.0e6, 0.32)]
    assert sum(x.thickness_m for x in DEFAULT_SOIL_LAYERS) == 40.0


def test_tunnel_section_properties():
    t = TunnelSection()
    assert t.area_m2 == pytest.approx(math.pi / 4 * (8.3 ** 2 - 7.5 ** 2), rel=1e-12)
    assert t.second_moment_m4 == pytest.approx(math.pi / 64 * (8.3 ** 4 - 7.5 ** 4), rel=1e-12)
    assert t.mass_per_m_kg_m == pytest.approx(2400 * t.area_m2, rel=1e-12)
    assert t.bending_stiffness_Nm2 == pytest.approx(0.15 * 3.2e10 * t.second_moment_m4,
                                                    rel=1e-12)
    assert 0 < t.joint_stiffness_factor < 1
    assert t.axis_depth_m - t.outer_radius_m > 0


def test_equivalent_layer_is_thickness_weighted():
    eq = equivalent_soil_layer(DEFAULT_SOIL_LAYERS)
    assert eq.youngs_modulus_Pa == pytest.approx(
        (5 * 7.0e6 + 10 * 5.0e6 + 15 * 3.9e6 + 5 * 6.6e6 + 5 * 4.0e6) / 40, rel=1e-12)
    part = equivalent_soil_layer(DEFAULT_SOIL_LAYERS, 3.0, 7.0)  # 2 m of layer 1, 2 m of layer 2
    assert part.youngs_modulus_Pa == pytest.approx(6.0e6, rel=1e-12)
    assert part.thickness_m == pytest.approx(4.0)


# ------------------------------------------------------------------ closed form of the FE code


def test_exact_annulus_formula_limits():
    E, nu, a = 1.0e7, 0.3, 1.0
    G, kap = E / (2 * (1 + nu)), 3 - 4 * nu
    # large annulus: -> classical 8 pi G (1 - nu) / (kappa ln(R/a)) (log-slowly), precisely
    # 1/K -> (kappa ln(R/a) - 1/kappa) / (8 pi G (1 - nu))
    R = 1e8
    K = annulus_inclusion_stiffness_exact(a, R, E, nu)
    assert 1 / K == pytest.approx((kap * math.log(R / a) - 1 / kap)
                                  / (8 * math.pi * G * (1 - nu)), rel=1e-9)
    classical = [8 * math.pi * G * (1 - nu) / (kap * math.log(r)) for r in (1e3, 1e8)]
    ratios = [annulus_inclusion_stiffness_exact(a, r, E, nu) / c
              for r, c in zip((1e3, 1e8), classical)]
    assert abs(ratios[1] - 1) < abs(ratios[0] - 1) < 0.05
    # thin annulus h: pi a (lambda + 3 G) / h = pi a G kappa / ((1 - 2 nu) h)
    h = 1e-4
    assert annulus_inclusion_stiffness_exact(a, a + h, E, nu) == pytest.approx(
        math.pi * a * G * kap / ((1 - 2 * nu) * h), rel=1e-3)


@pytest.mark.parametrize("R_over_a, nu", [(20.0, 0.3), (5.0, 0.45), (100.0, 0.2), (1.5, 0.32)])
def test_fe_rigid_disc_in_clamped_annulus_matches_closed_form(R_over_a, nu):
    exact = annulus_inclusion_stiffness_exact(2.0, 2.0 * R_over_a, 5.0e6, nu)
    fe = annulus_inclusion_stiffness_fe(2.0, 2.0 * R_over_a, 5.0e6, nu, n_theta=96)
    assert fe == pytest.approx(exact, rel=0.01)


def test_fe_annulus_converges_at_second_order():
    exact = annulus_inclusion_stiffness_exact(1.0, 20.0, 1.0e7, 0.3)
    e32 = annulus_inclusion_stiffness_fe(1.0, 20.0, 1.0e7, 0.3, n_theta=32) / exact - 1
    e128 = annulus_inclusion_stiffness_fe(1.0, 20.0, 1.0e7, 0.3, n_theta=128) / exact - 1
    assert abs(e128) < 1e-3
    assert abs(e128) < abs(e32) / 10  # h/4 -> error / 16 for a second-order method


# ------------------------------------------------------------------ the default soil support


def test_default_support_is_fast_and_plausible():
    _soil_support_cached.cache_clear()
    t0 = time.perf_counter()
    s = soil_support()
    dt = time.perf_counter() - t0
    assert isinstance(s, SoilSupport)
    assert dt < 3.0
    assert 1e6 < s.vertical_stiffness_N_m2 < 1e8
    assert 1e6 < s.lateral_stiffness_N_m2 < 1e8
    assert s.vertical_participating_mass_kg_m > 0
    assert s.lateral_participating_mass_kg_m > 0
    assert 0.05 < s.vertical_frequency_hz < 5.0
    assert 0.3 < s.vertical_mode_share <= 1.0
    assert s.tunnel_mass_kg_m == pytest.approx(TunnelSection().mass_per_m_kg_m, rel=0.01)
    # SDOF (k, m_tunnel + m_s) reproduces the dominant mode's frequency by construction
    w = math.sqrt(s.vertical_stiffness_N_m2
                  / (s.tunnel_mass_kg_m + s.vertical_participating_mass_kg_m))
    assert w / (2 * math.pi) == pytest.approx(s.vertical_frequency_hz, rel=1e-9)
    assert s.n_nodes > 500
    assert soil_support() is s  # cached


def test_mesh_convergence_of_default_problem():
    coarse = soil_support(mesh_size_m=0.6)
    fine = soil_support(mesh_size_m=0.15)
    assert coarse.vertical_stiffness_N_m2 == pytest.approx(fine.vertical_stiffness_N_m2,
                                                           rel=0.02)
    assert coarse.lateral_stiffness_N_m2 == pytest.approx(fine.lateral_stiffness_N_m2,
                                                          rel=0.02)
    assert coarse.vertical_frequency_hz == pytest.approx(fine.vertical_frequency_hz, rel=0.02)
    assert fine.n_nodes > 3 * coarse.n_nodes


def test_linearity_in_soil_modulus():
    base = soil_support(lining="rigid")
    double = soil_support(_scaled(DEFAULT_SOIL_LAYERS, 2.0), lining="rigid")
    assert double.vertical_stiffness_N_m2 == pytest.approx(2 * base.vertical_stiffness_N_m2,
                                                           rel=1e-8)
    assert double.lateral_stiffness_N_m2 == pytest.approx(2 * base.lateral_stiffness_N_m2,
                                                          rel=1e-8)
    assert double.vertical_frequency_hz == pytest.approx(
        math.sqrt(2) * base.vertical_frequency_hz, rel=1e-6)
    assert double.vertical_participating_mass_kg_m == pytest.approx(
        base.vertical_participating_mass_kg_m, rel=1e-6)
    # elastic lining: the (unscaled) concrete ring is far stiffer than the soil -> nearly linear
    e1 = soil_support()
    e2 = soil_support(_scaled(DEFAULT_SOIL_LAYERS, 2.0))
    assert e2.vertical_stiffness_N_m2 / e1.vertical_stiffness_N_m2 == pytest.approx(2.0,
                                                                                   rel=0.02)


def test_rigid_lining_is_slightly_stiffer_than_elastic():
    el = soil_support(lining="elastic")
    rg = soil_support(lining="rigid")
    assert rg.vertical_stiffness_N_m2 >= el.vertical_stiffness_N_m2
    assert rg.vertical_stiffness_N_m2 == pytest.approx(el.vertical_stiffness_N_m2, rel=0.02)


def test_stiffer_layers_give_stiffer_support():
    base = soil_support()
    stiff = list(DEFAULT_SOIL_LAYERS)
    stiff[2] = dataclasses.replace(stiff[2], youngs_modulus_Pa=10.0e6)  # layer at the invert
    s = soil_support(stiff)
    assert s.vertical_stiffness_N_m2 > 1.1 * base.vertical_stiffness_N_m2
    assert s.lateral_stiffness_N_m2 > 1.1 * base.lateral_stiffness_N_m2
    assert s.vertical_frequency_hz > base.vertical_frequency_hz


def test_default_support_within_factor_3_of_vesic():
    # Vesic with the thickness-weighted E and nu of the whole table (E = 4.91 MPa, nu = 0.324),
    # B = outer diameter 8.3 m, EI = joint factor * E_c * I
    k_vesic = vesic_support_estimate(DEFAULT_SOIL_LAYERS, TunnelSection())
    eq = equivalent_soil_layer(DEFAULT_SOIL_LAYERS)
    t = TunnelSection()
    assert k_vesic == pytest.approx(vesic_foundation_modulus(
        eq.youngs_modulus_Pa, eq.poisson, t.outer_diameter_m, t.bending_stiffness_Nm2))
    s = soil_support()
    for k in (s.vertical_stiffness_N_m2, s.lateral_stiffness_N_m2):
        assert k_vesic / 3 < k < 3 * k_vesic
    # embedded tunnel (soil all around) is stiffer than Vesic's surface beam
    assert s.vertical_stiffness_N_m2 > k_vesic


def test_vesic_formula_value():
    # 0.65 (E B^4/EI)^(1/12) E/(1-nu^2) with E B^4 / EI = 1
    assert vesic_foundation_modulus(1.0e7, 0.3, 2.0, 1.0e7 * 16.0) == pytest.approx(
        0.65 * 1.0e7 / (1 - 0.09), rel=1e-12)


def test_homogeneous_layer_frequencies_match_soil_column():
    # one 40 m layer on a rigid base: 1D column modes f = V / (4 H)
    lay = (SoilLayer(40.0, 1850.0, 5.0e6, 0.32),)
    E, nu, rho, H = 5.0e6, 0.32, 1850.0, 40.0
    vp = math.sqrt(E * (1 - nu) / ((1 + nu) * (1 - 2 * nu)) / rho)
    vs = math.sqrt(E / (2 * (1 + nu)) / rho)
    s = soil_support(lay, lining="rigid")
    assert s.vertical_frequency_hz == pytest.approx(vp / (4 * H), rel=0.05)
    wide = soil_support(lay, box_width_m=400.0, lining="rigid", mesh_size_m=0.5)
    assert wide.lateral_frequency_hz == pytest.approx(vs / (4 * H), rel=0.10)


def test_shallow_and_deep_tunnels_mesh():
    shallow = soil_support(tunnel=TunnelSection(axis_depth_m=6.0))
    deep = soil_support(tunnel=TunnelSection(axis_depth_m=34.0))
    base = soil_support()
    # close to the free surface: softer; close to the fixed bottom: stiffer
    assert shallow.vertical_stiffness_N_m2 < base.vertical_stiffness_N_m2
    assert deep.vertical_stiffness_N_m2 > base.vertical_stiffness_N_m2


# ------------------------------------------------------------------ ValueError paths


def _raises(fn, *names):
    with pytest.raises(ValueError) as ei:
        fn()
    msg = str(ei.value)
    for n in names:
        assert n in msg, msg
    return msg


@pytest.mark.parametrize("field, value", [
    ("thickness_m", 0.0), ("thickness_m", -1.0), ("density_kg_m3", 0.0),
    ("youngs_modulus_Pa", -5.0), ("youngs_modulus_Pa", float("nan")), ("poisson", 0.5),
    ("poisson", -0.1), ("thickness_m", "abc"),
])
def test_soil_layer_validation(field, value):
    kw = dict(thickness_m=5.0, density_kg_m3=1800.0, youngs_modulus_Pa=7e6, poisson=0.3)
    kw[field] = value
    _raises(lambda: SoilLayer(**kw), f"SoilLayer.{field}", repr(value))


@pytest.mark.parametrize("field, value", [
    ("outer_diameter_m", 0.0), ("inner_diameter_m", -1.0), ("inner_diameter_m", 8.3),
    ("inner_diameter_m", 9.0), ("density_kg_m3", 0.0), ("youngs_modulus_Pa", 0.0),
    ("poisson", 0.5), ("poisson", -0.2), ("axis_depth_m", 4.0), ("axis_depth_m", 4.15),
    ("joint_stiffness_factor", 0.0), ("joint_stiffness_factor", 1.5),
    ("axis_depth_m", float("inf")),
])
def test_tunnel_section_validation(field, value):
    _raises(lambda: TunnelSection(**{field: value}), f"TunnelSection.{field}", repr(value))


def test_soil_support_validation():
    _raises(lambda: soil_support([]), "layers")
    _raises(lambda: soil_support([1, 2]), "layers")
    _raises(lambda: soil_support(5), "layers")
    _raises(lambda: soil_support(tunnel="big"), "tunnel", "'big'")
    _raises(lambda: soil_support(box_width_m=16.0), "box_width_m", "16.0", "> 16.6")
    _raises(lambda: soil_support(box_width_m=float("nan")), "box_width_m")
    _raises(lambda: soil_support(box_depth_m=41.0), "box_depth_m", "41.0", "<= 40")
    _raises(lambda: soil_support(box_depth_m=20.0), "box_depth_m", "20.0", ">= 20.1875")
    short = (SoilLayer(18.0, 1800.0, 5e6, 0.3),)
    _raises(lambda: soil_support(short), "box_depth_m", "18.0", "20.1875")
    _raises(lambda: soil_support(tunnel=TunnelSection(axis_depth_m=5.0)),
            "axis_depth_m", "5.0", "5.1875")
    _raises(lambda: soil_support(mesh_size_m=0.01), "mesh_size_m", "0.01", ">= 0.05")
    _raises(lambda: soil_support(mesh_size_m=3.0), "mesh_size_m", "3.0", "<= 2.075")
    _raises(lambda: soil_support(lining="soft"), "lining", "'soft'", "'elastic'", "'rigid'")


def test_helper_validation():
    _raises(lambda: vesic_foundation_modulus(0.0, 0.3, 8.3, 1e11), "E_s", "0.0")
    _raises(lambda: vesic_foundation_modulus(5e6, 0.5, 8.3, 1e11), "nu_s", "0.5")
    _raises(lambda: vesic_foundation_modulus(5e6, 0.3, -1.0, 1e11), "width_m", "-1.0")
    _raises(lambda: vesic_foundation_modulus(5e6, 0.3, 8.3, 0.0), "EI_beam", "0.0")
    _raises(lambda: equivalent_soil_layer(DEFAULT_SOIL_LAYERS, -1.0), "z_top_m", "-1.0")
    _raises(lambda: equivalent_soil_layer(DEFAULT_SOIL_LAYERS, 40.0), "z_top_m", "40.0")
    _raises(lambda: equivalent_soil_layer(DEFAULT_SOIL_LAYERS, 10.0, 10.0), "z_bottom_m", "10.0")
    _raises(lambda: equivalent_soil_layer(DEFAULT_SOIL_LAYERS, 0.0, 41.0), "z_bottom_m", "41.0")
    _raises(lambda: equivalent_soil_layer([]), "layers")
    _raises(lambda: annulus_inclusion_stiffness_exact(0.0, 2.0, 1e7, 0.3), "inner_radius_m")
    _raises(lambda: annulus_inclusion_stiffness_exact(2.0, 2.0, 1e7, 0.3), "outer_radius_m")
    _raises(lambda: annulus_inclusion_stiffness_exact(1.0, 2.0, 0.0, 0.3), "youngs_modulus_Pa")
    _raises(lambda: annulus_inclusion_stiffness_exact(1.0, 2.0, 1e7, 0.5), "poisson")
    _raises(lambda: annulus_inclusion_stiffness_fe(1.0, 0.5, 1e7, 0.3), "outer_radius_m")
    _raises(lambda: annulus_inclusion_stiffness_fe(1.0, 2.0, 1e7, 0.3, n_theta=4), "n_theta", "4")
    _raises(lambda: annulus_inclusion_stiffness_fe(1.0, 2.0, 1e7, 0.3, n_theta=16.5),
            "n_theta", "16.5")
