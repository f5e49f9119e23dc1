"""PPO's critic targets and the pretraining's value targets agree at the horizon: v1 ends an
episode at its horizon as terminated, so PPO does not bootstrap there, and its lambda = 1
returns of whole episodes are the Monte-Carlo returns the pretraining fits
(:func:`agents.pretrain.discounted_returns`)."""

import gymnasium as gym
import numpy as np
import pytest

import tunnelgym  # noqa: F401

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from agents.pretrain import discounted_returns  # noqa: E402

HORIZON = 6


class RecordRewards(gym.Wrapper):
    """The env's own rewards, as it returned them (before PPO adds any bootstrap)."""

    def __init__(self, env):
        super().__init__(env)
        self.rewards: list[float] = []

    def step(self, action):
        out = self.env.step(action)
        self.rewards.append(float(out[1]))
        return out


@pytest.mark.parametrize("gamma", [0.9, 1.0])
def test_ppo_returns_of_whole_episodes_are_the_pretraining_targets(gamma):
    env = RecordRewards(gym.make("tunnelgym/TunnelMaintenanceSmall-v1", horizon_months=HORIZON))
    venv = DummyVecEnv([lambda: env])
    model = PPO("MlpPolicy", venv, n_steps=2 * HORIZON, batch_size=2 * HORIZON, n_epochs=1, gamma=gamma,
                gae_lambda=1.0, seed=0, device="cpu", policy_kwargs={"net_arch": [8]})
    model.learn(2 * HORIZON)
    buf = model.rollout_buffer
    rewards, starts = np.array(env.rewards[:2 * HORIZON]), buf.episode_starts[:, 0].astype(bool)
    np.testing.assert_allclose(buf.rewards[:, 0], rewards, rtol=1e-6)     # nothing added at the horizon
    assert starts.tolist() == [True] + [False] * (HORIZON - 1) + [True] + [False] * (HORIZON - 1)
    # the critic's own values differ from zero, so any bootstrap at the horizon would show
    assert np.abs(buf.values).max() > 1e-3
    np.testing.assert_allclose(buf.returns[:, 0], discounted_returns(rewards, starts, gamma), rtol=1e-5, atol=1e-5)
    venv.close()
