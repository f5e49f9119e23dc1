"""PPO-Lagrangian: the maintenance cost minimised under a budget of incidents per episode.

The constrained problem  min_pi E[cost]  subject to  J_c(pi) = E[sum_t c_t] <= C,  with c_t the
incidents of step t (``info["cost"]``) and C the budget (``cost_limit``, incidents per episode),
is solved through its Lagrangian: PPO maximises the reward r_t - lambda c_t (in the env's reward
unit), and after every rollout the multiplier follows the constraint's violation by projected
gradient ascent on the episodes the rollout finished,

    lambda <- max(0, lambda + lr_lambda (mean J_c - C)).

:class:`LagrangianReward` (a gymnasium wrapper inside each training env, under VecNormalize, so
the penalised reward is what is normalised) subtracts lambda c_t; :class:`LagrangianCallback`
updates lambda, sets it in every env (``env_method``), logs ``train/lagrange_multiplier`` and
``train/episode_cost``, and keeps it in ``lagrangian.json`` of the run directory (written
atomically every rollout) so that ``--resume`` continues with the multiplier it stopped at.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from solver.atomic_io import atomic_write_text

STATE_FILE = "lagrangian.json"
COST_KEY = "cost"


def lagrangian_config(value: Any) -> dict[str, float] | None:
    """The checked ``lagrangian`` hyperparameter block: ``{cost_limit, multiplier_lr,
    initial_multiplier}`` (incidents per episode, reward units per incident per (incident per
    episode), reward units per incident); None when absent."""
    if value is None:
        return None
    if not isinstance(value, dict):
        raise ValueError(f"lagrangian={value!r} is invalid: must be a mapping with cost_limit (incidents per "
                         "episode) and optionally multiplier_lr and initial_multiplier")
    allowed = {"cost_limit", "multiplier_lr", "initial_multiplier"}
    unknown = sorted(set(value) - allowed)
    if unknown:
        raise ValueError(f"lagrangian: unknown key(s) {unknown}: allowed are {sorted(allowed)}")
    out = {"cost_limit": value.get("cost_limit"), "multiplier_lr": value.get("multiplier_lr", 0.05),
           "initial_multiplier": value.get("initial_multiplier", 0.0)}
    for key, v in out.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ValueError(f"lagrangian.{key}={v!r} is invalid: must be a number >= 0")
        out[key] = float(v)
    return out


class LagrangianReward(gym.Wrapper):
    """reward - lambda info["cost"]: the Lagrangian's reward (module doc); lambda set from outside."""

    def __init__(self, env: gym.Env, multiplier: float = 0.0) -> None:
        super().__init__(env)
        self.multiplier = float(multiplier)

    def set_lagrange_multiplier(self, multiplier: float) -> None:
        self.multiplier = float(multiplier)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        c = info.get(COST_KEY)
        if c is None:
            raise KeyError(f"info has no {COST_KEY!r}: a Lagrangian run needs the env's safety cost "
                           "(a tunnelgym env reports the incidents of the step)")
        if self.multiplier and c:
            reward = float(reward) - self.multiplier * float(c)
        return obs, reward, terminated, truncated, info


class LagrangianCallback(BaseCallback):
    """The multiplier's update after every rollout (module doc)."""

    def __init__(self, cost_limit: float, multiplier_lr: float = 0.05, initial_multiplier: float = 0.0,
                 run_dir: str | os.PathLike | None = None) -> None:
        super().__init__(verbose=0)
        self.cost_limit = float(cost_limit)
        self.multiplier_lr = float(multiplier_lr)
        self.multiplier = float(initial_multiplier)
        self.run_dir = Path(run_dir) if run_dir is not None else None
        self.last_episode_cost = math.nan
        self.history: list[dict[str, float]] = []
        if self.run_dir is not None and (self.run_dir / STATE_FILE).is_file():
            state = json.loads((self.run_dir / STATE_FILE).read_text())
            self.multiplier = float(state["multiplier"])
            self.history = list(state.get("history", []))
        self._running: np.ndarray | None = None
        self._finished: list[float] = []

    def _on_training_start(self) -> None:
        self._running = np.zeros(self.training_env.num_envs)
        self.training_env.env_method("set_lagrange_multiplier", self.multiplier)

    def _on_step(self) -> bool:
        infos, dones = self.locals["infos"], self.locals["dones"]
        for i, info in enumerate(infos):
            self._running[i] += float(info.get(COST_KEY, 0.0))
            if dones[i]:
                self._finished.append(float(self._running[i]))
                self._running[i] = 0.0
        return True

    def _on_rollout_end(self) -> None:
        if self._finished:
            self.last_episode_cost = float(np.mean(self._finished))
            self.multiplier = max(0.0, self.multiplier + self.multiplier_lr * (self.last_episode_cost
                                                                               - self.cost_limit))
            self.history.append({"timesteps": float(self.num_timesteps), "episode_cost": self.last_episode_cost,
                                 "episodes": float(len(self._finished)), "multiplier": self.multiplier})
            self._finished = []
            self.training_env.env_method("set_lagrange_multiplier", self.multiplier)
            if self.run_dir is not None:
                atomic_write_text(self.run_dir / STATE_FILE, json.dumps(
                    {"cost_limit": self.cost_limit, "multiplier_lr": self.multiplier_lr,
                     "multiplier": self.multiplier, "history": self.history}, indent=1) + "\n")
        self.logger.record("train/lagrange_multiplier", self.multiplier)
        if math.isfinite(self.last_episode_cost):
            self.logger.record("train/episode_cost", self.last_episode_cost)


__all__ = ["LagrangianReward", "LagrangianCallback", "lagrangian_config", "STATE_FILE"]
