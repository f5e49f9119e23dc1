"""Per-section shared-weight policies: inputs, logit order, size independent of the line, save/load, training."""

import json

import gymnasium as gym
import numpy as np
import pytest

import tunnelgym  # noqa: F401

pytest.importorskip("sb3_contrib")
pytest.importorskip("safetensors")

import torch  # noqa: E402

from agents.architectures import policy_class  # noqa: E402
from agents.policy_io import PolicyFileError, load_policy, save_policy  # noqa: E402
from agents.section_policy import (  # noqa: E402
    MaskableSectionActorCriticPolicy,
    SectionActorCriticPolicy,
    section_layout,
)
from agents.training import make_training_env, train  # noqa: E402
from tunnelgym.env import FEATURES  # noqa: E402

SMALL = "tunnelgym/TunnelMaintenanceSmall-v1"
STANDARD = "tunnelgym/TunnelMaintenance-v1"
KW = {"horizon_months": 6, "max_episode_steps": 6}
ARCH = {"net_arch": {"pi": [16, 16], "vf": [16]}}


def _policy(env_id, cls=MaskableSectionActorCriticPolicy):
    env = gym.make(env_id, **KW)
    return cls(env.observation_space, env.action_space, lambda _: 1e-3, **ARCH), env


def test_layout_of_every_env_and_refusals():
    for env_id, n in ((SMALL, 4), (STANDARD, 12)):
        env = gym.make(env_id, **KW)
        assert section_layout(env.observation_space.shape[0], env.action_space.nvec) == (n, len(FEATURES), 7)
    with pytest.raises(ValueError, match="same choices"):
        section_layout(19, [4, 3, 3, 3])
    with pytest.raises(ValueError, match=r"repeated per section"):
        section_layout(10, [4, 3, 4])
    with pytest.raises(ValueError, match="n_sections x features"):
        section_layout(20, [4, 3, 4, 3])
    with pytest.raises(ValueError, match="architecture='cnn'"):
        policy_class("ppo", "cnn")


def test_section_inputs_are_what_the_docstring_says():
    pol, env = _policy(SMALL)
    n, f = 4, len(FEATURES)
    rng = np.random.default_rng(0)
    obs = rng.uniform(0, 1, (3, n * f + 1)).astype(np.float32)
    with torch.no_grad():
        x = pol.mlp_extractor.section_inputs(torch.as_tensor(obs)).numpy()
    table = obs[:, :n * f].reshape(3, n, f)
    i = 2
    np.testing.assert_array_equal(x[:, i, :f], table[:, i])
    np.testing.assert_array_equal(x[:, i, f:2 * f], table[:, i - 1])
    np.testing.assert_array_equal(x[:, i, 2 * f:3 * f], table[:, i + 1])
    np.testing.assert_array_equal(x[:, 0, f:2 * f], 0.0)  # no left neighbour at the start
    np.testing.assert_array_equal(x[:, n - 1, 2 * f:3 * f], 0.0)  # nor a right one at the end
    np.testing.assert_allclose(x[:, i, 3 * f:4 * f], table.mean(axis=1), rtol=1e-6)
    np.testing.assert_array_equal(x[:, i, 4 * f:5 * f], table.max(axis=1))
    rank = (table > table[:, i:i + 1]).mean(axis=1)
    np.testing.assert_allclose(x[:, i, 5 * f:6 * f], rank)
    np.testing.assert_allclose(x[:, i, 6 * f], i / (n - 1))
    np.testing.assert_array_equal(x[:, i, 6 * f + 1], obs[:, -1])


def test_logits_follow_the_multidiscrete_order_with_one_shared_head():
    pol, env = _policy(STANDARD)
    obs = np.stack([env.reset(seed=s)[0] for s in range(3)])
    with torch.no_grad():
        t = torch.as_tensor(obs)
        logits = pol.action_net(pol.mlp_extractor.forward_actor(t)).numpy()
        x = pol.mlp_extractor.section_inputs(t)
        per_section = pol.action_net.linear(pol.mlp_extractor.policy_net(x)).numpy()
    n = 12
    assert logits.shape == (3, int(env.action_space.nvec.sum()))
    # section k's 4 speed + 3 works logits sit at 7k..7k+6, as MultiDiscrete [4, 3] * n splits them
    np.testing.assert_allclose(logits.reshape(3, n, 7), per_section, rtol=1e-6, atol=1e-7)


def test_weights_do_not_grow_with_the_number_of_sections():
    small, _ = _policy(SMALL)
    standard, _ = _policy(STANDARD)
    shapes = {k: tuple(v.shape) for k, v in small.state_dict().items()}
    assert shapes == {k: tuple(v.shape) for k, v in standard.state_dict().items()}
    # a flat MLP of the same widths has more weights on the larger line
    env = gym.make(STANDARD, **KW)
    flat = policy_class("maskable-ppo", "mlp")(env.observation_space, env.action_space, lambda _: 1e-3,
                                               net_arch=[16, 16])
    assert sum(p.numel() for p in flat.parameters()) > sum(p.numel() for p in standard.parameters())


@pytest.mark.parametrize("algo", ["maskable-ppo", "ppo"])
def test_save_and_reload_gives_identical_actions(tmp_path, algo):
    from sb3_contrib import MaskablePPO
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    venv = VecNormalize(make_training_env(SMALL, 2, 3, KW), norm_obs=False, norm_reward=True)
    cls = MaskablePPO if algo == "maskable-ppo" else PPO
    model = cls(policy_class(algo), venv, n_steps=16, batch_size=16, n_epochs=1, seed=1, policy_kwargs=ARCH)
    model.learn(32)
    path = save_policy(model, tmp_path / "p", SMALL, KW, venv)
    meta = json.loads(path.read_text())
    assert meta["architecture"] == "sections" and meta["normalization"] is None
    loaded = load_policy(path, env=gym.make(SMALL, **KW))
    want = MaskableSectionActorCriticPolicy if algo == "maskable-ppo" else SectionActorCriticPolicy
    assert isinstance(loaded.policy, want)
    env = gym.make(SMALL, **KW)
    obs, masks = [], []
    o, _ = env.reset(seed=5)
    for _ in range(6):
        obs.append(o)
        masks.append(env.unwrapped.action_masks())
        o, *_ = env.step(env.action_space.sample())
    obs, masks = np.array(obs), np.array(masks)
    kw = {"action_masks": masks} if algo == "maskable-ppo" else {}
    np.testing.assert_array_equal(loaded.predict(obs, **kw)[0], model.predict(obs, deterministic=True, **kw)[0])
    # an architecture the loader does not know is refused, not guessed
    meta["architecture"] = "transformer"
    path.write_text(json.dumps(meta))
    with pytest.raises(PolicyFileError, match="architecture='transformer'"):
        load_policy(path)


def test_training_with_the_section_policy(tmp_path):
    hp = {"policy": "SectionPolicy", "n_steps": 50, "batch_size": 50, "n_epochs": 1,
          "policy_kwargs": {"net_arch": {"pi": [16], "vf": [16]}, "activation_fn": "tanh"},
          "normalize": {"norm_obs": False, "norm_reward": True}}
    r = train("maskable-ppo", SMALL, 200, 0, tmp_path / "run", n_envs=2, hyperparams=hp,
              env_kwargs={"horizon_months": 12, "max_episode_steps": 12}, eval_freq=0, eval_episodes=1,
              progress=False, tensorboard=False, torch_threads=1)
    assert r.timesteps == 200
    assert isinstance(load_policy(r.policy_path).policy, MaskableSectionActorCriticPolicy)
    with pytest.raises(ValueError, match="policy='CnnPolicy' is invalid"):
        train("maskable-ppo", SMALL, 200, 0, tmp_path / "run2", hyperparams=dict(hp, policy="CnnPolicy"),
              progress=False, tensorboard=False)


def test_shipped_section_hyperparameters_build_a_policy_for_every_id():
    from pathlib import Path

    from agents.training import load_hyperparameters

    path = Path(__file__).resolve().parents[1] / "agents" / "hyperparams" / "maskable-ppo-sections.yml"
    for env_id in tunnelgym.ENV_IDS:
        hp = load_hyperparameters("maskable-ppo", env_id, path)
        assert hp["policy"] == "SectionPolicy" and hp["normalize"]["norm_obs"] is False
        assert hp["n_steps"] * hp["n_envs"] % hp["batch_size"] == 0
        env = gym.make(env_id, **KW)
        pol = MaskableSectionActorCriticPolicy(env.observation_space, env.action_space, lambda _: 1e-4,
                                               net_arch=hp["policy_kwargs"]["net_arch"])
        assert pol.action_net.linear.out_features == 7
