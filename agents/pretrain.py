"""Pre-training a PPO / MaskablePPO policy on a heuristic's demonstrations (behaviour cloning).

A learnt policy starting from random weights spends most of its budget discovering what the
practice rules already know (shim where the chord offset grows, grout when the reserve runs
out). Pre-training starts it from a heuristic instead:

1. :func:`collect_demonstrations` plays ``n_episodes`` of the heuristic (reset seeds
   ``seed .. seed + n - 1``; training uses 200000 onwards, apart from the evaluation seeds)
   and records observations, masks, actions and rewards;
2. :func:`pretrain` fills the VecNormalize statistics from them (observations; discounted
   returns ``R_t = gamma R_{t-1} + r_t`` for the reward scale, as VecNormalize does online),
   then fits the actor to the actions (cross-entropy of the masked distribution) and the critic
   to the normalised Monte-Carlo returns ``G_t = sum_k gamma^k r_{t+k}`` (mean squared error),
   minimising ``-log pi(a|s) + vf_coef (V(s) - G)^2`` with Adam over ``epochs`` passes;
3. with ``rounds > 0`` (:func:`dagger`, DAgger: Ross, Gordon & Bagnell 2011, "A reduction of
   imitation learning and structured prediction to no-regret online learning", AISTATS), the
   clone then plays ``n_episodes`` more episodes per round (new reset seeds), the heuristic
   labels every state the clone reached, and the clone is refitted to all the data so far: a
   clone that errs reaches states the heuristic never showed it, and learns what to do there;
4. PPO then improves on the cloned policy with its own rollouts.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Demonstrations:
    """Transitions of whole episodes, in order: ``episode_start[i]`` marks a first step."""

    obs: np.ndarray
    masks: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    episode_start: np.ndarray

    def __len__(self) -> int:
        return int(self.rewards.size)


def collect_demonstrations(policy: Any, env: Any, n_episodes: int, seed: int, actor: Any = None) -> Demonstrations:
    """Play ``policy`` (SB3 ``predict``, given the mask) on ``env`` for ``n_episodes`` episodes.

    With ``actor``, ``actor`` plays and ``policy`` only labels: the recorded action is what
    ``policy`` would do in each state ``actor`` reached (the rewards are ``actor``'s)."""
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, (int, np.integer)) or n_episodes < 1:
        raise ValueError(f"n_episodes={n_episodes!r} is invalid: must be an integer >= 1")
    base = env.unwrapped
    obs_l, mask_l, act_l, rew_l, start_l = [], [], [], [], []
    for ep in range(n_episodes):
        obs, _ = env.reset(seed=seed + ep)
        first = True
        while True:
            mask = base.action_masks()
            action, _ = policy.predict(obs, deterministic=True, action_masks=mask)
            action = np.asarray(action).reshape(-1)
            played = action
            if actor is not None:
                played, _ = actor.predict(obs, deterministic=True, action_masks=mask)
                played = np.asarray(played).reshape(-1)
            obs_l.append(obs)
            mask_l.append(mask)
            act_l.append(action)
            start_l.append(first)
            first = False
            obs, reward, terminated, truncated, _ = env.step(played)
            rew_l.append(float(reward))
            if terminated or truncated:
                break
    return Demonstrations(obs=np.asarray(obs_l, float), masks=np.asarray(mask_l, bool),
                          actions=np.asarray(act_l, np.int64), rewards=np.asarray(rew_l, float),
                          episode_start=np.asarray(start_l, bool))


def discounted_returns(rewards: np.ndarray, episode_start: np.ndarray, gamma: float) -> np.ndarray:
    """``G_t = r_t + gamma G_{t+1}`` within each episode (0 after its last step)."""
    g = np.zeros_like(rewards, dtype=float)
    acc = 0.0
    for t in range(rewards.size - 1, -1, -1):
        end = t == rewards.size - 1 or episode_start[t + 1]
        acc = rewards[t] + (0.0 if end else gamma * acc)
        g[t] = acc
    return g


def fill_normalization(vec_normalize: Any, demos: Demonstrations) -> None:
    """Update VecNormalize's observation and return statistics with the demonstrations."""
    if vec_normalize is None:
        return
    if vec_normalize.norm_obs:
        vec_normalize.obs_rms.update(demos.obs)
    if vec_normalize.norm_reward:
        running = np.zeros(len(demos))
        acc = 0.0
        for t in range(len(demos)):  # VecNormalize's online recurrence, reset at episode starts
            acc = (0.0 if demos.episode_start[t] else acc * vec_normalize.gamma) + demos.rewards[t]
            running[t] = acc
        vec_normalize.ret_rms.update(running)


def pretrain(model: Any, demos: Demonstrations, epochs: int = 20, batch_size: int = 256,
             learning_rate: float = 1e-3, seed: int = 0) -> dict[str, float]:
    """Fit ``model.policy`` to ``demos`` (see the module docstring); returns the final losses and
    the fraction of demonstrated action components the deterministic policy reproduces."""
    import torch

    if isinstance(epochs, bool) or not isinstance(epochs, (int, np.integer)) or epochs < 1:
        raise ValueError(f"epochs={epochs!r} is invalid: must be an integer >= 1")
    if not (isinstance(learning_rate, (int, float)) and 0 < learning_rate < 1):
        raise ValueError(f"learning_rate={learning_rate!r} is invalid: must be in (0, 1)")
    venv = model.get_vec_normalize_env()
    fill_normalization(venv, demos)
    obs = venv.normalize_obs(demos.obs) if venv is not None else demos.obs
    rewards = venv.normalize_reward(demos.rewards) if venv is not None else demos.rewards
    returns = discounted_returns(np.asarray(rewards, float), demos.episode_start, model.gamma)
    masked = type(model).__name__ == "MaskablePPO"
    pol = model.policy
    dev = pol.device
    t_obs = torch.as_tensor(obs, dtype=torch.float32, device=dev)
    t_act = torch.as_tensor(demos.actions, device=dev)
    t_mask = torch.as_tensor(demos.masks, device=dev)
    t_ret = torch.as_tensor(returns, dtype=torch.float32, device=dev)
    opt = torch.optim.Adam(pol.parameters(), lr=learning_rate)
    rng = np.random.default_rng(seed)
    pol.set_training_mode(True)
    n = len(demos)
    bc = vf = float("nan")
    for _ in range(int(epochs)):
        order = rng.permutation(n)
        for i in range(0, n, batch_size):
            idx = torch.as_tensor(order[i:i + batch_size], device=dev)
            if masked:
                values, log_prob, _ = pol.evaluate_actions(t_obs[idx], t_act[idx], action_masks=t_mask[idx])
            else:
                values, log_prob, _ = pol.evaluate_actions(t_obs[idx], t_act[idx])
            loss_bc = -log_prob.mean()
            loss_vf = torch.nn.functional.mse_loss(values.flatten(), t_ret[idx])
            loss = loss_bc + model.vf_coef * loss_vf
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(pol.parameters(), model.max_grad_norm)
            opt.step()
            bc, vf = float(loss_bc.detach()), float(loss_vf.detach())
    pol.set_training_mode(False)
    with torch.no_grad():
        if masked:
            pred, _ = pol.predict(obs.astype(np.float32), deterministic=True, action_masks=demos.masks)
        else:
            pred, _ = pol.predict(obs.astype(np.float32), deterministic=True)
    agreement = float(np.mean(np.asarray(pred) == demos.actions))
    return {"bc_loss": bc, "value_loss": vf, "action_agreement": agreement, "transitions": float(n)}


def concatenate(parts: list[Demonstrations]) -> Demonstrations:
    """The transitions of ``parts`` one after the other (episodes stay whole)."""
    return Demonstrations(*(np.concatenate([getattr(d, f) for d in parts])
                            for f in ("obs", "masks", "actions", "rewards", "episode_start")))


def dagger(model: Any, teacher: Any, env: Any, n_episodes: int, seed: int, rounds: int, epochs: int = 20,
           make_actor: Any = None) -> dict[str, Any]:
    """Clone ``teacher`` into ``model`` (:func:`pretrain` on ``n_episodes`` of its episodes from
    reset seed ``seed``), then ``rounds`` DAgger rounds: ``make_actor()`` (the model seen through
    its current normalisation, e.g. a ``training._LivePolicy``, made anew each round) plays
    ``n_episodes`` episodes from seed ``seed + k n_episodes``, ``teacher`` labels them,
    :func:`pretrain` refits on everything.

    Returns the last :func:`pretrain` result plus ``rounds`` and, per round, the mean episode
    cost the clone reached (``clone_cost_per_round``, from the rewards, in the env's currency)."""
    if isinstance(rounds, bool) or not isinstance(rounds, (int, np.integer)) or rounds < 0:
        raise ValueError(f"rounds={rounds!r} is invalid: must be an integer >= 0")
    if rounds and make_actor is None:
        raise ValueError("make_actor=None is invalid with rounds > 0: the clone must play the DAgger rounds")
    parts = [collect_demonstrations(teacher, env, n_episodes, seed)]
    result: dict[str, Any] = pretrain(model, parts[0], epochs=epochs, seed=seed)
    costs = []
    for k in range(1, int(rounds) + 1):
        played = collect_demonstrations(teacher, env, n_episodes, seed + k * n_episodes,
                                        actor=make_actor())
        costs.append(float(-played.rewards.sum() / max(1, int(played.episode_start.sum()))))
        parts.append(played)
        result = pretrain(model, concatenate(parts), epochs=epochs, seed=seed + k)
    result = dict(result, rounds=int(rounds), clone_cost_per_round=costs)
    return result


__all__ = ["Demonstrations", "collect_demonstrations", "concatenate", "dagger", "discounted_returns",
           "fill_normalization", "pretrain"]
