"""PPO-Lagrangian: the penalised reward, the multiplier's update, its curve, resume."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("sb3_contrib")

import tunnelgym  # noqa: F401
from agents.lagrangian import STATE_FILE, LagrangianCallback, LagrangianReward, lagrangian_config
from agents.training import read_learning_curve, train

SMALL = "tunnelgym/TunnelMaintenanceSmall-v1"
#: incidents in most months (Q/P limit 0.105), short episodes
KW = {"horizon_months": 6, "scenario": {"safety": {"derailment_coefficient_limit": 0.105}}}
HP = {"policy": "MlpPolicy", "n_steps": 12, "batch_size": 24, "n_epochs": 1, "normalize": True,
      "policy_kwargs": {"net_arch": [16]}}


def test_the_wrapper_subtracts_the_multiplier_times_the_incidents():
    plain = gym.make(SMALL, **KW)
    wrapped = LagrangianReward(gym.make(SMALL, **KW), multiplier=0.7)
    plain.reset(seed=0)
    wrapped.reset(seed=0)
    a = np.zeros(8, np.int64)
    seen = 0
    for _ in range(6):
        _, r, _, _, info = plain.step(a)
        _, rw, _, _, info_w = wrapped.step(a)
        assert info["cost"] == info_w["cost"]
        assert rw == pytest.approx(r - 0.7 * info["cost"], rel=1e-12, abs=1e-12)
        seen += info["cost"]
    assert seen > 0
    wrapped.set_lagrange_multiplier(0.0)


def test_the_multiplier_follows_the_constraint_violation():
    class VecStub:
        num_envs = 2

        def __init__(self):
            self.set = []

        def env_method(self, name, value):
            self.set.append((name, value))

    class ModelStub:
        num_timesteps = 0
        logger = type("Logger", (), {"record": lambda *a, **k: None})()

        def __init__(self, env):
            self.env = env

        def get_env(self):
            return self.env

    cb = LagrangianCallback(cost_limit=1.0, multiplier_lr=0.5, initial_multiplier=0.2)
    stub = VecStub()
    cb.model = ModelStub(stub)
    cb._on_training_start()
    # env 0 finishes an episode with 3 incidents, env 1 one with 0: mean 1.5, violation 0.5
    for infos, dones in (([{"cost": 2.0}, {"cost": 0.0}], [False, False]),
                         ([{"cost": 1.0}, {"cost": 0.0}], [True, True])):
        cb.locals = {"infos": infos, "dones": np.array(dones)}
        cb._on_step()
    cb._on_rollout_end()
    assert cb.last_episode_cost == 1.5
    assert cb.multiplier == pytest.approx(0.2 + 0.5 * (1.5 - 1.0))
    assert stub.set[-1] == ("set_lagrange_multiplier", cb.multiplier)
    # under the budget the multiplier falls, never below 0
    cb.locals = {"infos": [{"cost": 0.0}, {"cost": 0.0}], "dones": np.array([True, True])}
    cb._on_step()
    cb._on_rollout_end()
    assert cb.multiplier == pytest.approx(max(0.0, 0.45 + 0.5 * (0.0 - 1.0)))


@pytest.mark.parametrize("value,match", [
    ({"cost_limit": -1}, "cost_limit=-1 is invalid"),
    ({"cost_limit": 1, "lr": 2}, r"unknown key\(s\) \['lr'\]"),
    ("x", "must be a mapping"),
    ({}, "cost_limit=None is invalid"),
])
def test_bad_lagrangian_blocks_are_refused(value, match):
    with pytest.raises(ValueError, match=match):
        lagrangian_config(value)


def test_training_learns_the_multiplier_logs_it_and_resumes_with_it(tmp_path):
    hp = {**HP, "lagrangian": {"cost_limit": 0.0, "multiplier_lr": 0.1}}
    kw = dict(n_envs=2, hyperparams=hp, env_kwargs=KW, eval_freq=48, eval_episodes=1, checkpoint_freq=48,
              progress=False, tensorboard=False, torch_threads=1)
    r = train("maskable-ppo", SMALL, 96, 0, tmp_path / "run", **kw)
    state = json.loads((tmp_path / "run" / STATE_FILE).read_text())
    assert len(state["history"]) == 4 and state["multiplier"] > 0          # a rollout of 24 steps: 4 updates
    lam = [h["multiplier"] for h in state["history"]]
    assert all(b >= a for a, b in zip(lam, lam[1:]))                        # every episode breaks a budget of 0
    curve = read_learning_curve(r.run_dir)
    assert all(np.isfinite(row["lagrange_multiplier"]) for row in curve)
    meta = json.loads(r.policy_path.read_text())
    assert meta["training"]["lagrangian"]["multiplier"] == state["multiplier"]
    r2 = train("maskable-ppo", SMALL, 144, 0, tmp_path / "run", resume=True, **kw)
    state2 = json.loads((tmp_path / "run" / STATE_FILE).read_text())
    assert state2["history"][:4] == state["history"] and len(state2["history"]) == 6
    assert r2.timesteps == 144


def test_cli_lagrangian_needs_its_budget(tmp_path, capsys):
    from tunnelgym.cli import main

    base = ["train", "--env", SMALL, "--timesteps", "24", "--out", str(tmp_path / "x"), "--no-progress"]
    assert main(base + ["--algo", "ppo-lagrangian"]) == 2
    assert "needs --cost-limit" in capsys.readouterr().err
    assert main(base + ["--algo", "ppo", "--cost-limit", "1"]) == 2
    assert "--cost-limit is for --algo ppo-lagrangian" in capsys.readouterr().err
