"""Tests for solver.irregularity (docs/model.md, 'Track irregularity')."""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest
from scipy.signal import welch

from solver import irregularity as irr
from solver.irregularity import (
    GERMAN_HIGH,
    GERMAN_LOW,
    GermanSpectrum,
    IrregularityProfile,
    german_spectrum,
    read_irregularity_csv,
    rms_german,
    sample_german,
    write_irregularity_csv,
)

HEADER = "distance_m,left_vertical_m,right_vertical_m,left_lateral_m,right_lateral_m\n"


# --- spectra ------------------------------------------------------------------------------
def test_constants_and_levels():
    assert GERMAN_LOW.A_v == 4.032e-7 and GERMAN_LOW.A_a == 2.119e-7 and GERMAN_LOW.A_g == 5.32e-8
    assert GERMAN_HIGH.A_v == 1.080e-6 and GERMAN_HIGH.A_a == 6.125e-7 and GERMAN_HIGH.A_g == 1.032e-7
    assert (GERMAN_LOW.Wc, GERMAN_LOW.Wr, GERMAN_LOW.Ws, GERMAN_LOW.b) == (0.8246, 0.0206, 0.438, 0.75)
    assert german_spectrum("german-low") == GERMAN_LOW == german_spectrum("low") == GermanSpectrum.low()
    assert german_spectrum("German-High") == GERMAN_HIGH == german_spectrum("high") == GermanSpectrum.high()
    with pytest.raises(ValueError, match="level='medium'"):
        german_spectrum("medium")
    with pytest.raises(dataclasses.FrozenInstanceError):
        GERMAN_LOW.A_v = 1.0  # frozen


def test_spectrum_formulas_vectorised():
    s = GERMAN_LOW
    W = np.array([0.1, 0.5, 2.0])
    base = s.Wc**2 / ((W**2 + s.Wr**2) * (W**2 + s.Wc**2))
    hp = W**2 / (W**2 + s.Ws**2)
    np.testing.assert_allclose(s.vertical(W), s.A_v * base)
    np.testing.assert_allclose(s.alignment(W), s.A_a * base)
    np.testing.assert_allclose(s.cross_level(W), s.A_v / s.b**2 * base * hp)
    np.testing.assert_allclose(s.gauge(W), s.A_g * base * hp)
    assert np.isscalar(s.vertical(0.3)) or np.ndim(s.vertical(0.3)) == 0
    np.testing.assert_allclose(s.psd("cross-level", W), s.cross_level(W))
    assert s.cross_level(0.0) == 0.0


def test_spectrum_bad_input():
    with pytest.raises(ValueError, match="W="):
        GERMAN_LOW.vertical(-1.0)
    with pytest.raises(ValueError, match="W="):
        GERMAN_LOW.gauge([0.1, np.nan])
    with pytest.raises(ValueError, match="A_v=-1"):
        GermanSpectrum(A_v=-1.0, A_a=1e-7, A_g=1e-8)
    with pytest.raises(ValueError, match="b=0"):
        GermanSpectrum(A_v=1e-7, A_a=1e-7, A_g=1e-8, b=0.0)
    with pytest.raises(ValueError, match="component='roll'"):
        GERMAN_LOW.psd("roll", 1.0)


def test_analytic_rms_reference():
    # docs/model.md, 'Track irregularity': low interference, 1-80 m: vertical 2.07 mm, alignment 1.50 mm
    assert rms_german("vertical", "low", 1.0, 80.0) == pytest.approx(2.07e-3, rel=0.01)
    assert rms_german("alignment", "german-low", 1.0, 80.0) == pytest.approx(1.50e-3, rel=0.01)
    for comp in ("vertical", "alignment", "cross_level", "gauge"):
        assert rms_german(comp, "high") > rms_german(comp, "low")
    # scaling with A: vertical rms ratio = sqrt(A_v ratio)
    assert rms_german("vertical", "high") / rms_german("vertical", "low") == pytest.approx(
        math.sqrt(1.080e-6 / 4.032e-7), rel=1e-9
    )


def test_rms_bad_input():
    with pytest.raises(ValueError, match="component='twist'"):
        rms_german("twist", "low")
    with pytest.raises(ValueError, match="level='x'"):
        rms_german("vertical", "x")
    with pytest.raises(ValueError, match="wavelength_max_m=1.0"):
        rms_german("vertical", "low", 2.0, 1.0)
    with pytest.raises(ValueError, match="wavelength_min_m=0"):
        rms_german("vertical", "low", 0, 80.0)


# --- samples ------------------------------------------------------------------------------
def test_sample_grid_and_speed():
    t0 = time.perf_counter()
    p = sample_german(2000.0, 0.1, "low", np.random.default_rng(0))
    elapsed = time.perf_counter() - t0
    assert elapsed < 2.0, elapsed
    assert len(p) == 20001
    assert p.x_m[0] == 0.0 and p.x_m[-1] == pytest.approx(2000.0)
    np.testing.assert_allclose(np.diff(p.x_m), 0.1, rtol=1e-9)
    q = sample_german(10.0, 0.3, "low", np.random.default_rng(0), x0_m=5.0)
    assert q.x_m[0] == 5.0 and q.x_m[-1] <= 15.0 + 1e-12 and len(q) == 34


def test_sample_matches_direct_series_and_phase_order():
    n, lmin, lmax = 40, 1.0, 80.0
    p = sample_german(30.0, 0.2, "high", np.random.default_rng(11), n_terms=n, x0_m=7.5)
    phases = np.random.default_rng(11).uniform(0.0, 2 * np.pi, size=(4, n))
    w_lo, w_hi = 2 * np.pi / lmax, 2 * np.pi / lmin
    dW = (w_hi - w_lo) / n
    W = w_lo + (np.arange(n) + 0.5) * dW

    def series(S, ph):
        return (np.sqrt(2 * S * dW)[None, :] * np.cos(np.outer(p.x_m, W) + ph[None, :])).sum(axis=1)

    z_v = series(GERMAN_HIGH.vertical(W), phases[0])
    th = series(GERMAN_HIGH.cross_level(W), phases[1])
    y_a = series(GERMAN_HIGH.alignment(W), phases[2])
    g = series(GERMAN_HIGH.gauge(W), phases[3])
    tol = dict(rtol=0, atol=1e-12)
    np.testing.assert_allclose(p.vertical_m, z_v, **tol)
    np.testing.assert_allclose(p.cross_level_rad, th, **tol)
    np.testing.assert_allclose(p.alignment_m, y_a, **tol)
    np.testing.assert_allclose(p.gauge_m, g, **tol)
    np.testing.assert_allclose(p.left_vertical_m, z_v - 0.75 * th, **tol)
    np.testing.assert_allclose(p.right_vertical_m, z_v + 0.75 * th, **tol)
    np.testing.assert_allclose(p.left_lateral_m, y_a - g / 2, **tol)
    np.testing.assert_allclose(p.right_lateral_m, y_a + g / 2, **tol)


def test_same_seed_same_sample_different_seed_differs():
    a = sample_german(300.0, 0.25, "low", np.random.default_rng(42))
    b = sample_german(300.0, 0.25, "low", np.random.default_rng(42))
    c = sample_german(300.0, 0.25, "low", np.random.default_rng(43))
    for f in ("left_vertical_m", "right_vertical_m", "left_lateral_m", "right_lateral_m"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
        assert not np.allclose(getattr(a, f), getattr(c, f))


def test_high_larger_than_low():
    lo = sample_german(1000.0, 0.25, "low", np.random.default_rng(5))
    hi = sample_german(1000.0, 0.25, "high", np.random.default_rng(5))
    assert np.std(hi.vertical_m) > np.std(lo.vertical_m)
    assert np.std(hi.alignment_m) > np.std(lo.alignment_m)
    assert np.std(hi.gauge_m) > np.std(lo.gauge_m)


def test_default_terms_period_covers_twice_run_length(monkeypatch):
    # default n_terms: period 2 pi / dW >= 2 L, at least 500 terms
    seen = {}
    orig = irr._series_uniform

    def spy(x0, dx, n_pts, W, amp, phase):
        seen["W"] = W
        return orig(x0, dx, n_pts, W, amp, phase)

    monkeypatch.setattr(irr, "_series_uniform", spy)
    sample_german(3000.0, 0.25, "low", np.random.default_rng(0))
    W = seen["W"]
    assert W.size >= 500
    assert 2 * np.pi / (W[1] - W[0]) >= 2 * 3000.0 * (1 - 1e-9)
    sample_german(50.0, 0.25, "low", np.random.default_rng(0))
    assert seen["W"].size == 500


def test_sample_rms_close_to_analytic_over_seeds():
    # tolerance: 5 % on the seed-averaged r.m.s. (5 seeds x 2000 m)
    comps = {"vertical": "vertical_m", "alignment": "alignment_m", "cross_level": "cross_level_rad", "gauge": "gauge_m"}
    acc = {c: [] for c in comps}
    for seed in range(5):
        p = sample_german(2000.0, 0.25, "low", np.random.default_rng(seed))
        for c, attr in comps.items():
            acc[c].append(np.sqrt(np.mean(getattr(p, attr) ** 2)))
    for c in comps:
        assert np.mean(acc[c]) == pytest.approx(rms_german(c, "low"), rel=0.05), c


def test_welch_psd_matches_spectrum():
    # Welch gives m^2/(cycle/m) versus f (cycle/m); S(W) = P(f) / (2 pi) at W = 2 pi f.
    # Tolerance: band-averaged ratio within 0.7-1.3 in 4 log bands of 2-50 m; band power within 15 %.
    dx = 0.25
    p = sample_german(8000.0, dx, "low", np.random.default_rng(2024))
    for attr, S in (("vertical_m", GERMAN_LOW.vertical), ("cross_level_rad", GERMAN_LOW.cross_level)):
        f, P = welch(getattr(p, attr), fs=1.0 / dx, nperseg=2048)
        W = 2 * np.pi * f[1:]
        S_est = P[1:] / (2 * np.pi)
        S_ref = S(W)
        lam = 2 * np.pi / W
        edges = np.geomspace(2.0, 50.0, 5)
        for a, b in zip(edges[:-1], edges[1:]):
            m = (lam >= a) & (lam < b)
            assert m.sum() >= 5
            ratio = S_est[m].mean() / S_ref[m].mean()
            assert 0.7 < ratio < 1.3, (attr, a, b, ratio)
        m = (lam >= 2.0) & (lam <= 50.0)
        dW = W[1] - W[0]
        assert np.sum(S_est[m]) * dW == pytest.approx(np.sum(S_ref[m]) * dW, rel=0.15)


def test_accepts_spectrum_object_and_b():
    spec = GermanSpectrum(A_v=4.032e-7, A_a=2.119e-7, A_g=5.32e-8, b=0.7175)
    p = sample_german(100.0, 0.5, spec, np.random.default_rng(1))
    assert p.b_m == 0.7175


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(length_m=-1.0), "length_m=-1.0"),
        (dict(length_m=np.inf), "length_m=inf"),
        (dict(dx_m=0.0), "dx_m=0.0"),
        (dict(dx_m=200.0), "dx_m=200.0"),
        (dict(wavelength_min_m=0.3), "wavelength_min_m=0.3"),
        (dict(wavelength_min_m=-1.0), "wavelength_min_m=-1.0"),
        (dict(wavelength_max_m=0.5), "wavelength_max_m=0.5"),
        (dict(n_terms=0), "n_terms=0"),
        (dict(n_terms=2.5), "n_terms=2.5"),
        (dict(x0_m=np.nan), "x0_m=nan"),
        (dict(level_or_spectrum="bumpy"), "level='bumpy'"),
        (dict(level_or_spectrum=3), "level_or_spectrum=3"),
        (dict(rng=42), "rng=42"),
    ],
)
def test_sample_bad_input(kwargs, match):
    args = dict(length_m=100.0, dx_m=0.25, level_or_spectrum="low", rng=np.random.default_rng(0))
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        sample_german(**args)


# --- profile ------------------------------------------------------------------------------
def _profile():
    x = np.array([0.0, 1.0, 2.0, 4.0])
    return IrregularityProfile(
        x, [1e-3, 2e-3, 3e-3, 4e-3], [3e-3, 2e-3, 1e-3, 0.0], [0.0, 1e-3, 0.0, -1e-3], [1e-3, 1e-3, 2e-3, 1e-3]
    )


def test_profile_derived_quantities():
    p = _profile()
    np.testing.assert_allclose(p.vertical_m, [2e-3, 2e-3, 2e-3, 2e-3])
    np.testing.assert_allclose(p.cross_level_rad, np.array([2e-3, 0.0, -2e-3, -4e-3]) / 1.5)
    np.testing.assert_allclose(p.alignment_m, [0.5e-3, 1e-3, 1e-3, 0.0])
    np.testing.assert_allclose(p.gauge_m, [1e-3, 0.0, 2e-3, 2e-3])
    assert p.length_m == 4.0


def test_profile_resample_and_interpolate():
    p = _profile()
    r = p.resample([0.5, 3.0, 4.0])
    np.testing.assert_allclose(r.left_vertical_m, [1.5e-3, 3.5e-3, 4e-3])
    np.testing.assert_allclose(r.right_lateral_m, [1e-3, 1.5e-3, 1e-3])
    lv, rv, ll, rl = p.interpolate(np.array([[1.5, 2.0]]))
    assert lv.shape == (1, 2)
    np.testing.assert_allclose(rv, [[1.5e-3, 1e-3]])
    with pytest.raises(ValueError, match=r"profile range \[0.0, 4.0\]"):
        p.resample([-0.1, 1.0])
    with pytest.raises(ValueError, match=r"profile range"):
        p.interpolate(4.5)
    with pytest.raises(ValueError, match="x_new"):
        p.resample([[1.0]])
    with pytest.raises(ValueError, match="x_m must be strictly increasing"):
        p.resample([2.0, 1.0])


def test_profile_zeros():
    z = IrregularityProfile.zeros(np.linspace(0, 10, 11))
    assert len(z) == 11
    assert np.all(z.vertical_m == 0) and np.all(z.gauge_m == 0)


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(x_m=[0.0, 1.0, 1.0, 2.0]), "x_m must be strictly increasing"),
        (dict(x_m=[0.0, 1.0, np.nan, 2.0]), r"x_m\[2\]=nan"),
        (dict(left_vertical_m=[0.0, 1.0, 2.0]), "left_vertical_m has length 3"),
        (dict(right_vertical_m=[0.0, np.inf, 0.0, 0.0]), r"right_vertical_m\[1\]=inf"),
        (dict(left_lateral_m=[[0.0, 0.0, 0.0, 0.0]]), "left_lateral_m has shape"),
        (dict(right_lateral_m=["a", "b", "c", "d"]), "right_lateral_m could not be converted"),
        (dict(b_m=-0.75), "b_m=-0.75"),
    ],
)
def test_profile_validation(change, match):
    args = dict(
        x_m=[0.0, 1.0, 2.0, 3.0],
        left_vertical_m=[0.0] * 4,
        right_vertical_m=[0.0] * 4,
        left_lateral_m=[0.0] * 4,
        right_lateral_m=[0.0] * 4,
    )
    args.update(change)
    with pytest.raises(ValueError, match=match):
        IrregularityProfile(**args)


def test_profile_needs_two_points():
    with pytest.raises(ValueError, match="at least 2"):
        IrregularityProfile.zeros([0.0])


# --- CSV ----------------------------------------------------------------------------------
def test_csv_round_trip(tmp_path):
    p = sample_german(50.0, 0.25, "high", np.random.default_rng(8), x0_m=100.0)
    path = tmp_path / "irr.csv"
    write_irregularity_csv(path, p)
    q = read_irregularity_csv(path)
    for f in ("x_m", "left_vertical_m", "right_vertical_m", "left_lateral_m", "right_lateral_m"):
        np.testing.assert_array_equal(getattr(p, f), getattr(q, f))
    assert not [x for x in tmp_path.iterdir() if x.name != "irr.csv"]  # no temp files left
    write_irregularity_csv(str(path), IrregularityProfile.zeros([0.0, 1.0]))  # overwrite
    assert len(read_irregularity_csv(path)) == 2


def test_csv_mm_columns_any_order_comments(tmp_path):
    path = tmp_path / "car.csv"
    path.write_text(
        "# recorded by TRC\n"
        "right_lateral_mm, distance_m ,left_vertical_mm,right_vertical_m,left_lateral_m\n"
        "1.0,0.0,2.0,0.003,0.0\n"
        "\n"
        "-1.5,0.25,-4.0,0.001,0.002\n"
    )
    p = read_irregularity_csv(path)
    np.testing.assert_allclose(p.x_m, [0.0, 0.25])
    np.testing.assert_allclose(p.left_vertical_m, [2e-3, -4e-3])
    np.testing.assert_allclose(p.right_vertical_m, [3e-3, 1e-3])
    np.testing.assert_allclose(p.left_lateral_m, [0.0, 2e-3])
    np.testing.assert_allclose(p.right_lateral_m, [1e-3, -1.5e-3])


@pytest.mark.parametrize(
    "text, match",
    [
        ("", "file is empty"),
        ("\n\n", "file is empty"),
        (HEADER, "0 data row"),
        (HEADER + "0,0,0,0,0\n", "1 data row"),
        ("distance_m,left_vertical_m,right_vertical_m,left_lateral_m\n0,0,0,0\n1,0,0,0\n",
         r"line 1: missing column\(s\) \['right_lateral_m'\]"),
        (HEADER.strip() + ",speed_kmh\n0,0,0,0,0,1\n1,0,0,0,0,1\n", r"line 1: unexpected column\(s\) \['speed_kmh'\]"),
        (HEADER.strip() + ",left_vertical_mm\n0,0,0,0,0,1\n1,0,0,0,0,1\n",
         "line 1: column 'left_vertical_m' given more than once"),
        (HEADER + "0,0,0,0,0\n1,0,abc,0,0\n", r"line 3: column 'right_vertical_m': 'abc' is not a number"),
        (HEADER + "0,0,0,0,0\n1,0,,0,0\n", r"line 3: column 'right_vertical_m': '' is not a number"),
        (HEADER + "0,0,0,0,0\n1,nan,0,0,0\n", "line 3: column 'left_vertical_m': 'nan' is out of range"),
        (HEADER + "0,0,0,0,0\n1,0,0,inf,0\n", "line 3: column 'left_lateral_m'"),
        (HEADER + "0,0,0,0,0\n1,0,0,0,0\n1,0,0,0,0\n", "line 4: distance 1.0 m is not greater"),
        (HEADER + "0,0,0,0,0\n2,0,0,0,0\n1,0,0,0,0\n", "line 4: distance .*strictly increasing"),
        (HEADER + "0,0,0,0,0\n1,0,0,0\n", "line 3: 4 cell"),
    ],
)
def test_csv_errors(tmp_path, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=match) as ei:
        read_irregularity_csv(path)
    assert str(path) in str(ei.value)


def test_csv_missing_file_and_bad_write(tmp_path):
    missing = tmp_path / "nope.csv"
    with pytest.raises(ValueError, match="does not exist") as ei:
        read_irregularity_csv(missing)
    assert str(missing) in str(ei.value)
    with pytest.raises(ValueError, match="directory"):
        write_irregularity_csv(tmp_path / "no_dir" / "x.csv", IrregularityProfile.zeros([0.0, 1.0]))
    with pytest.raises(ValueError, match="profile="):
        write_irregularity_csv(tmp_path / "x.csv", {"x_m": [0, 1]})
    assert not (tmp_path / "x.csv").exists()
