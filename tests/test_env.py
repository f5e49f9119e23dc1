"""The maintenance environments: API conformance, determinism, actions, masks, rewards, physics."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest

import tunnelgym
from tunnelgym.costs import restriction_delay_s
from tunnelgym.env import FEATURES, WORKS_GROUT, WORKS_SHIM, TunnelMaintenanceEnv

SMALL = "tunnelgym/TunnelMaintenanceSmall-v1"


def _env(n=4, **kw):
    return TunnelMaintenanceEnv(n_sections=n, **kw)


def _idle(env):
    return np.zeros(env.action_space.shape, np.int64)


@pytest.mark.parametrize("env_id", list(tunnelgym.ENV_IDS))
def test_gymnasium_check_env(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.spec.max_episode_steps is None and env.unwrapped.horizon_months == 120  # the env ends itself
    assert env.unwrapped.n_sections == tunnelgym.ENV_IDS[env_id]


@pytest.mark.parametrize("env_id", list(tunnelgym.ENV_IDS))
def test_sb3_check_env(env_id):
    from stable_baselines3.common.env_checker import check_env

    check_env(gym.make(env_id).unwrapped, warn=True)


def test_dict_observation_passes_checks():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(SMALL, observation="dict")
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    flat, _ = gym.make(SMALL).reset(seed=0)
    feats = np.stack([obs[name] for name, *_ in FEATURES], axis=1).ravel()
    np.testing.assert_array_equal(np.append(feats, obs["time_left"]), flat)


def _rollout(env, seed, n_steps, action_seed=1):
    obs, info = env.reset(seed=seed)
    env.action_space.seed(action_seed)
    traj = [(obs, 0.0, info)]
    for _ in range(n_steps):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        traj.append((obs, r, info))
        if term or trunc:
            break
    return traj


def _same_info(a, b):
    for k in ("indices", "reward_parts", "costs_cny"):
        for key in a[k]:
            np.testing.assert_array_equal(a[k][key], b[k][key])
    for k in ("settlement", "rail_profile", "speed_kmh", "action_mask", "works"):
        np.testing.assert_array_equal(a[k], b[k])
    assert a["overridden"] == b["overridden"] and a["events"] == b["events"]


def test_same_seed_same_trajectory_and_no_global_rng():
    a = _rollout(_env(), seed=5, n_steps=15)
    np.random.seed(0)
    b = []
    env = _env()
    obs, info = env.reset(seed=5)
    env.action_space.seed(1)
    b.append((obs, 0.0, info))
    for _ in range(len(a) - 1):
        np.random.seed(np.random.randint(1 << 30))  # reseeding numpy's global generator changes nothing
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        b.append((obs, r, info))
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b):
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb
        _same_info(ia, ib)
    c = _rollout(_env(), seed=6, n_steps=3)
    assert not np.array_equal(a[-1][2]["settlement"], c[-1][2]["settlement"]) or len(a) < 4


@pytest.mark.parametrize("bad,match", [
    (np.zeros(7, int), r"shape \(7,\)"),
    (np.zeros((2, 4), int), r"shape \(2, 4\)"),
    (np.array([4, 0] * 4), r"action\[0\]=4 \(speed level of section 0\) is out of range"),
    (np.array([0, 0, 0, 3, 0, 0, 0, 0]), r"action\[3\]=3 \(works of section 1\)"),
    (np.array([0, -1] * 4), r"action\[1\]=-1"),
    (np.array([0.5, 0] * 4), "must hold integers"),
])
def test_bad_actions_raise(bad, match):
    env = _env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(bad)


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match="before reset"):
        _env().step(np.zeros(8, int))


@pytest.mark.parametrize("kw,match", [
    ({"n_sections": 0}, "n_sections=0 is out of range"),
    ({"horizon_months": 2.5}, "horizon_months=2.5 is invalid"),
    ({"evaluator": "slow"}, "evaluator='slow' is invalid"),
    ({"observation": "image"}, "observation='image' is invalid"),
    ({"render_mode": "text"}, "render_mode='text' is invalid"),
    ({"workers": 0}, "workers=0 is out of range"),
])
def test_bad_arguments_raise(kw, match):
    with pytest.raises(ValueError, match=match):
        gym.make(SMALL, **kw)


def test_reward_parts_sum_to_reward():
    env = _env()
    env.reset(seed=1)
    env.action_space.seed(0)
    for _ in range(20):
        _, r, term, trunc, info = env.step(env.action_space.sample())
        assert set(info["reward_parts"]) == {"works", "delay", "comfort", "safety"}
        assert r == pytest.approx(sum(info["reward_parts"].values()), rel=1e-12, abs=1e-15)
        unit = env.scenario.costs.reward_unit_cny
        for k, v in info["reward_parts"].items():
            assert v == pytest.approx(-info["costs_cny"][k] / unit)
        if term or trunc:
            break


def test_delay_of_one_restriction_is_the_spec_formula():
    env = _env()
    env.reset(seed=0)
    a = _idle(env)
    a[2 * 2] = 1  # section 2 at 60 km/h
    _, _, _, _, info = env.step(a)
    dt = restriction_delay_s(100.0, 60.0, 80.0, 140.0, 0.8, 0.8)
    assert info["delay_s_per_train"] == pytest.approx(dt, rel=1e-12)
    assert dt == pytest.approx(5.3, abs=0.1)
    c = env.scenario.costs
    expected = dt * c.trains_per_day * c.days_per_step * (
        c.passengers_per_train * c.value_of_time_cny_per_h + c.train_hour_cny) / 3600.0
    assert info["costs_cny"]["delay"] == pytest.approx(expected, rel=1e-12)
    assert info["speed_kmh"][2] == 60.0 and info["speed_kmh"][0] == 80.0


def test_mask_layout_and_capacity_override():
    env = _env(n=4)
    env.reset(seed=0)
    m = env.action_masks()
    assert m.dtype == bool and m.shape == (4 * (4 + 3),)
    assert m.all()  # fresh line: everything allowed
    a = _idle(env)
    a[1::2] = WORKS_SHIM  # four works, capacity two
    _, _, _, _, info = env.step(a)
    over = info["overridden"]
    assert len(over) == 2 and all(o["reason"] == "capacity" for o in over)
    assert np.count_nonzero(info["works"]) == 2
    assert env.works_count[:, WORKS_SHIM].sum() == 2


def test_masked_grouting_is_overridden_and_listed():
    env = _env(n=4)
    env.reset(seed=0)
    a = _idle(env)
    a[1] = WORKS_GROUT
    env.step(a)
    m = env.action_masks().reshape(4, 7)
    assert not m[0, 4 + WORKS_GROUT]  # interval after a campaign
    assert m[1, 4 + WORKS_GROUT]
    _, _, _, _, info = env.step(a)
    assert info["overridden"] == [{"section": 0, "requested": "grout", "applied": "none",
                                   "reason": "masked"}]
    assert env.works_count[0, WORKS_GROUT] == 1
    for _ in range(env.scenario.works.grout_min_interval_months - 1):
        env.step(_idle(env))
    assert env.action_masks().reshape(4, 7)[0, 4 + WORKS_GROUT]


def test_mask_agrees_with_what_the_env_accepts():
    """Every choice the mask allows is carried out (capacity permitting); every one it forbids is overridden."""
    env = _env(n=4, scenario={"works": {"capacity_per_month": 100}, "troughs": {"mean_depth_10y_m": 0.3}})
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(40):
        mask = env.action_masks().reshape(4, 7)
        a = _idle(env)
        a[1::2] = rng.integers(0, 3, 4)
        _, _, term, trunc, info = env.step(a)
        listed = {o["section"] for o in info["overridden"]}
        for i in range(4):
            allowed = mask[i, 4 + a[2 * i + 1]]
            assert (info["works"][i] == a[2 * i + 1]) == allowed
            assert (i in listed) == (not allowed)
        if term or trunc:
            env.reset(seed=3)


def test_shims_never_exceed_the_reserve():
    env = _env(n=4, scenario={"troughs": {"mean_depth_10y_m": 0.3}, "safety": {"terminate_on_incident": False}})
    env.reset(seed=4)
    a = _idle(env)
    H = env.scenario.works.shim_reserve_m
    for month in range(60):
        a[1::2] = 0
        a[2 * (month % 4) + 1] = WORKS_SHIM
        env.step(a)
        assert env.shim_m.min() >= 0.0 and env.shim_m.max() <= H
        assert np.all(env.shim_reserve_m() >= 0.0)
    assert env.shim_m.max() == pytest.approx(H)  # deep troughs use it all


def test_shimming_corrects_the_rail():
    sc = {"monitoring": {"irregularity": "none"}}
    env = _env(n=4, scenario=sc)
    env.reset(seed=0)
    for _ in range(24):
        env.step(_idle(env))
    before = env.true_chord_offset_m()
    a = _idle(env)
    i = int(np.argmax(before))
    a[2 * i + 1] = WORKS_SHIM
    env.step(a)
    after = env.true_chord_offset_m()
    assert after[i] < 0.5 * before[i]
    # the rail brought to the regional level, not above it (a month's growth since: the rail
    # map's negative lobes raise it beside a growing trough: 5 um measured here)
    level = (env.rail_m - env.process.regional_m)[env._own_index[i]]
    assert level.min() > -5e-5


def test_grouting_uplift_loss_and_resumed_rate():
    from tunnelgym.costs import cells_touched

    sc = {"monitoring": {"irregularity": "none"}, "events": {"rate_per_km_year": 0.0}}
    env = _env(n=4, scenario=sc)
    env.reset(seed=0)
    for _ in range(23):
        env.step(_idle(env))
    i = int(np.argmax(env.measured_depth_m))
    a = _idle(env)
    a[2 * i + 1] = WORKS_SHIM
    env.step(a)                                   # the trough shimmed, then grouted
    ks = env.process.troughs_in(i * 100.0, (i + 1) * 100.0)
    mult_before = env.process.troughs.multiplier[ks].copy()
    a = _idle(env)
    a[2 * i + 1] = WORKS_GROUT
    uplift_before = env.uplift_m.copy()
    # the works alone (a copy): the lift, then the fasteners readjusted on the lifted rail map
    c = pickle.loads(pickle.dumps(env))
    cost = c._do_works(a[1::2].copy())
    w, cc = env.scenario.works, env.scenario.costs
    reg = c.process.regional_m
    np.testing.assert_array_equal(c.rail_settled_m, c.rail_operator.apply(c.settlement_m))
    np.testing.assert_array_equal(c.rail_m, c.rail_settled_m - c.shim_m)
    i0, i1 = env._section_bounds_of()[i][:2]
    reach = env._taper_points + env.rail_operator.half_width           # taper + the rail map's
    lo, hi = i0 - reach, i1 + reach
    out = np.ones(env.shim_m.size, bool)
    out[lo:hi] = False
    np.testing.assert_array_equal(c.shim_m[out], env.shim_m[out])      # only the lifted stretch
    assert np.all(c.shim_m[lo:hi] <= np.maximum(c.rail_settled_m - reg, 0.0)[lo:hi])
    removed = env.shim_m - c.shim_m
    assert removed.min() >= 0.0 and removed.max() > w.shim_min_change_m    # shims came out
    cp = env._cell_points
    first_cell = i0 - cp * int(np.ceil((i0 - lo) / cp))             # the sections' cell grid
    lift_cells = cells_touched((c.uplift_m - uplift_before)[i0:i1], cp, w.shim_min_change_m)
    shim_cells = cells_touched(removed[first_cell:hi], cp, w.shim_min_change_m)
    assert shim_cells > 0
    assert cost == max(1, lift_cells) * cc.grout_per_cell_cny + shim_cells * cc.shim_per_cell_cny
    env.step(a)
    log = env.grout_log[-1]
    w = env.scenario.works
    assert log["section"] == i
    assert w.grout_uplift_min_m <= log["uplift_m"] <= w.grout_uplift_max_m
    assert log["lifted_m"] == pytest.approx(min(log["uplift_m"], log["lifted_m"]))
    assert log["lifted_m"] <= log["uplift_m"] + 1e-15
    assert w.grout_loss_fraction_min <= log["loss_fraction"] <= w.grout_loss_fraction_max
    assert w.grout_loss_months_min <= log["loss_months"] <= w.grout_loss_months_max
    first_month = log["lifted_m"] * (1.0 - log["loss_fraction"] / log["loss_months"])
    assert (env.uplift_m - uplift_before).max() == pytest.approx(first_month, rel=1e-9)
    ratio = env.process.troughs.multiplier[ks] / mult_before
    assert np.all((ratio >= w.grout_rate_factor_min) & (ratio <= w.grout_rate_factor_max))
    assert np.all(np.abs(ratio - log["rate_factor"]) < 1e-12)
    assert np.all(env.settlement_m >= env.process.regional_m - 1e-12)  # no over-lift
    for _ in range(3):
        env.step(_idle(env))
    assert not env.campaigns
    kept = log["lifted_m"] * (1.0 - log["loss_fraction"])
    assert (env.uplift_m - uplift_before).max() == pytest.approx(kept, rel=1e-9)


def test_observation_is_measured_not_true():
    env0 = _env(scenario={"monitoring": {"levelling_noise_m": 0.0}})
    env1 = _env(scenario={"monitoring": {"levelling_noise_m": 0.001}})
    o0, i0 = env0.reset(seed=3)
    o1, i1 = env1.reset(seed=3)
    for _ in range(12):
        o0, *_r, i0 = env0.step(_idle(env0))
        o1, *_r, i1 = env1.step(_idle(env1))
    np.testing.assert_array_equal(i0["settlement"], i1["settlement"])   # same truth
    assert not np.allclose(o0[1::9][:4], o1[1::9][:4])                  # different survey


def _trough_state(env, centre, wavelength, depth):
    """Put one cosine trough on an otherwise flat line and judge it."""
    from tunnelgym.settlement_process import trough_shape

    env.process.regional_m[:] = 0.0
    env.process.local_m[:] = depth * trough_shape(env.x_m, centre, wavelength, "cosine")
    env._update_profiles()
    return env._judge_sections()


@pytest.mark.parametrize("wavelength,depth", [(20.0, 0.03), (40.0, 0.08)])
def test_trough_across_a_boundary_is_judged_in_full(wavelength, depth):
    env = _env(n=4, scenario={"monitoring": {"irregularity": "none"}})
    env.reset(seed=0)
    inside = _trough_state(env, 150.0, wavelength, depth)
    ref_acc = inside["car_body_acc"].max()
    ref_unl = inside["wheel_unloading"].max()
    assert inside["car_body_acc"].argmax() == 1
    for centre in (197.0, 200.0, 203.0):
        b = _trough_state(env, centre, wavelength, depth)
        assert b["car_body_acc"].max() == pytest.approx(ref_acc, rel=0.03)
        assert b["wheel_unloading"].max() == pytest.approx(ref_unl, rel=0.05, abs=0.003)


def test_render_modes():
    env = _env(n=4, render_mode="rgb_array")
    env.reset(seed=0)
    a = _idle(env)
    a[1] = WORKS_GROUT
    a[4] = 2
    env.step(a)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 10  # something was drawn
    env2 = _env(n=4, render_mode="ansi")
    env2.reset(seed=0)
    env2.step(a)
    text = env2.render()
    assert "grout" in text and text.count("\n") == 4 + 2


def test_env_pickles_and_continues_identically():
    env = _env()
    env.reset(seed=8)
    env.step(_idle(env))
    clone = pickle.loads(pickle.dumps(env))
    a = _idle(env)
    a[0] = 1
    o1, r1, *_ = env.step(a)
    o2, r2, *_ = clone.step(a)
    np.testing.assert_array_equal(o1, o2)
    assert r1 == r2


@pytest.mark.parametrize("mode", ["rgb_array", "ansi"])
def test_check_env_with_rendering(mode):
    from gymnasium.utils.env_checker import check_env

    check_env(gym.make(SMALL, render_mode=mode).unwrapped)


@pytest.mark.parametrize("centre,wavelength,depth", [(160.0, 80.0, 0.25), (175.0, 50.0, 0.12)])
def test_the_window_carries_the_motion_of_a_trough_before_the_section(centre, wavelength, depth):
    """A trough ending at section 2's start: section 2 (judged only while the front wheelset is
    in it) gets the bounce the trough left, as on a window reaching 200 m back."""
    sc = {"monitoring": {"irregularity": "none"}}
    envs = [_env(n=4, scenario=sc), _env(n=4, scenario={**sc, "line": {"window_lead_m": 200.0}})]
    res = []
    for env in envs:
        env.reset(seed=0)
        res.append(_trough_state(env, centre, wavelength, depth))
    for key, tol in (("car_body_acc", 0.03), ("wheel_unloading", 0.03)):
        assert res[0][key][2] == pytest.approx(res[1][key][2], rel=tol, abs=1e-3)
