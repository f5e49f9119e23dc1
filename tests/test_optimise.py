"""agents.optimise: optuna search of heuristic parameters under common random numbers."""

from __future__ import annotations

import concurrent.futures as cf
import json
import multiprocessing

import gymnasium as gym
import pytest

import tunnelgym  # noqa: F401  (registers the ids)
from agents.evaluation import evaluate_policy_episodes
from agents.heuristics import HEURISTICS, make_heuristic
from agents.optimise import OptimisationResult, optimise_heuristic
from solver.sweeps.parallel import InProcessExecutor

ENV = "tunnelgym/TunnelMaintenanceSmall-v1"
KW = {"horizon_months": 6, "max_episode_steps": 6}


@pytest.fixture(scope="module")
def result() -> OptimisationResult:
    return optimise_heuristic("practice-rules", ENV, n_trials=5, n_episodes=3, seed=3, env_kwargs=KW)


def test_first_trial_is_defaults_and_best_not_worse(result):
    defaults = {k: v[0] for k, v in HEURISTICS["practice-rules"].param_specs().items()}
    assert result.trials[0]["params"] == {k: defaults[k] for k in result.searched}
    assert result.trials[0]["mean_cost"] == result.default_value
    assert result.best_value <= result.default_value
    assert len(result.trials) == 5
    assert "capacity" not in result.searched and result.best_params["capacity"] == defaults["capacity"]
    # the defaults' value is the defaults evaluated on the same seeds
    stats = evaluate_policy_episodes(make_heuristic("practice-rules", gym.make(ENV, **KW)), ENV, 3,
                                     seed=3, env_kwargs=KW)
    assert result.default_value == pytest.approx(float(stats.cost.mean()), rel=0, abs=1e-12)
    # the search moved away from the defaults at least once
    assert any(t["params"] != result.trials[0]["params"] for t in result.trials[1:])


def test_best_value_equals_reevaluation_of_best_params(result):
    env = gym.make(ENV, **KW)
    stats = evaluate_policy_episodes(result.policy(env), ENV, result.n_episodes, seed=result.seed,
                                     env_kwargs=KW)
    assert stats.seeds.tolist() == result.episode_seeds == [3, 4, 5]
    assert float(stats.cost.mean()) == pytest.approx(result.best_value, rel=0, abs=1e-12)
    assert result.best_value == min(t["mean_cost"] for t in result.trials if t["mean_cost"] is not None)


def test_same_seed_same_trials(result):
    again = optimise_heuristic("practice-rules", ENV, n_trials=5, n_episodes=3, seed=3, env_kwargs=KW)
    assert again.trials == result.trials
    assert again.best_params == result.best_params
    other = optimise_heuristic("practice-rules", ENV, n_trials=3, n_episodes=3, seed=4, env_kwargs=KW)
    assert other.trials[1]["params"] != result.trials[1]["params"]


def test_order_constraints_repaired(result):
    for t in result.trials:
        p = {**result.default_params, **t["params"]}
        assert p["level1_chord_mm"] <= p["level2_chord_mm"] <= p["level3_chord_mm"]
        assert p["grout_reserve_mm"] <= p["shim_reserve_mm"]
        HEURISTICS["practice-rules"]._validate(p)


def test_params_to_search_restricts(result):
    r = optimise_heuristic("threshold-maintenance", ENV, n_trials=4, n_episodes=2, seed=0, env_kwargs=KW,
                           params_to_search=["shim_chord_mm"])
    assert r.searched == ["shim_chord_mm"]
    specs = HEURISTICS["threshold-maintenance"].param_specs()
    for k, v in r.best_params.items():
        if k != "shim_chord_mm":
            assert v == specs[k][0]
    assert all(set(t["params"]) == {"shim_chord_mm"} for t in r.trials)
    assert len({t["params"]["shim_chord_mm"] for t in r.trials}) == 4


def test_executor_does_not_change_results():
    args = dict(n_trials=3, n_episodes=4, seed=1, env_kwargs=KW)
    ref = optimise_heuristic("threshold-maintenance", ENV, executor=InProcessExecutor(), **args)
    with cf.ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        par = optimise_heuristic("threshold-maintenance", ENV, executor=pool, **args)
    assert par.best_value == ref.best_value
    assert par.trials == ref.trials
    none = optimise_heuristic("threshold-maintenance", ENV, **args)
    assert none.trials == ref.trials


def test_json_round_trip(result, tmp_path):
    path = tmp_path / "sub" / "tuned.json"
    text = result.to_json(path)
    assert path.read_text() == text
    data = json.loads(text)
    assert data["heuristic"] == "practice-rules" and data["best_value"] == result.best_value
    back = OptimisationResult.from_json(path)
    assert back == result
    assert OptimisationResult.from_json(text) == result
    env = gym.make(ENV, **KW)
    assert back.policy(env).params == result.policy(env).params == result.best_params
    with pytest.raises(ValueError, match="format"):
        OptimisationResult.from_json("{}")


@pytest.mark.parametrize("kwargs, match", [
    (dict(name="no-such"), "unknown heuristic"),
    (dict(params_to_search=["nope"]), "unknown parameter"),
    (dict(params_to_search=["capacity"]), "unknown parameter"),
    (dict(n_trials=0), "n_trials"),
    (dict(n_episodes=0), "n_episodes"),
    (dict(n_trials=1.5), "n_trials"),
    (dict(sampler="random"), "sampler"),
    (dict(name="do-nothing"), "no parameter"),
])
def test_bad_arguments(kwargs, match):
    args = dict(name="practice-rules", env_id=ENV, n_trials=2, n_episodes=1, seed=0, env_kwargs=KW)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        optimise_heuristic(**args)


def test_cmaes_sampler_runs_or_explains():
    try:
        import cmaes  # noqa: F401
    except ImportError:
        with pytest.raises(ValueError, match="cmaes"):
            optimise_heuristic("practice-rules", ENV, 2, 1, 0, KW, sampler="cmaes")
        return
    r = optimise_heuristic("practice-rules", ENV, 3, 1, 0, KW, sampler="cmaes")
    assert r.sampler == "cmaes" and r.best_value <= r.default_value


def test_search_space_is_within_the_valid_ranges():
    for name, cls in HEURISTICS.items():
        specs = cls.param_specs()
        for k, (_d, lo, hi, _) in cls.search_space().items():
            assert specs[k][1] <= lo < hi <= specs[k][2], (name, k)
        assert "capacity" not in cls.search_space() and "shim_reserve_mm" not in cls.search_space()
    r = optimise_heuristic("threshold-maintenance", ENV, n_trials=3, n_episodes=1, seed=0, env_kwargs=KW)
    assert r.searched == list(HEURISTICS["threshold-maintenance"].SEARCH)
    for t in r.trials[1:]:
        for k, v in t["params"].items():
            lo, hi = HEURISTICS["threshold-maintenance"].SEARCH[k]
            assert lo <= v <= hi
