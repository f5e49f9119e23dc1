"""Settlement profiles: shapes, supports, sums and every validation path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver.settlement import (
    CompositeProfile,
    CosineTrough,
    GaussianTrough,
    NoSettlement,
    SampledProfile,
    SettlementProfile,
    sample_on_grid,
)


# --------------------------------------------------------------------------- cosine trough
def test_cosine_trough_shape_matches_spec_formula():
    s, A = 10.0, 0.1
    p = CosineTrough(s, A, centre_m=s / 2)  # x0 = 0: the spec's Z = A/2 (1 - cos(2 pi x / s))
    x = np.linspace(-5.0, 15.0, 2001)
    expected = np.where((x >= 0) & (x <= s), 0.5 * A * (1 - np.cos(2 * np.pi * x / s)), 0.0)
    np.testing.assert_allclose(p(x), expected, rtol=0, atol=1e-15)
    assert p(5.0) == pytest.approx(A, rel=1e-14)  # depth at the centre
    assert float(p(2.5)) == pytest.approx(A / 2, rel=1e-12)
    assert np.all(p(x) >= 0.0) and p(x).max() == pytest.approx(A)


def test_cosine_trough_zero_outside_and_continuous():
    p = CosineTrough(20.0, 0.15, centre_m=100.0)
    assert p.support() == (90.0, 110.0)
    assert p.start_m == 90.0
    x_out = np.array([-1e6, 0.0, 89.999, 110.001, 1e6])
    np.testing.assert_array_equal(p(x_out), 0.0)
    # continuity: value and slope vanish at both ends, no jump anywhere
    eps = 1e-6
    for xe in p.support():
        assert abs(float(p(xe - eps)) - float(p(xe + eps))) < 1e-12
    x = np.linspace(85, 115, 30001)
    assert np.max(np.abs(np.diff(p(x)))) < 0.15 * np.pi / 20 * 1e-3 * 1.01  # |dZ/dx| <= A pi/s


def test_cosine_trough_scalar_and_shape():
    p = CosineTrough(10.0, 0.1)
    assert np.shape(p(0.0)) == ()
    assert p(np.zeros((3, 4))).shape == (3, 4)
    assert p(0.0) == pytest.approx(0.1)
    assert CosineTrough(10.0, 0.0).is_zero()


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(wavelength_m=-3.0, depth_m=0.1), "wavelength_m"),
        (dict(wavelength_m=0.0, depth_m=0.1), "wavelength_m"),
        (dict(wavelength_m=math.inf, depth_m=0.1), "wavelength_m"),
        (dict(wavelength_m=10.0, depth_m=-0.01), "depth_m"),
        (dict(wavelength_m=10.0, depth_m=math.nan), "depth_m"),
        (dict(wavelength_m=10.0, depth_m=0.1, centre_m=math.inf), "centre_m"),
        (dict(wavelength_m="ten", depth_m=0.1), "wavelength_m"),
    ],
)
def test_cosine_trough_validation(kwargs, name):
    with pytest.raises(ValueError, match=name) as err:
        CosineTrough(**kwargs)
    assert "out of range" in str(err.value)


def test_wavelength_message_format():
    with pytest.raises(ValueError, match=r"wavelength_m=-3(\.0)? is out of range: must be"):
        CosineTrough(-3, 0.1)


# --------------------------------------------------------------------------- Gaussian trough
def test_gaussian_trough_shape():
    A, i, xc = 0.05, 4.0, 30.0
    p = GaussianTrough(A, i, centre_m=xc)
    assert p(xc) == pytest.approx(A)
    assert float(p(xc + i)) == pytest.approx(A * math.exp(-0.5))  # inflection point
    x = np.linspace(0, 60, 601)
    # the whole profile against the closed form A exp(-(x - xc)^2 / (2 i^2))
    np.testing.assert_allclose(p(x), A * np.exp(-0.5 * ((x - xc) / i) ** 2), rtol=1e-14, atol=0)
    np.testing.assert_allclose(p(x), p(2 * xc - x), rtol=1e-13)  # symmetric
    assert p.support() == (-math.inf, math.inf)
    lo, hi = p.extent(1e-6)
    assert float(p(hi)) == pytest.approx(1e-6 * A, rel=1e-9)
    assert hi - xc == pytest.approx(i * math.sqrt(-2.0 * math.log(1e-6)), rel=1e-12)
    assert hi - xc == pytest.approx(xc - lo)
    assert GaussianTrough(0.0, 4.0).support() == (0.0, 0.0)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(depth_m=-0.1, inflection_m=4.0), "depth_m"),
        (dict(depth_m=0.1, inflection_m=0.0), "inflection_m"),
        (dict(depth_m=0.1, inflection_m=-2.0), "inflection_m"),
        (dict(depth_m=0.1, inflection_m=4.0, centre_m=math.nan), "centre_m"),
    ],
)
def test_gaussian_trough_validation(kwargs, name):
    with pytest.raises(ValueError, match=name):
        GaussianTrough(**kwargs)


@pytest.mark.parametrize("tol", [0.0, -1.0, 1.0, 2.0, math.nan])
def test_extent_validation(tol):
    with pytest.raises(ValueError, match="rel_tol"):
        GaussianTrough(0.1, 4.0).extent(tol)


# --------------------------------------------------------------------------- sampled profile
def test_sampled_profile_interpolates_and_is_zero_outside():
    p = SampledProfile([0.0, 1.0, 3.0], [0.0, 0.02, 0.0])
    np.testing.assert_allclose(p([0.5, 1.0, 2.0, 2.5]), [0.01, 0.02, 0.01, 0.005])
    np.testing.assert_array_equal(p([-0.1, 3.1, 100.0]), 0.0)
    assert p.support() == (0.0, 3.0)
    # zero outside even if the end samples are not zero (documented jump)
    q = SampledProfile([0.0, 1.0], [0.01, 0.01])
    assert q(1.0) == pytest.approx(0.01) and q(1.0 + 1e-9) == 0.0
    assert p.x_m.flags.writeable is False


@pytest.mark.parametrize(
    "x, z, name",
    [
        ([0.0, 1.0, 1.0], [0, 0, 0], "x_m"),  # not strictly increasing
        ([0.0, 2.0, 1.0], [0, 0, 0], "x_m"),
        ([0.0, math.nan], [0, 0], "x_m"),
        ([0.0, 1.0], [0.0, math.inf], "z_m"),
        ([0.0, 1.0, 2.0], [0.0, 1.0], "z_m"),  # length mismatch
        ([0.0], [0.0], "x_m"),  # too few samples
        ([[0.0, 1.0]], [[0.0, 1.0]], "x_m"),  # not 1-D
        ([0.0, 1.0], [[0.0, 1.0]], "z_m"),
    ],
)
def test_sampled_profile_validation(x, z, name):
    with pytest.raises(ValueError, match=name):
        SampledProfile(x, z)


# --------------------------------------------------------------------------- composite / none
def test_composite_sums_parts():
    a = CosineTrough(10.0, 0.1, centre_m=0.0)
    b = GaussianTrough(0.05, 3.0, centre_m=4.0)
    c = SampledProfile([-2.0, 0.0, 2.0], [0.0, 0.01, 0.0])
    total = a + b + c
    assert isinstance(total, CompositeProfile)
    assert len(total.parts) == 3  # flattened
    x = np.linspace(-20, 20, 401)
    np.testing.assert_allclose(total(x), a(x) + b(x) + c(x), rtol=0, atol=1e-16)
    # and against the closed forms typed here: cosine over [-5, 5], Gaussian, hat on [-2, 2]
    ref = (np.where(np.abs(x) <= 5.0, 0.05 * (1 - np.cos(2 * np.pi * (x + 5.0) / 10.0)), 0.0)
           + 0.05 * np.exp(-0.5 * ((x - 4.0) / 3.0) ** 2)
           + np.where(np.abs(x) <= 2.0, 0.01 * (1 - np.abs(x) / 2.0), 0.0))
    np.testing.assert_allclose(total(x), ref, rtol=0, atol=1e-15)
    assert total.support() == (-math.inf, math.inf)
    np.testing.assert_allclose(sum([a, b, c])(x), total(x))
    two = CosineTrough(10.0, 0.1, 0.0) + CosineTrough(10.0, 0.05, 30.0)
    assert two.support() == (-5.0, 35.0)
    assert two(0.0) == pytest.approx(0.1) and two(30.0) == pytest.approx(0.05)
    assert two.extent() == (-5.0, 35.0)
    assert (a + GaussianTrough(0.05, 3.0, 4.0)).extent()[1] == pytest.approx(b.extent()[1])


def test_no_settlement():
    z = NoSettlement()
    np.testing.assert_array_equal(z(np.linspace(-5, 5, 11)), 0.0)
    assert z.support() == (0.0, 0.0) and z.is_zero()
    comp = CosineTrough(10.0, 0.1, 50.0) + NoSettlement()
    assert comp.support() == (45.0, 55.0)
    assert CompositeProfile((NoSettlement(), NoSettlement())).support() == (0.0, 0.0)
    assert CompositeProfile(()).support() == (0.0, 0.0)


def test_composite_validation():
    with pytest.raises(ValueError, match="parts"):
        CompositeProfile((CosineTrough(10, 0.1), 3.0))
    with pytest.raises(ValueError, match="parts"):
        CompositeProfile(5)
    with pytest.raises(ValueError, match="parts"):
        CompositeProfile(CosineTrough(10, 0.1))
    with pytest.raises(TypeError):
        CosineTrough(10, 0.1) + 1.0


def test_base_class_is_abstract():
    with pytest.raises(TypeError):
        SettlementProfile()  # type: ignore[abstract]


# --------------------------------------------------------------------------- evaluation inputs
def test_call_rejects_non_finite_x():
    with pytest.raises(ValueError, match="x_m"):
        CosineTrough(10, 0.1)(np.array([0.0, np.nan]))


def test_sample_on_grid():
    p = CosineTrough(10.0, 0.1, centre_m=5.0)
    x = np.arange(0.0, 10.0001, 0.1)
    np.testing.assert_array_equal(sample_on_grid(p, x), p(x))
    with pytest.raises(ValueError, match="profile"):
        sample_on_grid(lambda x: x, x)
    with pytest.raises(ValueError, match="x_m"):
        sample_on_grid(p, x[::-1])
    with pytest.raises(ValueError, match="x_m"):
        sample_on_grid(p, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="x_m"):
        sample_on_grid(p, [0.0, np.inf])
