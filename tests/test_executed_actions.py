"""Rollouts store the action the env carried out: buffer actions = info["action_executed"], and
their log-probabilities are the executed actions' under the sampling policy."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("sb3_contrib")

import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

import tunnelgym  # noqa: F401
from agents.executed_actions import ExecutedActionCallback
from agents.training import make_training_env

SMALL = "tunnelgym/TunnelMaintenanceSmall-v1"
#: capacity 1 and an untrained policy: most steps ask for more works than the env carries out
KW = {"horizon_months": 12, "scenario": {"works": {"capacity_per_month": 1}}}


class _Record(BaseCallback):
    """Keeps every step's sampled actions (before the replacement: runs first) and infos."""

    def __init__(self) -> None:
        super().__init__()
        self.sampled, self.infos = [], []

    def _on_step(self) -> bool:
        self.sampled.append(self.locals["actions"].copy())
        self.infos.append([dict(i) for i in self.locals["infos"]])
        return True


def _rollout(algo: str, replace: bool):
    from sb3_contrib import MaskablePPO
    from stable_baselines3 import PPO

    venv = make_training_env(SMALL, 2, 0, KW)
    cls = MaskablePPO if algo == "maskable-ppo" else PPO
    model = cls("MlpPolicy", venv, n_steps=24, batch_size=24, n_epochs=1, seed=0, verbose=0)
    rec, ex = _Record(), ExecutedActionCallback()
    cb = CallbackList([rec, ex] if replace else [rec])
    _, cb = model._setup_learn(48, cb)
    model.collect_rollouts(model.env, cb, model.rollout_buffer, n_rollout_steps=model.n_steps)
    venv.close()
    return model, rec, ex


@pytest.mark.parametrize("algo", ["maskable-ppo", "ppo"])
def test_buffer_holds_the_executed_actions_and_their_log_probs(algo):
    model, rec, ex = _rollout(algo, replace=True)
    buf = model.rollout_buffer
    executed = np.array([[i["action_executed"] for i in step] for step in rec.infos])   # (steps, envs, 2n)
    sampled = np.array(rec.sampled)
    differs = np.any(executed != sampled, axis=2)
    assert differs.mean() > 0.3                         # the check has teeth: many overrides
    assert ex.replaced == int(differs.sum()) and ex.steps == differs.size
    np.testing.assert_array_equal(buf.actions.reshape(executed.shape), executed)
    # the stored log-probabilities are those of the stored actions under the sampling policy
    obs = th.as_tensor(buf.observations.reshape(-1, buf.observations.shape[-1]))
    act = th.as_tensor(buf.actions.reshape(-1, buf.actions.shape[-1]))
    kw = {"action_masks": buf.action_masks.reshape(act.shape[0], -1)} if algo == "maskable-ppo" else {}
    with th.no_grad():
        _, logp, _ = model.policy.evaluate_actions(obs, act, **kw)
    np.testing.assert_allclose(buf.log_probs.reshape(-1), logp.numpy(), rtol=1e-5, atol=1e-5)


def test_without_the_callback_the_buffer_keeps_the_sampled_actions():
    model, rec, _ = _rollout("maskable-ppo", replace=False)
    sampled = np.array(rec.sampled)
    np.testing.assert_array_equal(model.rollout_buffer.actions.reshape(sampled.shape), sampled)


def test_an_info_without_the_executed_action_is_an_error():
    cb = ExecutedActionCallback()
    cb.locals = {"infos": [{}], "actions": np.zeros((1, 8), np.int64)}
    with pytest.raises(KeyError, match="action_executed"):
        cb._on_step()
