"""Behaviour cloning from a heuristic: returns, normalisation statistics, the cloned actions."""

import gymnasium as gym
import numpy as np
import pytest

import tunnelgym  # noqa: F401

pytest.importorskip("sb3_contrib")

from agents.heuristics import make_heuristic  # noqa: E402
from agents.pretrain import collect_demonstrations, discounted_returns, fill_normalization, pretrain  # noqa: E402
from agents.training import make_training_env, read_learning_curve, train  # noqa: E402

SMALL = "tunnelgym/TunnelMaintenanceSmall-v1"
KW = {"horizon_months": 12, "max_episode_steps": 12}


def test_discounted_returns_closed_form():
    r = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    start = np.array([True, False, False, True, False])
    g = discounted_returns(r, start, 0.5)
    np.testing.assert_allclose(g, [1 + 0.5 * 2 + 0.25 * 3, 2 + 0.5 * 3, 3, 4 + 0.5 * 5, 5])


def test_return_statistics_follow_vecnormalize_recurrence():
    from stable_baselines3.common.vec_env import VecNormalize

    class Demo:
        rewards = np.array([1.0, -2.0, 0.5, 3.0])
        episode_start = np.array([True, False, True, False])
        obs = np.arange(8.0).reshape(4, 2)

        def __len__(self):
            return 4

    venv = VecNormalize(make_training_env(SMALL, 1, 0, KW), norm_obs=False, gamma=0.9)
    c0 = venv.ret_rms.count
    fill_normalization(venv, Demo())
    running = np.array([1.0, 1.0 * 0.9 - 2.0, 0.5, 0.5 * 0.9 + 3.0])
    n = c0 + 4
    expected_mean = running.sum() / n  # prior mean 0 with weight c0
    assert venv.ret_rms.mean == pytest.approx(expected_mean, rel=1e-9)
    venv.close()


def test_cloned_policy_reproduces_the_heuristic():
    from sb3_contrib import MaskablePPO
    from stable_baselines3.common.vec_env import VecNormalize

    env = gym.make(SMALL, **KW)
    demos = collect_demonstrations(make_heuristic("threshold-maintenance", env), env, 8, seed=300)
    assert len(demos) == 96 and demos.episode_start.sum() == 8 and np.any(demos.actions[:, 1::2] > 0)
    venv = VecNormalize(make_training_env(SMALL, 1, 0, KW))
    model = MaskablePPO("MlpPolicy", venv, seed=0, policy_kwargs={"net_arch": [64, 64]})
    before = float(np.mean(model.predict(venv.normalize_obs(demos.obs), deterministic=True,
                                         action_masks=demos.masks)[0] == demos.actions))
    res = pretrain(model, demos, epochs=60, batch_size=32, seed=0)
    assert res["action_agreement"] >= 0.97 > before
    assert venv.obs_rms.count > 96  # statistics filled from the demonstrations
    venv.close()


def test_train_with_pretraining_evaluates_the_clone_first(tmp_path):
    hp = {"n_steps": 64, "batch_size": 64, "n_epochs": 1, "policy_kwargs": {"net_arch": [32, 32]}}
    r = train("maskable-ppo", SMALL, 128, 0, tmp_path / "run", n_envs=2, hyperparams=hp, env_kwargs=KW,
              eval_freq=1000, eval_episodes=2, progress=False, tensorboard=False, pretrain="threshold-maintenance",
              pretrain_episodes=4, pretrain_epochs=5)
    curve = read_learning_curve(r.run_dir)
    assert curve[0]["timesteps"] == 0.0 and curve[-1]["timesteps"] == 128.0
    import json

    cfg = json.loads((r.run_dir / "run.json").read_text())
    assert cfg["pretrain"]["policy"] == "threshold-maintenance" and cfg["pretrain_result"]["transitions"] == 48
    with pytest.raises(ValueError, match="neither a heuristic"):
        train("maskable-ppo", SMALL, 128, 0, tmp_path / "bad", n_envs=2, hyperparams=hp, env_kwargs=KW,
              pretrain="no-such-policy")
    assert not (tmp_path / "bad").exists()


def test_labelled_episodes_record_the_teacher_on_the_actors_states():
    env = gym.make(SMALL, **KW)
    teacher = make_heuristic("threshold-maintenance", env)
    actor = make_heuristic("do-nothing", env)
    played = collect_demonstrations(teacher, env, 2, seed=300, actor=actor)
    alone = collect_demonstrations(actor, env, 2, seed=300)
    # the states (and rewards) are the actor's, the actions the teacher's
    np.testing.assert_array_equal(played.obs, alone.obs)
    np.testing.assert_array_equal(played.rewards, alone.rewards)
    np.testing.assert_array_equal(alone.actions, 0)
    relabelled = np.array([teacher.predict(o, action_masks=m)[0] for o, m in zip(played.obs, played.masks)])
    np.testing.assert_array_equal(played.actions, relabelled)
    assert np.any(played.actions[:, 1::2] > 0)


def test_dagger_rounds_aggregate_the_clones_episodes():
    from sb3_contrib import MaskablePPO
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.pretrain import dagger
    from agents.training import _LivePolicy

    env = gym.make(SMALL, **KW)
    venv = VecNormalize(make_training_env(SMALL, 1, 0, KW))
    model = MaskablePPO("MlpPolicy", venv, seed=0, policy_kwargs={"net_arch": [32, 32]})
    teacher = make_heuristic("threshold-maintenance", env)
    actors = []

    def make_actor():
        actors.append(_LivePolicy(model, venv, "clone"))
        return actors[-1]

    res = dagger(model, teacher, env, 3, 300, rounds=2, epochs=3, make_actor=make_actor)
    # 3 teacher episodes + 2 rounds x 3 clone episodes of at most 12 months (a safety incident ends one)
    assert res["rounds"] == 2 and 3 * 12 < res["transitions"] <= 3 * 3 * 12 and len(res["clone_cost_per_round"]) == 2
    assert len(actors) == 2 and all(c > 0 for c in res["clone_cost_per_round"])
    # each round's actor sees the statistics refitted so far, not those of the untrained model
    assert not np.array_equal(actors[0]._mean, np.zeros_like(actors[0]._mean))
    with pytest.raises(ValueError, match="make_actor=None is invalid"):
        dagger(model, teacher, env, 1, 300, rounds=1)
    with pytest.raises(ValueError, match="rounds=-1 is invalid"):
        dagger(model, teacher, env, 1, 300, rounds=-1)
    venv.close()
