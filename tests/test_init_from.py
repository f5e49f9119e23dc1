"""train(init_from=...): a run starts from a saved policy's weights (curriculum Small -> standard)."""

import json

import pytest

pytest.importorskip("sb3_contrib")
pytest.importorskip("safetensors")

import torch  # noqa: E402

from agents.policy_io import load_policy  # noqa: E402
from agents.training import train  # noqa: E402

SMALL = "tunnelgym/TunnelMaintenanceSmall-v1"
STANDARD = "tunnelgym/TunnelMaintenance-v1"
KW = {"horizon_months": 6, "max_episode_steps": 6}
SECTIONS = {"policy": "SectionPolicy", "n_steps": 12, "batch_size": 12, "n_epochs": 1,
            "policy_kwargs": {"net_arch": {"pi": [8], "vf": [8]}, "activation_fn": "tanh"},
            "normalize": {"norm_obs": False, "norm_reward": True}}
RUN = dict(n_envs=2, env_kwargs=KW, eval_freq=0, eval_episodes=1, progress=False, tensorboard=False,
           torch_threads=1)


def test_a_section_policy_from_the_small_env_starts_a_standard_run(tmp_path):
    small = train("maskable-ppo", SMALL, 24, 0, tmp_path / "small", hyperparams=SECTIONS, **RUN)
    saved = load_policy(small.policy_path).policy.state_dict()
    big = train("maskable-ppo", STANDARD, 24, 1, tmp_path / "std", hyperparams=dict(SECTIONS, n_epochs=1),
                init_from=small.policy_path, **dict(RUN, eval_freq=0))
    cfg = json.loads((tmp_path / "std" / "run.json").read_text())
    assert cfg["init_from"] == str(small.policy_path)
    assert cfg["init_from_result"]["env_id"] == SMALL
    assert cfg["init_from_result"]["tensors"] == len(saved)
    after = load_policy(big.policy_path).policy.state_dict()
    assert after.keys() == saved.keys()
    changed = [k for k in saved if not torch.equal(saved[k], after[k])]
    assert changed  # it trained on from there
    assert all(saved[k].shape == after[k].shape for k in saved)
    small_meta = load_policy(small.policy_path).meta
    lineage = load_policy(big.policy_path).meta["training"]["init_from"]
    assert lineage == {"name": small_meta.get("name", "policy"), "weights_sha256": small_meta["weights_sha256"],
                       "env_id": SMALL, "training": small_meta["training"]}
    assert "init_from" not in small_meta["training"]          # a run from scratch records none


def test_a_resumed_run_keeps_its_start(tmp_path):
    """--resume of a run started --init-from: the saved policy still names where it started."""
    small = train("maskable-ppo", SMALL, 24, 0, tmp_path / "small", hyperparams=SECTIONS, **RUN)
    kw = dict(RUN, checkpoint_freq=24)
    train("maskable-ppo", STANDARD, 24, 1, tmp_path / "std", hyperparams=SECTIONS, init_from=small.policy_path, **kw)
    more = train("maskable-ppo", STANDARD, 48, 1, tmp_path / "std", hyperparams=SECTIONS, init_from=small.policy_path,
                 resume=True, **kw)
    meta = load_policy(more.policy_path).meta
    assert meta["training"]["timesteps"] == 48
    assert meta["training"]["init_from"]["weights_sha256"] == load_policy(small.policy_path).meta["weights_sha256"]


def test_loaded_weights_are_the_saved_ones(tmp_path, monkeypatch):
    import agents.training as training

    small = train("maskable-ppo", SMALL, 24, 0, tmp_path / "a", hyperparams=SECTIONS, **RUN)
    seen = {}
    original = training.init_weights_from

    def spy(model, path):
        out = original(model, path)
        seen.update({k: v.clone() for k, v in model.policy.state_dict().items()})
        return out

    monkeypatch.setattr(training, "init_weights_from", spy)
    train("maskable-ppo", STANDARD, 24, 1, tmp_path / "b", hyperparams=SECTIONS, init_from=small.policy_path, **RUN)
    saved = load_policy(small.policy_path).policy.state_dict()
    assert all(torch.equal(seen[k], saved[k]) for k in saved)


def test_observation_statistics_come_with_the_weights(tmp_path, monkeypatch):
    import numpy as np

    import agents.training as training

    mlp = {"n_steps": 12, "batch_size": 12, "n_epochs": 1, "policy_kwargs": {"net_arch": [8]}}
    flat = train("maskable-ppo", SMALL, 48, 0, tmp_path / "a", hyperparams=mlp, **RUN)
    seen = {}
    original = training.init_weights_from

    def spy(model, path):
        out = original(model, path)
        seen["mean"] = model.get_vec_normalize_env().obs_rms.mean.copy()
        return out

    monkeypatch.setattr(training, "init_weights_from", spy)
    train("maskable-ppo", SMALL, 24, 1, tmp_path / "b", hyperparams=mlp, init_from=flat.policy_path, **RUN)
    want = np.asarray(json.loads(flat.policy_path.read_text())["normalization"]["mean"])
    assert np.any(want != 0) and np.array_equal(seen["mean"], want)


def test_mismatches_are_refused_by_name(tmp_path):
    small = train("maskable-ppo", SMALL, 24, 0, tmp_path / "a", hyperparams=SECTIONS, **RUN)
    with pytest.raises(ValueError, match="the run trains ppo / sections"):
        train("ppo", SMALL, 24, 0, tmp_path / "b", hyperparams=SECTIONS, init_from=small.policy_path, **RUN)
    mlp = {"n_steps": 12, "batch_size": 12, "n_epochs": 1, "policy_kwargs": {"net_arch": [8]}}
    with pytest.raises(ValueError, match="maskable-ppo / sections, the run trains maskable-ppo / mlp"):
        train("maskable-ppo", SMALL, 24, 0, tmp_path / "c", hyperparams=mlp, init_from=small.policy_path, **RUN)
    wide = dict(SECTIONS, policy_kwargs={"net_arch": {"pi": [16], "vf": [8]}})
    with pytest.raises(ValueError, match="train with the saved policy's net_arch"):
        train("maskable-ppo", SMALL, 24, 0, tmp_path / "d", hyperparams=wide, init_from=small.policy_path, **RUN)
    flat = train("maskable-ppo", SMALL, 24, 0, tmp_path / "e", hyperparams=mlp, **RUN)  # normalises obs
    with pytest.raises(ValueError, match="only a SectionPolicy carries over"):
        train("maskable-ppo", STANDARD, 24, 0, tmp_path / "f", hyperparams=mlp, init_from=flat.policy_path, **RUN)
    raw = dict(mlp, normalize={"norm_obs": False, "norm_reward": True})
    with pytest.raises(ValueError, match="trained with observation normalisation, the run does not use it"):
        train("maskable-ppo", SMALL, 24, 0, tmp_path / "f2", hyperparams=raw, init_from=flat.policy_path, **RUN)
    with pytest.raises(ValueError, match="exclusive"):
        train("maskable-ppo", SMALL, 24, 0, tmp_path / "g", hyperparams=SECTIONS, init_from=small.policy_path,
              pretrain="practice-rules", **RUN)
    with pytest.raises(ValueError, match="is not a saved policy file"):
        train("maskable-ppo", SMALL, 24, 0, tmp_path / "h", hyperparams=SECTIONS, init_from=tmp_path / "none.json",
              **RUN)
