"""Saved policies: safetensors + JSON round trip to identical actions; tampered files refused."""

import json

import gymnasium as gym
import numpy as np
import pytest

import tunnelgym  # noqa: F401

pytest.importorskip("sb3_contrib")
pytest.importorskip("safetensors")

from agents.policy_io import PolicyFileError, load_policy, policy_paths, save_policy  # noqa: E402
from agents.training import make_training_env  # noqa: E402

SMALL = "tunnelgym/TunnelMaintenanceSmall-v1"
KW = {"horizon_months": 6, "max_episode_steps": 6}


def _model(algo, tmp_path, steps=0):
    from sb3_contrib import MaskablePPO
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    venv = VecNormalize(make_training_env(SMALL, 2, 3, KW), norm_obs=True, norm_reward=True)
    cls = MaskablePPO if algo == "maskable-ppo" else PPO
    model = cls("MlpPolicy", venv, n_steps=16, batch_size=16, n_epochs=1, seed=1,
                policy_kwargs={"net_arch": [16, 8]})
    venv.reset()
    for _ in range(12):  # move the running statistics away from their initial (0, 1)
        venv.step(np.array([venv.action_space.sample() for _ in range(2)]))
    if steps:
        model.learn(steps)
    return model, venv


def _observations(n=25, seed=0):
    env = gym.make(SMALL, **KW)
    obs, masks = [], []
    o, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(n):
        obs.append(o)
        masks.append(env.unwrapped.action_masks())
        o, _, term, trunc, _ = env.step(rng.integers(0, env.action_space.nvec))
        if term or trunc:
            o, _ = env.reset(seed=int(rng.integers(1000)))
    env.close()
    return np.array(obs), np.array(masks)


@pytest.mark.parametrize("algo", ["maskable-ppo", "ppo"])
def test_reload_gives_identical_actions(tmp_path, algo):
    model, venv = _model(algo, tmp_path)
    path = save_policy(model, tmp_path / "p", SMALL, KW, venv, hyperparameters={"n_steps": 16})
    assert path == tmp_path / "p.json" and (tmp_path / "p.safetensors").is_file()
    loaded = load_policy(tmp_path / "p.json", env=gym.make(SMALL, **KW))
    obs, masks = _observations()
    norm = venv.normalize_obs(obs)
    assert np.allclose(loaded.normalize(obs), norm, atol=1e-6)
    if algo == "maskable-ppo":
        a_ref, _ = model.predict(norm, deterministic=True, action_masks=masks)
        a_new, _ = loaded.predict(obs, deterministic=True, action_masks=masks)
    else:
        a_ref, _ = model.predict(norm, deterministic=True)
        a_new, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a_new, a_ref)
    # the distributions agree too, not only their modes
    import torch
    with torch.no_grad():
        t_ref = model.policy.obs_to_tensor(norm)[0]
        t_new = loaded.policy.obs_to_tensor(loaded.normalize(obs))[0]
        def logits_and_value(pol, t):
            latent = pol.mlp_extractor.forward_actor(pol.pi_features_extractor(t))
            return pol.action_net(latent).numpy(), pol.predict_values(t).numpy()

        l_ref, v_ref = logits_and_value(model.policy, t_ref)
        l_new, v_new = logits_and_value(loaded.policy, t_new)
    np.testing.assert_allclose(l_new, l_ref, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(v_new, v_ref, rtol=1e-5, atol=1e-6)
    # single observations too (SB3 predict handles the unbatched shape)
    a1, _ = loaded.predict(obs[0], action_masks=masks[0])
    assert a1.shape == (8,)
    meta = json.loads(path.read_text())
    assert meta["algo"] == algo and meta["env_id"] == SMALL and meta["net_arch"] == [16, 8]
    assert meta["normalization"]["count"] > 12


def test_masked_policy_respects_masks(tmp_path):
    model, venv = _model("maskable-ppo", tmp_path)
    save_policy(model, tmp_path / "p", SMALL, KW, venv)
    loaded = load_policy(tmp_path / "p")
    obs, masks = _observations(10)
    masks[:, :] = True
    # forbid grouting (works choice 2) and shimming everywhere: only "none" may come out
    n, L = 4, masks.shape[1] // 4 - 3
    for s in range(n):
        masks[:, s * (L + 3) + L + 1:s * (L + 3) + L + 3] = False
    a, _ = loaded.predict(obs, deterministic=False, action_masks=masks)
    assert np.all(a[:, 1::2] == 0)


def test_tampered_weights_are_refused(tmp_path):
    model, venv = _model("maskable-ppo", tmp_path)
    save_policy(model, tmp_path / "p", SMALL, KW, venv)
    w = tmp_path / "p.safetensors"
    data = bytearray(w.read_bytes())
    data[-5] ^= 0x01
    w.write_bytes(bytes(data))
    with pytest.raises(PolicyFileError, match="SHA-256"):
        load_policy(tmp_path / "p.json")


def test_edited_json_is_refused(tmp_path):
    model, venv = _model("maskable-ppo", tmp_path)
    path = save_policy(model, tmp_path / "p", SMALL, KW, venv)
    meta = json.loads(path.read_text())
    for key, value, message in [("net_arch", [16, 16], "has shape"), ("format", "pickle", "format"),
                                ("activation", "os.system", "activation"), ("algo", "dqn", "algo"),
                                ("weights_file", "../p.safetensors", "beside the JSON")]:
        bad = dict(meta, **{key: value})
        (tmp_path / "q.json").write_text(json.dumps(bad))
        (tmp_path / "q.safetensors").write_bytes((tmp_path / "p.safetensors").read_bytes())
        if key != "weights_file":
            bad["weights_file"] = "q.safetensors"
            (tmp_path / "q.json").write_text(json.dumps(bad))
        with pytest.raises(PolicyFileError, match=message):
            load_policy(tmp_path / "q.json")
    del meta["tensors"]
    (tmp_path / "r.json").write_text(json.dumps(meta))
    with pytest.raises(PolicyFileError, match="lacks the fields"):
        load_policy(tmp_path / "r.json")
    (tmp_path / "s.json").write_text("{not json")
    with pytest.raises(PolicyFileError, match="not valid JSON"):
        load_policy(tmp_path / "s.json")


def test_mismatched_env_and_missing_files_are_refused(tmp_path):
    model, venv = _model("maskable-ppo", tmp_path)
    save_policy(model, tmp_path / "p", SMALL, KW, venv)
    with pytest.raises(PolicyFileError, match="trained for observation shape"):
        load_policy(tmp_path / "p.json", env=gym.make("tunnelgym/TunnelMaintenance-v1"))
    with pytest.raises(PolicyFileError, match="does not exist"):
        load_policy(tmp_path / "nothing.json")
    (tmp_path / "p.safetensors").unlink()
    with pytest.raises(PolicyFileError, match="does not exist"):
        load_policy(tmp_path / "p.json")


def test_policy_paths():
    assert policy_paths("a/b") == policy_paths("a/b.json") == policy_paths("a/b.safetensors")
    j, w = policy_paths("a/b.json")
    assert j.name == "b.json" and w.name == "b.safetensors"


def test_copy_policy_keeps_weights_and_checks(tmp_path):
    from agents.policy_io import copy_policy

    model, venv = _model("maskable-ppo", tmp_path)
    save_policy(model, tmp_path / "run" / "policy", SMALL, KW, venv)
    new = copy_policy(tmp_path / "run" / "policy.json", tmp_path / "ship" / "small", name="shipped")
    a, b = load_policy(tmp_path / "run" / "policy.json"), load_policy(new)
    assert b.name == "shipped" and json.loads(new.read_text())["weights_file"] == "small.safetensors"
    obs, masks = _observations(5)
    np.testing.assert_array_equal(a.predict(obs, action_masks=masks)[0], b.predict(obs, action_masks=masks)[0])
    w = tmp_path / "run" / "policy.safetensors"
    w.write_bytes(w.read_bytes()[:-1] + b"x")
    with pytest.raises(PolicyFileError, match="SHA-256"):
        copy_policy(tmp_path / "run" / "policy.json", tmp_path / "ship" / "other")
