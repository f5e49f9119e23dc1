"""Settlement growth: statistics over many seeds against the spec's calibration."""

from __future__ import annotations

import numpy as np
import pytest

from tunnelgym.scenario import load_scenario
from tunnelgym.settlement_process import SettlementProcess, power_law, regular_mean_depth_10y_m, trough_shape

X = np.arange(-60.0, 1265.0, 0.5)
QUIET = {"hotspots": {"spacing_m": 1e6}, "events": {"rate_per_km_year": 0.0}}


def _run(sc, seeds, months=120, keep=(12, 120)):
    out = {m: [] for m in keep}
    for s in seeds:
        p = SettlementProcess(sc, X, 1200.0, np.random.default_rng(s))
        for m in range(1, months + 1):
            p.step()
            if m in out:
                out[m].append(p.troughs.depth_m[~p.troughs.hotspot].copy())
    return {m: np.concatenate(v) for m, v in out.items()}


def test_mean_ten_year_depth_and_cv():
    """Mean 10-year local depth = mean_depth_10y_m (no hotspots); CV of one trough's gamma process = cv_10y."""
    sc = load_scenario(None, overrides={**QUIET, "troughs": {"depth_log_sigma": 0.0}})
    d = _run(sc, range(150))[120]
    assert d.size > 700
    se = d.std() / np.sqrt(d.size)
    assert regular_mean_depth_10y_m(sc) == pytest.approx(sc.troughs.mean_depth_10y_m, rel=1e-3)
    assert abs(d.mean() - sc.troughs.mean_depth_10y_m) < 4 * se
    assert d.std() / d.mean() == pytest.approx(sc.troughs.cv_10y, rel=0.08)


def test_mean_kept_with_spread_between_troughs():
    sc = load_scenario(None, overrides=QUIET)
    d = _run(sc, range(150))[120]
    assert d.mean() == pytest.approx(sc.troughs.mean_depth_10y_m, rel=0.06)
    assert d.std() / d.mean() > 0.5  # the lognormal spread adds to the process's CV


def test_regular_mean_is_derived_from_the_mean_over_all_troughs():
    """mu_r = mean (n_r + n_h) / (n_r + n_h E[F]): 6 regular troughs and 4 hotspots per km at F in 3-5."""
    sc = load_scenario(None, overrides={"troughs": {"per_km": 6.0, "mean_depth_10y_m": 0.035},
                                        "hotspots": {"spacing_m": 250.0, "factor_min": 3.0, "factor_max": 5.0}})
    assert regular_mean_depth_10y_m(sc) == pytest.approx(0.035 * 10.0 / (6.0 + 4.0 * 4.0), rel=1e-12)
    p = SettlementProcess(sc, X, 1200.0, np.random.default_rng(0))
    assert p.regular_mean_10y_m == regular_mean_depth_10y_m(sc)


def test_mean_over_all_troughs_hotspots_included():
    """Pooled over lines, the 10-year depth of all the troughs a line starts with has mean
    mean_depth_10y_m; regular troughs mu_r, hotspots mu_r E[F]; a hotspot's 10-year mean is
    mu_r F, F in [factor_min, factor_max] (no lognormal spread on top)."""
    sc = load_scenario(None, overrides={"events": {"rate_per_km_year": 0.0}})
    mu_r, hs = regular_mean_depth_10y_m(sc), sc.hotspots
    every, hot = [], []
    for s in range(200):
        p = SettlementProcess(sc, X, 1200.0, np.random.default_rng(s))
        f = p.troughs.mu10_m[p.troughs.hotspot] / mu_r
        assert np.all((f >= hs.factor_min) & (f <= hs.factor_max))
        for _ in range(120):
            p.step()
        every.append(p.troughs.depth_m.copy())
        hot.append(p.troughs.hotspot.copy())
    d, h = np.concatenate(every), np.concatenate(hot)
    assert 0.2 < h.mean() < 0.6  # hotspots are a large share of the troughs
    assert d.mean() == pytest.approx(sc.troughs.mean_depth_10y_m, rel=0.05)
    assert d[~h].mean() == pytest.approx(mu_r, rel=0.06)
    assert d[h].mean() == pytest.approx(mu_r * 0.5 * (hs.factor_min + hs.factor_max), rel=0.05)


def test_half_in_year_one_at_b_03():
    """b = 0.3 (t0 = 0) reproduces 'half of the 10-year settlement in year 1'."""
    sc = load_scenario(None, overrides={**QUIET, "troughs": {"exponent_b": 0.3, "depth_log_sigma": 0.0}})
    d = _run(sc, range(100))
    ratio = d[12].mean() / d[120].mean()
    assert ratio == pytest.approx(0.5, abs=0.03)
    assert float(power_law(1.0, 0.3, 0.0) / power_law(10.0, 0.3, 0.0)) == pytest.approx(0.501, abs=1e-3)


def test_event_rate():
    """Poisson events at rate_per_km_year: 1.2 km x 10 yr x 0.5 = 6 per episode on average."""
    sc = load_scenario(None, overrides={"events": {"rate_per_km_year": 0.5}})
    counts = []
    for s in range(200):
        p = SettlementProcess(sc, X, 1200.0, np.random.default_rng(s))
        for _ in range(120):
            p.step()
        counts.append(len(p.events))
    counts = np.asarray(counts)
    assert counts.mean() == pytest.approx(6.0, abs=4 * np.sqrt(6.0 / counts.size))
    assert counts.var() / counts.mean() == pytest.approx(1.0, abs=0.3)  # Poisson


def test_hotspots_and_troughs_per_km():
    sc = load_scenario()
    n_hot, n_reg = [], []
    for s in range(300):
        p = SettlementProcess(sc, X, 1200.0, np.random.default_rng(s))
        n_hot.append(p.troughs.hotspot.sum())
        n_reg.append((~p.troughs.hotspot).sum())
    assert np.mean(n_hot) == pytest.approx(1200 / sc.hotspots.spacing_m, rel=0.1)
    assert np.mean(n_reg) == pytest.approx(1.2 * sc.troughs.per_km, rel=0.05)


def test_regional_drift_and_profile_sum():
    sc = load_scenario(None, overrides={**QUIET, "regional": {"spatial_variation": 0.0}})
    p = SettlementProcess(sc, X, 1200.0, np.random.default_rng(3))
    for _ in range(12):
        p.step()
    np.testing.assert_allclose(p.regional_m, 0.003, rtol=1e-12)
    t = p.troughs
    ref = sum(d * trough_shape(X, c, w, "cosine") for c, w, d in zip(t.centre_m, t.wavelength_m, t.depth_m))
    np.testing.assert_allclose(p.settlement_m() - p.regional_m, ref, atol=1e-15)


def test_same_seed_same_settlement():
    sc = load_scenario()
    a, b = (SettlementProcess(sc, X, 1200.0, np.random.default_rng(9)) for _ in range(2))
    for _ in range(30):
        a.step()
        np.random.seed(123)  # numpy's global generator must not matter
        b.step()
    np.testing.assert_array_equal(a.settlement_m(), b.settlement_m())


@pytest.mark.parametrize("shape", [
    [0.29] * 15,                                   # one run (the troughs present at the start)
    [0.29] * 11 + [0.5, 0.7],                      # two troughs appended by events
    [0.29] * 4 + [0.5] * 3 + [0.29] * 2 + [1e-300],
    [0.3, 0.4, 0.3, 0.4, 0.3, 0.4, 0.3, 0.4, 0.3],  # more runs than ARRAY_DRAW_RUNS: one array call
    [2.5],
    [1.0, 1.0],                                     # shape 1: numpy's exponential branch
    [0.3, np.nan, np.nan],                          # NaN: numpy draws NaN, no error
])
def test_standard_gamma_runs_are_numpys_draws(shape):
    """standard_gamma_runs = rng.standard_gamma(shape): the same numbers, and the generator
    left in the same state (the next draws agree)."""
    from tunnelgym.settlement_process import standard_gamma_runs

    a, b = np.random.default_rng(11), np.random.default_rng(11)
    s = np.array(shape)
    got = standard_gamma_runs(a, s)
    ref = b.standard_gamma(s)
    assert got.shape == ref.shape and got.dtype == ref.dtype
    np.testing.assert_array_equal(got, ref)
    np.testing.assert_array_equal(a.random(5), b.random(5))


def test_standard_gamma_runs_of_nothing_and_bad_shapes():
    from tunnelgym.settlement_process import standard_gamma_runs

    assert standard_gamma_runs(np.random.default_rng(0), np.zeros(0)).shape == (0,)
    for bad in ([0.3, -1.0], [-1.0, -1.0]):
        with pytest.raises(ValueError):
            np.random.default_rng(0).standard_gamma(np.array(bad))
        with pytest.raises(ValueError):
            standard_gamma_runs(np.random.default_rng(0), np.array(bad))
