"""Heuristic policies: valid actions over whole episodes, each rule on crafted observations,
batching, parameter validation."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import tunnelgym  # noqa: F401  (registers the ids)
from agents.heuristics import (
    HEURISTICS,
    DoNothing,
    PracticeRules,
    PreventiveGrouting,
    SpeedRestrictionOnExceedance,
    ThresholdMaintenance,
    make_heuristic,
)
from tunnelgym.env import FEATURE_SCALE, FEATURES

ENV_ID = "tunnelgym/TunnelMaintenanceSmall-v1"
N = 4
L = 4
NAMES = [f[0] for f in FEATURES]


@pytest.fixture(scope="module")
def env():
    e = gym.make(ENV_ID, horizon_months=12)
    yield e
    e.close()


def make_obs(n: int = N, time_left: float = 0.5, **per_section) -> np.ndarray:
    """A flat observation with chosen feature values (scaled units), by feature name.

    ``per_section[name]`` is a scalar or a length-n sequence; unnamed features are 0 except
    ``shim_reserve`` (1: full) and ``since_grouting`` (1: never grouted)."""
    defaults = {"shim_reserve": 1.0, "since_grouting": 1.0}
    table = np.zeros((n, len(NAMES)), np.float32)
    for k, name in enumerate(NAMES):
        table[:, k] = per_section.pop(name, defaults.get(name, 0.0))
    assert not per_section, f"unknown features {per_section}"
    return np.append(table.ravel(), np.float32(time_left)).astype(np.float32)


def chord(mm):
    return np.asarray(mm, float) / (FEATURE_SCALE["chord_offset"] * 1000.0)


def depth(mm):
    return np.asarray(mm, float) / (FEATURE_SCALE["depth"] * 1000.0)


def mask(shim=True, grout=True, n=N):
    m = np.ones((n, L + 3), bool)
    m[:, L + 1] = shim
    m[:, L + 2] = grout
    return m.ravel()


def speeds(a):
    return a[0::2].tolist()


def works(a):
    return a[1::2].tolist()


# ---------------------------------------------------------------------- whole episodes
AGGRESSIVE = {
    "do-nothing": {},
    "speed-restriction": {"fraction": 0.1, "lift_ratio": 0.5},
    "threshold-maintenance": {"shim_chord_mm": 0.0, "grout_depth_mm": 0.0},
    "preventive-grouting": {"interval_months": 1.0, "min_depth_mm": 0.0},
    "practice-rules": {"shim_chord_mm": 0.0, "level1_chord_mm": 1.0, "level2_chord_mm": 2.0,
                       "level3_chord_mm": 3.0, "grout_reserve_mm": 29.0},
    "index-guard": {"fraction": 0.05, "lift_ratio": 0.5, "shim_chord_mm": 0.0, "grout_reserve_mm": 29.0},
}


@pytest.mark.parametrize("name", sorted(HEURISTICS))
@pytest.mark.parametrize("aggressive", [False, True])
def test_whole_episodes_valid_actions(env, name, aggressive):
    params = AGGRESSIVE[name] if aggressive else {}
    pol = make_heuristic(name, env, **params)
    cap = int(pol.params["capacity"])
    n_works = 0
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            m = env.unwrapped.action_masks()
            a, state = pol.predict(obs, action_masks=m)
            assert state is None
            assert a.shape == env.action_space.shape and a.dtype == np.int64
            assert env.action_space.contains(a)
            mm = m.reshape(N, L + 3)
            for i in range(N):
                assert mm[i, a[2 * i]] and mm[i, L + a[2 * i + 1]], (i, a, mm)
            assert np.count_nonzero(a[1::2]) <= cap
            obs, _, term, trunc, info = env.step(a)
            assert not [o for o in info["overridden"] if o["reason"] == "masked"]
            n_works += int(np.count_nonzero(info["works"]))
            done = term or trunc
    if name == "do-nothing":
        assert n_works == 0
    if aggressive and name in ("threshold-maintenance", "preventive-grouting", "practice-rules"):
        assert n_works > 0


def test_masks_are_exercised(env):
    """Preventive grouting every month must meet the grouting mask and step around it."""
    pol = make_heuristic("preventive-grouting", env, interval_months=1.0, min_depth_mm=0.0,
                         capacity=4.0)
    obs, _ = env.reset(seed=0)
    saw_masked = False
    for _ in range(6):
        m = env.unwrapped.action_masks().reshape(N, L + 3)
        saw_masked |= not m[:, L + 2].all()
        a, _ = pol.predict(obs, action_masks=m.ravel())
        assert all(m[i, L + 2] or a[2 * i + 1] == 0 for i in range(N))
        obs, *_ = env.step(a)
    assert saw_masked


# ---------------------------------------------------------------------- crafted observations
def test_do_nothing(env):
    a, _ = DoNothing.for_env(env).predict(make_obs(chord_offset=chord(40), car_body_acc=5.0))
    assert a.tolist() == [0] * (2 * N)


def test_practice_rules(env):
    pol = PracticeRules.for_env(env)
    a, _ = pol.predict(make_obs(chord_offset=chord([13, 0, 3, 0])))
    assert speeds(a) == [1, 0, 0, 0] and works(a) == [1, 0, 0, 0]
    a, _ = pol.predict(make_obs(chord_offset=chord([5.9, 21, 25, 12.5])))
    assert speeds(a) == [0, 2, 3, 1]
    assert works(a) == [0, 1, 1, 0]                       # capacity 2: the largest chords first
    a, _ = pol.predict(make_obs(shim_reserve=[9 / 30, 11 / 30, 1.0, 1.0]))
    assert works(a) == [2, 0, 0, 0] and speeds(a) == [0] * N
    # grouting masked: shim if wanted, otherwise none; shim masked too: none
    obs = make_obs(shim_reserve=9 / 30, chord_offset=chord([13, 3, 0, 0]))
    a, _ = pol.predict(obs, action_masks=mask(grout=False))
    assert works(a) == [1, 0, 0, 0]
    a, _ = pol.predict(obs, action_masks=mask(grout=False, shim=False))
    assert works(a) == [0, 0, 0, 0] and speeds(a) == [1, 0, 0, 0]
    a, _ = pol.predict(obs)
    assert works(a) == [2, 2, 0, 0]                       # both reserves low: grout before shim
    # a different full reserve changes what 9/30 means
    a, _ = PracticeRules.for_env(env, shim_reserve_mm=60.0).predict(make_obs(shim_reserve=9 / 30))
    assert works(a) == [0] * N


def test_capacity_ranking(env):
    obs = make_obs(chord_offset=chord([7, 10, 9, 8]))
    assert works(PracticeRules.for_env(env).predict(obs)[0]) == [0, 1, 1, 0]
    assert works(PracticeRules.for_env(env, capacity=3).predict(obs)[0]) == [0, 1, 1, 1]
    assert works(PracticeRules.for_env(env, capacity=0).predict(obs)[0]) == [0, 0, 0, 0]
    tie = make_obs(chord_offset=chord([7, 7, 7, 7]))     # ties: lower section index first
    assert works(PracticeRules.for_env(env).predict(tie)[0]) == [1, 1, 0, 0]


def test_speed_restriction(env):
    pol = SpeedRestrictionOnExceedance.for_env(env)       # fraction 0.8, lift below 0.64
    lv = np.array([0, 1, 3, 2]) / (L - 1)
    a, _ = pol.predict(make_obs(car_body_acc=0.9, speed_level=lv))
    assert speeds(a) == [1, 2, 3, 3] and works(a) == [0] * N
    a, _ = pol.predict(make_obs(wheel_unloading=[0.85, 0, 0, 0], derailment_coefficient=[0, 0.81, 0, 0],
                                car_body_acc=[0, 0, 0.5, 0.7], speed_level=lv))
    assert speeds(a) == [1, 2, 0, 2]                      # 0.5 < 0.64: lift; 0.7: keep (hysteresis)
    a, _ = pol.predict(make_obs(car_body_acc=0.1, speed_level=lv))
    assert speeds(a) == [0] * N
    a, _ = SpeedRestrictionOnExceedance.for_env(env, fraction=1.0).predict(
        make_obs(car_body_acc=0.9, speed_level=lv))
    assert speeds(a) == [0, 1, 3, 2]


def test_threshold_maintenance(env):
    pol = ThresholdMaintenance.for_env(env, grout_depth_mm=20.0)
    a, _ = pol.predict(make_obs(chord_offset=chord([7, 5, 0, 0]), depth=depth([0, 0, 25, 15])))
    assert works(a) == [1, 0, 2, 0] and speeds(a) == [0] * N
    a, _ = pol.predict(make_obs(shim_reserve=[1.0, 9 / 30, 1.0, 1.0]))
    assert works(a) == [0, 2, 0, 0]
    a, _ = pol.predict(make_obs(chord_offset=chord(7), depth=depth(25)), action_masks=mask(grout=False))
    assert works(a) == [1, 1, 0, 0]                       # grouting masked: shim instead


def test_preventive_grouting(env):
    pol = PreventiveGrouting.for_env(env, interval_months=24.0, min_depth_mm=5.0)
    since = np.array([23, 24, 120, 120]) / 120
    a, _ = pol.predict(make_obs(since_grouting=since, depth=depth([30, 10, 10, 2])))
    assert works(a) == [0, 2, 2, 0]
    a, _ = pol.predict(make_obs(depth=depth([10, 30, 20, 40])))   # all due: deepest first
    assert works(a) == [0, 2, 0, 2]
    a, _ = pol.predict(make_obs(depth=depth(30)), action_masks=mask(grout=False))
    assert works(a) == [0] * N


def test_features_decoded_by_name(env):
    pol = DoNothing.for_env(env)
    values = {name: np.arange(N) + 10 * k for k, name in enumerate(NAMES)}
    feats, t = pol.decode(make_obs(time_left=0.25, **values))
    assert t == 0.25
    for name in NAMES:
        np.testing.assert_allclose(feats[name], values[name])


# ---------------------------------------------------------------------- batching
@pytest.mark.parametrize("name", sorted(HEURISTICS))
def test_batch_equals_single(env, name):
    pol = make_heuristic(name, env)
    rng = np.random.default_rng(3)
    k = 16
    obs = np.stack([make_obs(depth=rng.uniform(0, 1.2, N), chord_offset=rng.uniform(0, 3, N),
                             speed_level=rng.integers(0, L, N) / (L - 1),
                             shim_reserve=rng.uniform(0, 1, N), since_grouting=rng.uniform(0, 1, N),
                             car_body_acc=rng.uniform(0, 1.5, N), wheel_unloading=rng.uniform(0, 1, N),
                             derailment_coefficient=rng.uniform(0, 1, N)) for _ in range(k)])
    masks = rng.random((k, N * (L + 3))) < 0.7
    for i in range(N):
        masks[:, i * (L + 3):i * (L + 3) + L] = True      # the env's masks allow every speed
    batch, _ = pol.predict(obs, action_masks=masks)
    assert batch.shape == (k, 2 * N)
    single = np.stack([pol.predict(obs[j], action_masks=masks[j])[0] for j in range(k)])
    np.testing.assert_array_equal(batch, single)
    one_mask, _ = pol.predict(obs, action_masks=masks[0])            # a flat mask broadcasts
    np.testing.assert_array_equal(one_mask, np.stack([pol.predict(o, action_masks=masks[0])[0] for o in obs]))
    if name != "do-nothing":
        assert len({tuple(r) for r in batch}) > 1          # the rule reacts to the observations


# ---------------------------------------------------------------------- validation
def test_constructor_and_for_env_agree(env):
    a = PracticeRules(env.observation_space, env.action_space, shim_chord_mm=4.0)
    b = PracticeRules.for_env(env, shim_chord_mm=4.0)
    assert a.params == b.params and a.params["shim_chord_mm"] == 4.0
    assert all(isinstance(v, float) for v in b.params.values())
    assert set(b.params) == set(PracticeRules.param_specs())


@pytest.mark.parametrize("cls, params, match", [
    (PracticeRules, {"shim_chord": 6.0}, "unknown parameter"),
    (PracticeRules, {"shim_chord_mm": -1.0}, "out of range"),
    (PracticeRules, {"shim_chord_mm": float("nan")}, "out of range"),
    (PracticeRules, {"shim_chord_mm": "6"}, "must be a number"),
    (PracticeRules, {"level1_chord_mm": 25.0}, "level1_chord_mm <= level2_chord_mm"),
    (PracticeRules, {"grout_reserve_mm": 40.0}, "grout_reserve_mm"),
    (PracticeRules, {"capacity": 1.5}, "whole number"),
    (SpeedRestrictionOnExceedance, {"fraction": 0.0}, "out of range"),
    (SpeedRestrictionOnExceedance, {"lift_ratio": 1.2}, "out of range"),
    (PreventiveGrouting, {"interval_months": 150.0}, "out of range"),
    (ThresholdMaintenance, {"shim_reserve_mm": 0.0}, "out of range"),
    (DoNothing, {"fraction": 0.8}, "unknown parameter"),
])
def test_bad_params(env, cls, params, match):
    with pytest.raises(ValueError, match=match):
        cls.for_env(env, **params)


def test_bad_inputs(env):
    with pytest.raises(ValueError, match="unknown heuristic 'nope'"):
        make_heuristic("nope", env)
    pol = PracticeRules.for_env(env)
    with pytest.raises(ValueError, match="observation has shape"):
        pol.predict(np.zeros(9 * N))
    with pytest.raises(ValueError, match="action_masks has shape"):
        pol.predict(make_obs(), action_masks=np.ones(N * (L + 3) - 1, bool))
    with pytest.raises(ValueError, match="action_masks has shape"):
        pol.predict(np.stack([make_obs()] * 3), action_masks=np.ones((2, N * (L + 3)), bool))
    dict_env = gym.make(ENV_ID, horizon_months=12, observation="dict")
    with pytest.raises(ValueError, match="observation='flat'"):
        PracticeRules.for_env(dict_env)
    dict_env.close()
    with pytest.raises(ValueError, match="action_space"):
        PracticeRules(env.observation_space, gym.spaces.Discrete(3))
