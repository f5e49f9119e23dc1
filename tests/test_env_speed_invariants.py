"""The environment's fast paths give what the plain computations give.

* :class:`solver.fast.LineEvaluator` (kept histories of the fixed irregularity, the common
  rail profile on 5 channels) against ``FastEvaluator.evaluate_rows`` on the full profiles, and
  against a fresh instance (no kept state) exactly, over episodes with works, speed changes and
  resets;
* the step's kernels (survey, features, overrides, delay table, shimming, grouting, cells)
  against the numpy formulas they replace, exactly;
* the settlement process's kept power law and its gamma draws against recomputing them.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from solver.fast import LineEvaluator, common_channel_basis, evaluator_for
from solver.irregularity import sample_german
from solver.params import ModelParams
from tunnelgym.costs import DelayTable, cells_touched, delay_cost_cny
from tunnelgym.env import (
    FEATURES,
    WORKS_GROUT,
    WORKS_NAMES,
    WORKS_NONE,
    WORKS_SHIM,
    TunnelMaintenanceEnv,
)
from tunnelgym.scenario import load_scenario
from tunnelgym.settlement_process import SettlementProcess
from tunnelgym.works import grout_lift, grout_section, shim_profile, shim_section

#: float32 rounding: each of the two evaluators is within 5e-6 of the same arithmetic in
#: float64 (measured), so they agree to ~1e-5
RTOL = 3e-5
KEYS = ("car_body_acc_front", "wheel_unloading", "derailment_coefficient")
NO_STOP = {"safety": {"terminate_on_incident": False}}


def _lines(n_rows=6, n_x=371, seed=0):
    rng = np.random.default_rng(seed)
    x = 0.5 * np.arange(n_x)
    fixed = np.zeros((n_rows, 4, n_x))
    common = np.zeros((n_rows, n_x))
    for r in range(n_rows):
        irr = sample_german(x[-1], 0.5, "low", rng)
        fixed[r] = [irr.left_vertical_m, irr.right_vertical_m, irr.left_lateral_m,
                    irr.right_lateral_m]
        c, s, d = rng.uniform(60, 200), rng.uniform(20, 80), rng.uniform(0.005, 0.06)
        trough = np.where(abs(x - c) < s / 2, d / 2 * (1 + np.cos(2 * np.pi * (x - c) / s)), 0.0)
        common[r] = trough + 0.01 + 1e-4 * x
    return fixed, common


def _total(fixed, common):
    u = fixed.copy()
    u[:, 0] += common
    u[:, 1] += common
    return u


def _assert_close(a, b, what=""):
    for k in KEYS:
        x, y = getattr(a, k), getattr(b, k)
        np.testing.assert_allclose(x, y, rtol=RTOL, atol=1e-9, err_msg=f"{what} {k}")


@pytest.fixture(scope="module")
def fe():
    return evaluator_for(ModelParams())


@pytest.mark.parametrize("levels", [(80.0, 60.0, 45.0, 25.0), (100.0, 70.0)])
def test_line_evaluator_equals_evaluate_rows(fe, levels):
    """Every mix of levels (also all restricted: another FFT length; 100 km/h keeps fewer bins
    than 70 km/h: two groups), centre on and off, against evaluate_rows on the full profiles."""
    fixed, common = _lines()
    levels = np.asarray(levels)
    rng = np.random.default_rng(1)
    for centre in (True, False):
        le = LineEvaluator(fe, levels, 0.5, fixed.shape[2], 80.0, 180.0, n_rows=fixed.shape[0],
                           centre=centre)
        le.set_fixed(fixed)
        for trial in range(8):
            lev = rng.integers(0, levels.size, fixed.shape[0])
            if trial == 0:
                lev[:] = levels.size - 1
            got = le.evaluate(lev, common)
            ref = fe.evaluate_rows(levels[lev], 0.5, _total(fixed, common), judge_from_m=80.0,
                                   judge_to_m=180.0)
            _assert_close(got, ref, f"levels {lev}")
            np.testing.assert_array_equal(got.contact_loss, ref.contact_loss)
            if centre:
                np.testing.assert_allclose(got.car_body_acc_centre, ref.car_body_acc_centre,
                                           rtol=RTOL)
            else:
                assert np.all(np.isnan(got.car_body_acc_centre))
            line = np.concatenate([common[r] for r in range(common.shape[0])])
            again = le.evaluate_line(lev, line, 0, common.shape[1])
            for k in KEYS:
                np.testing.assert_array_equal(getattr(again, k), getattr(got, k))


def test_kept_histories_follow_set_fixed(fe):
    """After set_fixed the kept histories are those of the new profiles: the same result as a
    fresh evaluator, to the last bit."""
    a, common = _lines(seed=2)
    b, _ = _lines(seed=3)
    lev = np.array([0, 1, 2, 3, 0, 1])
    levels = (80.0, 60.0, 45.0, 25.0)
    le = LineEvaluator(fe, levels, 0.5, a.shape[2], 80.0, 180.0, n_rows=6)
    le.set_fixed(a)
    first = le.evaluate(lev, common)
    le.set_fixed(b)
    second = le.evaluate(lev, common)
    fresh = LineEvaluator(fe, levels, 0.5, a.shape[2], 80.0, 180.0, n_rows=6)
    fresh.set_fixed(b)
    ref = fresh.evaluate(lev, common)
    for k in KEYS:
        np.testing.assert_array_equal(getattr(second, k), getattr(ref, k))
    assert not np.array_equal(first.wheel_unloading, second.wheel_unloading)


def test_common_input_basis_is_the_symmetric_car(fe):
    """A common vertical input: dP right = dP left, dQ = -s tan(lambda) dP, so acc front, acc
    centre and the dP of the 4 wheelsets span the 18 outputs."""
    H = fe._response(80.0, 500, 0.5)
    basis, _src, ratio = common_channel_basis(H[0] + H[1])
    assert basis == [0, 1, 2, 4, 6, 8]
    tanl = np.tan(fe.params.contact.conicity)
    side = np.tile([-1.0, 1.0], 4)
    np.testing.assert_allclose(ratio[10:], -side * tanl, rtol=1e-5)
    assert np.all(ratio[2:10] == 1.0)


def test_line_evaluator_bad_input(fe):
    le = LineEvaluator(fe, (80.0, 60.0), 0.5, 50, n_rows=2)
    with pytest.raises(ValueError, match=r"level\[1\]=2 is out of range"):
        le.evaluate(np.array([0, 2]), np.zeros((2, 50)))
    with pytest.raises(ValueError, match="common_m has shape"):
        le.evaluate(np.array([0, 1]), np.zeros((3, 50)))
    with pytest.raises(ValueError, match="non-finite"):
        le.evaluate(np.array([0, 1]), np.full((2, 50), np.nan))
    with pytest.raises(ValueError, match="do not fit"):
        le.evaluate_line(np.array([0, 1]), np.zeros(60), 0, 20)


def _actions(env, rng, n_steps):
    """Random speeds, and works on random sections (masked ones too: overrides)."""
    out = []
    for t in range(n_steps):
        a = np.zeros(2 * env.n_sections, np.int64)
        a[0::2] = rng.integers(0, env.n_levels, env.n_sections)
        if t % 7 == 3:
            a[0::2] = env.n_levels - 1          # all restricted: another FFT length
        a[1::2] = np.where(rng.random(env.n_sections) < 0.3,
                           rng.integers(1, 3, env.n_sections), WORKS_NONE)
        out.append(a)
    return out


@pytest.mark.parametrize("n,scenario", [
    (4, {"events": {"rate_per_km_year": 10.0}, **NO_STOP}),
    (12, NO_STOP),
    (4, {"speeds": {"levels_kmh": [100.0, 70.0]}, **NO_STOP}),
])
def test_env_line_evaluator_equals_plain_over_episodes(n, scenario):
    """Two episodes with works, speed changes and a reset: the indices the env reports equal
    evaluate_rows on the wheels' profiles (float32 rounding) and a fresh LineEvaluator without
    kept state (exactly)."""
    env = TunnelMaintenanceEnv(n_sections=n, scenario=scenario)
    rng = np.random.default_rng(n)
    seen_levels = set()
    for seed in (3, 4):
        _, info = env.reset(seed=seed)
        for a in _actions(env, rng, 40):
            _, _, term, trunc, info = env.step(a)
            ref = env._judge_sections_reference()
            for k in ("car_body_acc", "wheel_unloading", "derailment_coefficient"):
                np.testing.assert_allclose(info["indices"][k], ref[k], rtol=RTOL, atol=1e-9,
                                           err_msg=f"month {env.month} {k}")
            np.testing.assert_array_equal(info["indices"]["contact_loss"], ref["contact_loss"])
            le = env.line_evaluator
            fresh = LineEvaluator(le.fe, le.levels_kmh, le.dx_m, le.n_x, *le.judge,
                                  n_rows=n, centre=False)
            fresh.set_fixed(env._windows(env._irregularity))
            res = fresh.evaluate(env.speed_level, env._windows(env.rail_m))
            np.testing.assert_array_equal(info["indices"]["car_body_acc"], res.car_body_acc_front)
            np.testing.assert_array_equal(info["indices"]["wheel_unloading"], res.wheel_unloading)
            np.testing.assert_array_equal(info["indices"]["derailment_coefficient"],
                                          res.derailment_coefficient)
            seen_levels.update(env.speed_level.tolist())
            if term or trunc:
                break
    assert len(seen_levels) == env.n_levels


# ---------------------------------------------------------------------- the step's kernels
def _measure_numpy(env, z_noise):
    """The survey of the environment before its kernel (numpy)."""
    z = env.rail_m[env._survey_index] + z_noise
    offs = np.abs(z[1:-1] - 0.5 * (z[:-2] + z[2:]))
    offs = np.concatenate(([0.0], offs, [0.0]))
    zs = z[env._survey_section]
    return zs.max(axis=1) - zs.min(axis=1), offs[env._survey_section].max(axis=1)


def _features_numpy(env):
    """The observation of the environment before its kernel (numpy)."""
    feats = env._features()
    table = np.stack([feats[name] for (name, *_rest) in FEATURES], axis=1)
    np.clip(table, env._feature_low, env._feature_high, out=table)
    return np.append(table.ravel(), min(1.0, max(0.0, 1.0 - env.month / env.horizon_months))
                     ).astype(np.float32)


def _overrides_python(env, works):
    """The overrides of the environment before its kernel (Python)."""
    L = env.n_levels
    mask = env._mask.reshape(env.n_sections, L + 3)[:, L:]
    out = []
    for i in np.flatnonzero(works != WORKS_NONE):
        if not mask[i, works[i]]:
            out.append({"section": int(i), "requested": WORKS_NAMES[works[i]],
                        "applied": "none", "reason": "masked"})
            works[i] = WORKS_NONE
    req = np.flatnonzero(works != WORKS_NONE)
    cap = env.scenario.works.capacity_per_month
    if req.size > cap:
        order = sorted(req.tolist(), key=lambda i: (-env.measured_chord_m[i], i))
        for i in order[cap:]:
            out.append({"section": int(i), "requested": WORKS_NAMES[works[i]],
                        "applied": "none", "reason": "capacity"})
            works[i] = WORKS_NONE
    return works, out


def test_step_kernels_equal_the_numpy_formulas():
    env = TunnelMaintenanceEnv(n_sections=12, scenario=NO_STOP)
    env.reset(seed=11)
    rng = np.random.default_rng(5)
    sc = env.scenario
    delay = DelayTable(env.levels_kmh, env.n_sections, sc.line.section_length_m, sc.costs)
    for a in _actions(env, rng, 60):
        # overrides (before the step: the mask and chords it sees)
        works = a[1::2].copy()
        works[rng.integers(0, env.n_sections, 3)] = WORKS_GROUT   # some masked by the interval
        w1, o1 = env._apply_overrides(works.copy())
        w2, o2 = _overrides_python(env, works.copy())
        np.testing.assert_array_equal(w1, w2)
        assert o1 == o2
        env.step(a)
        # survey: the same noise draws
        state = copy.deepcopy(env.np_random.bit_generator.state)
        depth_prev, growth_prev = env.measured_depth_m.copy(), env._growth.copy()
        env._measure()
        env.np_random.bit_generator.state = state
        noise = (sc.monitoring.levelling_noise_m
                 * env.np_random.standard_normal(env._survey_index.size))
        d, c = _measure_numpy(env, noise)
        np.testing.assert_array_equal(env.measured_depth_m, d)
        np.testing.assert_array_equal(env.measured_chord_m, c)
        s = sc.monitoring.growth_smoothing
        np.testing.assert_array_equal(env._growth, (1.0 - s) * growth_prev + s * (d - depth_prev))
        np.testing.assert_array_equal(env._observation(), _features_numpy(env))
        np.testing.assert_array_equal(env.shim_reserve_m(), sc.works.shim_reserve_m
                                      - env.shim_m[env._own_index].max(axis=1))
        speeds = env.levels_kmh[env.speed_level]
        assert delay(env.speed_level) == delay_cost_cny(speeds, env.levels_kmh[0],
                                                        sc.line.section_length_m, sc.costs)
    assert env.works_count[:, WORKS_SHIM].sum() > 3 and env.works_count[:, WORKS_GROUT].sum() > 3


def test_works_kernels_equal_the_numpy_formulas():
    """shim_section / shim_profile, readjust_section / readjust_profile and grout_section are
    the numpy statements of tests/reference/works.py and grout_lift, to the bit (sections at the
    line's ends included: run-outs cut by the grid)."""
    from tunnelgym.works import readjust_profile, readjust_section

    from reference.works import cells_changed_reference, readjust_profile_reference, shim_profile_reference

    rng = np.random.default_rng(8)
    n = 900
    for _ in range(200):
        rail = np.cumsum(rng.normal(0, 1e-3, n))
        reg = rng.normal(0, 1e-3, n)
        old = np.clip(rng.normal(0.0, 0.004, n), 0.0, None)
        i0 = int(rng.integers(0, 500))
        i1 = min(n, i0 + int(rng.integers(1, 400)))
        H, runout, cp, thr = 0.01, int(rng.integers(0, 30)), int(rng.integers(1, 30)), 5e-4
        new, cells = shim_section(rail, reg, old, i0, i1, H, runout, cp, thr)
        ref = shim_profile_reference(rail - reg, old, i0, i1, H, runout)
        np.testing.assert_array_equal(new, ref)
        np.testing.assert_array_equal(shim_profile(rail - reg, old, i0, i1, H, runout), ref)
        assert cells == cells_touched((ref - old)[i0:i1], cp, thr)
        c0 = max(0, i0 - int(rng.integers(0, 2 * cp)))
        new, cells = readjust_section(rail, reg, old, i0, i1, c0, cp, thr)
        ref = readjust_profile_reference(rail - reg, old, i0, i1)
        np.testing.assert_array_equal(new, ref)
        np.testing.assert_array_equal(readjust_profile(rail - reg, old, i0, i1), ref)
        assert cells == cells_changed_reference(old, ref, i1, c0, cp, thr)
        taper, u = int(rng.integers(0, 20)), float(rng.uniform(0.001, 0.03))
        lo, lift, top = grout_section(rail, reg, i0, i1, u, taper)
        lo_ref, lift_ref = grout_lift(rail - reg, i0, i1, u, taper)
        assert lo == lo_ref
        np.testing.assert_array_equal(lift, lift_ref)
        assert top == float(lift_ref.max())


# ---------------------------------------------------------------------- settlement
@pytest.mark.parametrize("length_m", [300.0, 1200.0])
def test_settlement_step_keeps_nothing_that_changes_the_draws(length_m):
    """The kept power law, constants and standard_gamma x scale (for gamma(shape, scale); one
    by one for a few troughs, 300 m) give the depths of recomputing everything each month,
    events (new troughs) included."""
    sc = load_scenario(None, overrides={"events": {"rate_per_km_year": 10.0}})
    x = np.arange(-60.0, length_m + 65.0, 0.5)
    a = SettlementProcess(sc, x, length_m, np.random.default_rng(1))
    b = copy.deepcopy(a)
    tr = sc.troughs
    from tunnelgym.settlement_process import MONTH_YEARS, power_law

    for _month in range(120):
        a.step()
        # b: the step as it was, all recomputed (gamma(shape, scale), no kept state)
        t = b.troughs
        b.regional_m += b.regional_rate_m_per_year * MONTH_YEARS
        g0 = power_law(t.age_years, tr.exponent_b, tr.age_t0_years)
        g1 = power_law(t.age_years + MONTH_YEARS, tr.exponent_b, tr.age_t0_years)
        d_eta = np.maximum(b._eta10 * (g1 - g0) / b._g10, 1e-300)
        t.depth_m += t.multiplier * b.rng.gamma(d_eta, t.mu10_m * tr.cv_10y ** 2)
        t.age_years += MONTH_YEARS
        for _ in range(int(b.rng.poisson(sc.events.rate_per_km_year * b.line_length_m / 1000.0
                                         * MONTH_YEARS))):
            b._event()
        b.months += 1
        b._update_local()
        np.testing.assert_array_equal(a.troughs.depth_m, b.troughs.depth_m)
        np.testing.assert_array_equal(a.settlement_m(), b.settlement_m())
    assert len(a.events) > 0.6 * 10.0 * length_m / 1000.0 * 10.0


def test_info_profiles_false_leaves_out_only_the_profiles():
    """info_profiles=False: no settlement / rail_profile in info, everything else the same."""
    envs = [TunnelMaintenanceEnv(n_sections=4, scenario=NO_STOP, info_profiles=v)
            for v in (True, False)]
    rng = np.random.default_rng(2)
    infos = [e.reset(seed=9)[1] for e in envs]
    for a in _actions(envs[0], rng, 12):
        out = [e.step(a) for e in envs]
        np.testing.assert_array_equal(out[0][0], out[1][0])
        assert out[0][1] == out[1][1]
        infos = [o[4] for o in out]
        assert set(infos[0]) - set(infos[1]) == {"settlement", "rail_profile"}
        assert set(infos[1]) <= set(infos[0])
        for k in infos[1]:
            if isinstance(infos[1][k], dict):
                for kk in infos[1][k]:
                    np.testing.assert_array_equal(infos[0][k][kk], infos[1][k][kk])
            elif isinstance(infos[1][k], np.ndarray):
                np.testing.assert_array_equal(infos[0][k], infos[1][k])
            else:
                assert infos[0][k] == infos[1][k]
    with pytest.raises(ValueError, match="info_profiles"):
        TunnelMaintenanceEnv(n_sections=4, info_profiles="no")


def test_lean_info_is_the_five_entries_of_the_full_info():
    """lean_info=True: the same episode to the bit; info = month, indices, incidents,
    speed_kmh, works, equal to the full info's (incidents included: a stopping scenario)."""
    envs = [TunnelMaintenanceEnv(n_sections=4) for _ in range(2)]
    envs[1].lean_info = True
    rng = np.random.default_rng(5)
    for seed in (3, 4):
        obs = [e.reset(seed=seed)[0] for e in envs]
        np.testing.assert_array_equal(obs[0], obs[1])
        for a in _actions(envs[0], rng, 120):
            out = [e.step(a) for e in envs]
            np.testing.assert_array_equal(out[0][0], out[1][0])
            assert out[0][1:4] == out[1][1:4]
            full, lean = out[0][4], out[1][4]
            assert set(lean) == {"month", "indices", "incidents", "speed_kmh", "works"}
            assert lean["month"] == full["month"] and lean["incidents"] == full["incidents"]
            for k in ("speed_kmh", "works"):
                np.testing.assert_array_equal(lean[k], full[k])
            assert set(lean["indices"]) == set(full["indices"])
            for k in full["indices"]:
                np.testing.assert_array_equal(lean["indices"][k], full["indices"][k])
            np.testing.assert_array_equal(envs[0].action_masks(), envs[1].action_masks())
            if out[0][2] or out[0][3]:
                break


def test_finish_step_counts_the_unsafe_sections():
    """_finish_step's third result is the number of unsafe flags it set (incidents); the Q/P
    limit at about its median here, so that some sections are unsafe and some not."""
    env = TunnelMaintenanceEnv(n_sections=12, scenario={
        "safety": {"terminate_on_incident": False, "derailment_coefficient_limit": 0.105}})
    env.reset(seed=1)
    seen = 0
    for a in _actions(env, np.random.default_rng(0), 60):
        info = env.step(a)[4]
        seen += len(info["incidents"])
        idx = info["indices"]
        lim = env._limits
        unsafe = ((idx["wheel_unloading"] > lim[1]) | (idx["derailment_coefficient"] > lim[2])
                  | idx["contact_loss"])
        assert info["incidents"] == np.flatnonzero(unsafe).tolist()
    assert 0 < seen < 60 * 12
