"""Evaluation over an executor equals the serial evaluation; policies resolve by name or file."""

import json

import gymnasium as gym
import numpy as np
import pytest

import tunnelgym  # noqa: F401
from agents.evaluation import evaluate_policy_episodes
from agents.heuristics import make_heuristic
from agents.parallel_evaluation import evaluate_parallel, join_stats
from agents.policy_spec import PolicySpec, policy_spec
from solver.sweeps.parallel import make_executor
from tunnelgym.cli import main

SMALL = "tunnelgym/TunnelMaintenanceSmall-v1"
KW = {"horizon_months": 6, "max_episode_steps": 6}


def test_pool_equals_serial():
    spec = policy_spec("practice-rules")
    serial = evaluate_policy_episodes(make_heuristic("practice-rules", gym.make(SMALL, **KW)), SMALL, 6, 11,
                                      env_kwargs=KW)
    with make_executor(workers=2) as ex:
        par = evaluate_parallel(spec, SMALL, 6, 11, env_kwargs=KW, executor=ex, n_chunks=4)
    np.testing.assert_array_equal(par.seeds, serial.seeds)
    np.testing.assert_array_equal(par.cost, serial.cost)
    np.testing.assert_array_equal(par.works, serial.works)
    inproc = evaluate_parallel(spec, SMALL, 6, 11, env_kwargs=KW)
    np.testing.assert_array_equal(inproc.cost, serial.cost)


def test_join_and_errors():
    with pytest.raises(ValueError, match="nothing to join"):
        join_stats([])
    with pytest.raises(ValueError, match="n_episodes=0"):
        evaluate_parallel(policy_spec("do-nothing"), SMALL, 0, 0)
    with pytest.raises(TypeError, match="PolicySpec"):
        evaluate_parallel("do-nothing", SMALL, 1, 0)
    with pytest.raises(ValueError, match="neither a heuristic"):
        policy_spec("no-such-policy")


def test_tuned_heuristic_file_resolves(tmp_path):
    from agents.optimise import optimise_heuristic

    res = optimise_heuristic("threshold-maintenance", SMALL, n_trials=2, n_episodes=1, seed=0,
                             env_kwargs=KW, params_to_search=["shim_chord_mm"])
    res.to_json(tmp_path / "tuned.json")
    spec = policy_spec(str(tmp_path / "tuned.json"))
    assert spec.kind == "heuristic" and spec.heuristic == "threshold-maintenance"
    assert spec.params == res.best_params
    pol = spec.build(gym.make(SMALL, **KW))
    assert pol.params == make_heuristic("threshold-maintenance", gym.make(SMALL, **KW), **res.best_params).params
    (tmp_path / "other.json").write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(ValueError, match="has format 'something-else'"):
        policy_spec(str(tmp_path / "other.json"))


def test_saved_policy_evaluates_from_the_cli(tmp_path, capsys):
    pytest.importorskip("sb3_contrib")
    from sb3_contrib import MaskablePPO
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.policy_io import save_policy
    from agents.training import make_training_env

    venv = VecNormalize(make_training_env(SMALL, 1, 0, KW))
    model = MaskablePPO("MlpPolicy", venv, n_steps=8, batch_size=8, seed=0, policy_kwargs={"net_arch": [8]})
    path = save_policy(model, tmp_path / "p", SMALL, KW, venv)
    spec = policy_spec(str(path))
    assert isinstance(spec, PolicySpec) and spec.kind == "learnt"
    args = ["evaluate", "--policy", str(path), "--episodes", "2", "--horizon-months", "6", "--seed", "3", "--json"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    ref = evaluate_policy_episodes(spec.build(gym.make(SMALL, **KW)), SMALL, 2, 3, env_kwargs=KW)
    assert out["mean_cost"] == pytest.approx(float(ref.cost.mean()), rel=1e-12)
    # a policy for the 4-section env refused on the 12-section one, before anything runs
    assert main(["evaluate", "--policy", str(path), "--env", "tunnelgym/TunnelMaintenance-v1", "--episodes", "1",
                 "--horizon-months", "6"]) == 2
    assert "trained for observation shape" in capsys.readouterr().err


def test_heuristic_with_parameters_by_name():
    from agents.heuristics import SpeedRestrictionOnExceedance

    spec = policy_spec("speed-restriction:fraction=0.95:lift_ratio=0.5")
    assert spec.kind == "heuristic" and spec.heuristic == "speed-restriction"
    assert spec.params == {"fraction": 0.95, "lift_ratio": 0.5}
    pol = spec.build(gym.make(SMALL))
    assert isinstance(pol, SpeedRestrictionOnExceedance) and pol.params["fraction"] == 0.95
    assert pol.name == "speed-restriction:fraction=0.95:lift_ratio=0.5"
    for bad, match in (("speed-restriction:fraction", "must read key=value"),
                       ("speed-restriction:fraction=x", "must read key=value"),
                       ("speed-restriction:nope=1", r"unknown parameter\(s\) \['nope'\]"),
                       ("speed-restriction:fraction=99", "fraction=99.0 is out of range")):
        with pytest.raises(ValueError, match=match):
            policy_spec(bad)
