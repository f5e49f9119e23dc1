"""The environments under gymnasium.vector (sync, async) and SB3's DummyVecEnv / SubprocVecEnv."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import tunnelgym  # noqa: F401

# the "module:id" form imports tunnelgym (and so registers the ids) in spawned workers too
SMALL = "tunnelgym:tunnelgym/TunnelMaintenanceSmall-v1"


def _single_rollout(seed, actions):
    env = gym.make(SMALL)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, *_ = env.step(a)
        out.append(obs)
    return np.asarray(out)


@pytest.mark.parametrize("kind", ["sync", "async"])
def test_gymnasium_vector_envs(kind):
    n = 2
    rng = np.random.default_rng(0)
    space = gym.make(SMALL).action_space
    actions = [np.stack([np.zeros(space.shape, np.int64), rng.integers(0, space.nvec)]) for _ in range(3)]
    actions = [np.stack([a[0], np.minimum(a[1], [3, 0] * 4)]) for a in actions]  # speeds only
    if kind == "sync":
        venv = gym.vector.SyncVectorEnv([lambda: gym.make(SMALL) for _ in range(n)])
    else:
        venv = gym.vector.AsyncVectorEnv([lambda: gym.make(SMALL) for _ in range(n)],
                                         context="spawn")
    try:
        obs, _ = venv.reset(seed=[11, 12])
        traj = [obs]
        for a in actions:
            obs, r, term, trunc, info = venv.step(a)
            assert r.shape == (n,)
            traj.append(obs)
        traj = np.asarray(traj)
    finally:
        venv.close()
    for k, seed in enumerate((11, 12)):
        ref = _single_rollout(seed, [a[k] for a in actions])
        np.testing.assert_array_equal(traj[:, k], ref)


@pytest.mark.parametrize("kind", ["dummy", "subproc"])
def test_sb3_vec_envs(kind):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    cls = DummyVecEnv if kind == "dummy" else SubprocVecEnv
    kw = {} if kind == "dummy" else {"vec_env_kwargs": {"start_method": "spawn"}}
    venv = make_vec_env(SMALL, n_envs=2, seed=3, vec_env_cls=cls, **kw)
    try:
        obs = venv.reset()
        assert obs.shape == (2, venv.observation_space.shape[0])
        for _ in range(3):
            obs, r, done, infos = venv.step(np.stack([venv.action_space.sample() * 0 for _ in range(2)]))
            assert np.all(np.isfinite(obs)) and r.shape == (2,)
        masks = venv.env_method("action_masks")
        assert len(masks) == 2 and masks[0].shape == (4 * 7,)
    finally:
        venv.close()
