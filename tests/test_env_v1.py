"""Environment v1: incidents priced as the operator's response, the horizon as termination, measured
indices, the executed action, retired v0 ids and files. Each test fails on the v0 environment."""

from __future__ import annotations

import copy
import json

import gymnasium as gym
import numpy as np
import pytest

import tunnelgym
from tunnelgym.costs import closed_line_cost_per_step, closure_cost_per_hour, incident_cost_cny
from tunnelgym.env import FEATURES, WORKS_SHIM, TunnelMaintenanceEnv
from tunnelgym.scenario import load_scenario

SMALL = "tunnelgym/TunnelMaintenanceSmall-v1"
#: Q/P of the default car on the German-low track is ~0.1: a limit of 0.105 makes incidents common
FRAGILE = {"safety": {"derailment_coefficient_limit": 0.105}}
_COL = {name: k for k, (name, *_rest) in enumerate(FEATURES)}


def _idle(env):
    return np.zeros(env.action_space.shape, np.int64)


def _first_incident(env, seed=0, months=60):
    """Step at line speed, no works, until a month with an incident; returns its info."""
    env.reset(seed=seed)
    for _ in range(months):
        _, _, term, _, info = env.step(_idle(env))
        if info["incidents"]:
            return info
        assert not term
    raise AssertionError("no incident")


# ----------------------------------------------------------------------------- costs
def test_closure_and_closed_line_costs_are_the_formulas():
    sc = load_scenario("default")
    c, s = sc.costs, sc.safety
    per_hour = c.trains_per_day * c.passengers_per_train / c.operating_hours_per_day \
        * c.bus_bridge_detour_h * c.value_of_time_cny_per_h + c.bus_bridge_cny_per_h
    assert closure_cost_per_hour(c) == pytest.approx(per_hour, rel=1e-15)
    assert per_hour == pytest.approx(300 * 600 / 18 * 0.5 * 30 + 20000)        # 170 k CNY/h by default
    assert incident_cost_cny(c, s) == pytest.approx(s.incident_penalty_cny + s.closure_hours * per_hour)
    assert closed_line_cost_per_step(c) == pytest.approx(per_hour * c.operating_hours_per_day * c.days_per_step)


def test_an_incident_goes_on_priced_and_holds_the_section_at_the_lowest_speed():
    env = TunnelMaintenanceEnv(n_sections=4, scenario=FRAGILE)
    info = _first_incident(env)
    inc = info["incidents"]
    sc = env.scenario
    assert info["cost"] == float(len(inc))
    expected = len(inc) * incident_cost_cny(sc.costs, sc.safety)
    assert info["costs_cny"]["safety"] == pytest.approx(expected, rel=1e-12)
    assert info["safety_costs_cny"]["closed_line"] == 0.0
    assert info["reward_parts"]["safety"] == pytest.approx(-expected / sc.costs.reward_unit_cny)
    L = env.n_levels
    mask = env.action_masks().reshape(4, L + 3)
    for s in range(4):
        held = s in inc
        assert info["emergency"][s] == held
        assert mask[s, :L].tolist() == ([False] * (L - 1) + [True] if held else [True] * L)
    # line speed asked for everywhere: the held sections run at the lowest level, listed
    _, _, term, trunc, info = env.step(_idle(env))
    assert not term and not trunc
    assert {o["section"] for o in info["speed_overridden"]} == set(inc)
    assert all(o["reason"] == "emergency restriction" and o["applied_kmh"] == env.levels_kmh[-1]
               for o in info["speed_overridden"])
    assert np.all(info["action_executed"][0::2][inc] == L - 1)
    assert np.all(info["speed_kmh"][inc] == env.levels_kmh[-1])


def test_works_lift_the_emergency_restriction_from_the_next_month():
    env = TunnelMaintenanceEnv(n_sections=4, scenario={**FRAGILE, "works": {"capacity_per_month": 4}})
    info = _first_incident(env)
    s = info["incidents"][0]
    a = _idle(env)
    a[2 * s] = env.n_levels - 1
    a[2 * s + 1] = WORKS_SHIM
    _, _, _, _, info = env.step(a)
    assert info["works"][s] == WORKS_SHIM
    assert info["speed_kmh"][s] == env.levels_kmh[-1]          # held through the month of the works
    if s not in info["incidents"]:                               # unless a new incident holds it again
        assert not info["emergency"][s]
        assert env.action_masks().reshape(4, -1)[s, : env.n_levels].all()


def test_no_emergency_restriction_when_switched_off():
    env = TunnelMaintenanceEnv(n_sections=4, scenario={"safety": {"derailment_coefficient_limit": 0.105,
                                                                  "emergency_restriction": False}})
    info = _first_incident(env)
    assert not info["emergency"].any() and env.action_masks().all()


def test_terminating_on_an_incident_charges_the_months_left_as_a_closed_line():
    sc = {"safety": {"derailment_coefficient_limit": 0.105, "terminate_on_incident": True}}
    env = TunnelMaintenanceEnv(n_sections=4, horizon_months=120, scenario=sc)
    env.reset(seed=0)
    for _ in range(120):
        _, _, term, trunc, info = env.step(_idle(env))
        if term:
            break
    assert term and not trunc and info["incidents"] and env.month < 120
    c = env.scenario.costs
    assert info["safety_costs_cny"]["closed_line"] == pytest.approx((120 - env.month) * closed_line_cost_per_step(c))


def test_ending_early_is_never_cheaper_than_going_on():
    """For every heuristic and every tuned heuristic shipped for the small env, on 100 seeds
    (5-year episodes): the episode cost with
    ``terminate_on_incident`` is at least the cost of the episode that goes on (they agree up to
    the first incident), and strictly more wherever an incident came before the last month.
    Incidents are rare on the calibrated default line, so the line here has a Q/P limit of
    0.105 (``FRAGILE``): most episodes meet one."""
    from agents.evaluation import evaluate_policy_episodes
    from agents.heuristics import HEURISTICS, make_heuristic
    from agents.policy_spec import policy_spec, shipped_policies

    spaces_of = gym.make(SMALL)
    tuned = [n for n in shipped_policies() if n.startswith("tuned-") and n.endswith("-small")]
    assert len(tuned) == 3
    ended = 0
    for name in list(HEURISTICS) + tuned:
        pol = make_heuristic(name, spaces_of) if name in HEURISTICS else policy_spec(name).build(spaces_of)
        runs = {t: evaluate_policy_episodes(pol, SMALL, 100, seed=2000, env_kwargs={
                    "horizon_months": 60,
                    "scenario": {"safety": {**FRAGILE["safety"], "terminate_on_incident": t}}})
                for t in (False, True)}
        on, off = runs[False], runs[True]
        assert np.all(on.steps == 60)
        assert np.all(off.cost >= on.cost), name
        early = off.steps < 60
        assert np.all(off.cost[early] > on.cost[early]), name
        assert np.all(on.safety_incidents[early] > 0)
        ended += int(early.sum())
    assert ended > 300        # the comparison met many episodes that ended early


# ----------------------------------------------------------------------------- episode end
@pytest.mark.parametrize("horizon", [3, 120, 240])
def test_the_horizon_ends_the_episode_as_terminated(horizon):
    env = gym.make(SMALL, horizon_months=horizon)
    obs, _ = env.reset(seed=0)
    for month in range(1, horizon + 1):
        obs, _, term, trunc, _ = env.step(_idle(env))
        assert not trunc
        assert term == (month == horizon)
    assert obs[-1] == 0.0                         # the time left is observed: the horizon is the task's


def test_max_episode_steps_still_truncates():
    env = gym.make(SMALL, max_episode_steps=5)
    env.reset(seed=0)
    for _ in range(5):
        _, _, term, trunc, _ = env.step(_idle(env))
    assert trunc and not term


# ----------------------------------------------------------------------------- observation, info
def test_zero_index_noise_gives_the_exact_indices():
    sc = {"monitoring": {"car_body_acc_noise": 0.0, "wheel_unloading_noise": 0.0,
                         "derailment_coefficient_noise": 0.0}}
    env = TunnelMaintenanceEnv(n_sections=4, scenario=sc)
    env.reset(seed=1)
    lim = env._limits
    for _ in range(5):
        obs, _, _, _, info = env.step(_idle(env))
        table = obs[:-1].reshape(4, len(FEATURES))
        for k, name in enumerate(("car_body_acc", "wheel_unloading", "derailment_coefficient")):
            exact = np.clip(info["indices"][name] / lim[k], FEATURES[_COL[name]][2], FEATURES[_COL[name]][3])
            np.testing.assert_array_equal(table[:, _COL[name]], exact.astype(np.float32))
            np.testing.assert_array_equal(info["measured_indices"][name], info["indices"][name])


def test_measured_indices_carry_their_relative_noise():
    env = TunnelMaintenanceEnv(n_sections=40)
    sigma = env._index_sigma
    ratios = {k: [] for k in range(3)}
    env.reset(seed=3)
    for _ in range(12):
        _, _, _, _, info = env.step(_idle(env))
        for k, name in enumerate(("car_body_acc", "wheel_unloading", "derailment_coefficient")):
            true, meas = info["indices"][name], info["measured_indices"][name]
            ok = true > 0
            ratios[k].extend((meas[ok] / true[ok] - 1.0).tolist())
    for k in range(3):
        r = np.asarray(ratios[k])                  # 480 samples of (1 + sigma z) - 1
        assert abs(r.mean()) < 4 * sigma[k] / np.sqrt(r.size)
        assert 0.85 * sigma[k] < r.std() < 1.15 * sigma[k]


def test_action_executed_is_what_was_carried_out():
    env = TunnelMaintenanceEnv(n_sections=4, scenario=FRAGILE)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(12):
        a = np.empty(8, np.int64)
        a[0::2] = rng.integers(0, env.n_levels, 4)
        a[1::2] = rng.integers(0, 3, 4)
        twin = copy.deepcopy(env)
        obs, r, _, _, info = env.step(a)
        ex = info["action_executed"]
        assert ex.shape == a.shape and ex.dtype == np.int64
        np.testing.assert_array_equal(ex[1::2], info["works"])
        np.testing.assert_array_equal(env.levels_kmh[ex[0::2]], info["speed_kmh"])
        changed = {i for i in range(4) if not np.array_equal(a[2 * i:2 * i + 2], ex[2 * i:2 * i + 2])}
        listed = {o["section"] for o in info["overridden"] + info["speed_overridden"]}
        assert changed == listed
        # the executed action is a fixed point: stepping it changes nothing and gives the same step
        obs2, r2, _, _, info2 = twin.step(ex)
        np.testing.assert_array_equal(obs, obs2)
        assert r == r2 and not info2["overridden"] and not info2["speed_overridden"]


def test_info_cost_counts_the_incidents_of_the_step():
    env = TunnelMaintenanceEnv(n_sections=4, scenario=FRAGILE)
    env.reset(seed=0)
    seen = 0
    for _ in range(24):
        _, _, _, _, info = env.step(_idle(env))
        assert info["cost"] == float(len(info["incidents"]))
        seen += len(info["incidents"])
    assert seen > 0


# ----------------------------------------------------------------------------- retired v0
def test_v0_ids_are_gone_and_named_in_the_message():
    for old, new in tunnelgym.RETIRED_IDS.items():
        assert old not in gym.registry and new in gym.registry
        with pytest.raises(gym.error.Error, match="v1"):
            gym.make(old)
        assert new in tunnelgym.retired_id_message(old)
    assert tunnelgym.retired_id_message("tunnelgym/TunnelMaintenance-v1") is None


def test_v0_policy_files_are_refused(tmp_path):
    from agents.heuristics import ThresholdMaintenance
    from agents.optimise import OptimisationResult
    from agents.policy_io import PolicyFileError, _read_meta
    from agents.policy_spec import policy_spec

    defaults = {k: v[0] for k, v in ThresholdMaintenance.param_specs().items()}
    res = OptimisationResult(heuristic="threshold-maintenance", env_id="tunnelgym/TunnelMaintenance-v0",
                             env_kwargs={}, seed=0, n_episodes=1, n_trials=1, sampler="tpe", searched=[],
                             best_params=defaults, best_value=1.0, default_params=defaults, default_value=1.0)
    path = tmp_path / "tuned-v0.json"
    path.write_text(json.dumps(res.to_dict()))
    with pytest.raises(ValueError, match="retired in tunnelgym 0.2.0.*TunnelMaintenance-v1"):
        policy_spec(path)
    learnt = {"format": "tunnelgym-policy", "format_version": 1, "algo": "ppo",
              "env_id": "tunnelgym/TunnelMaintenanceSmall-v0", "env_kwargs": {}, "observation_shape": [37],
              "action_nvec": [4, 3] * 4, "net_arch": [8], "activation": "tanh", "weights_file": "w.safetensors",
              "weights_sha256": "0" * 64, "normalization": None}
    from agents.policy_io import _REQUIRED

    for key in _REQUIRED:
        learnt.setdefault(key, None)
    p = tmp_path / "policy.json"
    p.write_text(json.dumps(learnt))
    with pytest.raises(PolicyFileError, match="refused.*TunnelMaintenanceSmall-v1"):
        _read_meta(p)
