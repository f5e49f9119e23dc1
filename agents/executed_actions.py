"""PPO and MaskablePPO learn from the action the environment carried out, not the one it overrode.

A tunnelgym env overrides what breaks a constraint (works beyond the monthly capacity or
masked, a speed above an emergency restriction) and reports the action carried out as
``info["action_executed"]``. The reward, the next state and so the advantage belong to that
action; crediting them to the sampled action teaches the policy that a request which was never
carried out caused what followed. :class:`ExecutedActionCallback` replaces, right after each
``env.step`` of a rollout, every sampled action the env changed by the executed one, and its
log-probability by the executed action's under the policy that sampled it:

    a_t <- a_exec,   log pi_old(a_t | s_t) <- log pi_old(a_exec | s_t)

so the PPO ratio pi_new(a_exec | s) / pi_old(a_exec | s) and the advantage refer to the same
action. The executed action is always allowed by the mask the policy sampled under (an override
only ever picks "none" or the lowest speed level, both allowed), so its log-probability is finite.

It works on SB3's rollout loop through the callback's view of the loop's variables
(``self.locals``: ``actions``, ``log_probs``, ``obs_tensor``, ``infos`` and, for MaskablePPO,
``action_masks``), changing the arrays in place before the loop stores them in the buffer.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

EXECUTED_KEY = "action_executed"


class ExecutedActionCallback(BaseCallback):
    """Rollout actions and log-probabilities replaced by the executed action's (module doc).

    ``replaced`` / ``steps`` count the env steps whose action was replaced and all env steps
    seen; their ratio is logged as ``train/overridden_fraction`` at the end of each rollout."""

    def __init__(self, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.replaced = 0
        self.steps = 0
        self._rollout_replaced = 0
        self._rollout_steps = 0

    def _on_step(self) -> bool:
        loc = self.locals
        infos, actions = loc["infos"], loc["actions"]
        rows = []
        for i, info in enumerate(infos):
            done = info.get(EXECUTED_KEY)
            if done is None:
                raise KeyError(f"info of env {i} has no {EXECUTED_KEY!r}: the env must report the action "
                               "it carried out (a tunnelgym env does)")
            if not np.array_equal(done, actions[i]):
                rows.append(i)
        n = len(infos)
        self.steps += n
        self._rollout_steps += n
        if rows:
            self._replace(rows, infos, actions, loc)
            self.replaced += len(rows)
            self._rollout_replaced += len(rows)
        return True

    def _replace(self, rows: list[int], infos: list[dict], actions: np.ndarray, loc: dict[str, Any]) -> None:
        import torch as th

        for i in rows:
            actions[i] = np.asarray(infos[i][EXECUTED_KEY]).reshape(actions[i].shape)
        policy = self.model.policy
        idx = th.as_tensor(rows, dtype=th.long, device=policy.device)
        obs = loc["obs_tensor"]
        sub = {k: v[idx] for k, v in obs.items()} if isinstance(obs, dict) else obs[idx]
        act = th.as_tensor(actions[rows], device=policy.device)
        kw = {}
        masks = loc.get("action_masks")
        if masks is not None:
            kw["action_masks"] = np.asarray(masks)[rows]
        with th.no_grad():
            _values, log_prob, _entropy = policy.evaluate_actions(sub, act, **kw)
        if not th.all(th.isfinite(log_prob)):
            raise ArithmeticError(f"the executed actions of envs {rows} have a non-finite log-probability "
                                  "under the policy's mask: the env executed an action its mask forbids")
        loc["log_probs"][idx] = log_prob.to(loc["log_probs"].dtype)

    def _on_rollout_end(self) -> None:
        if self._rollout_steps:
            self.logger.record("train/overridden_fraction", self._rollout_replaced / self._rollout_steps)
        self._rollout_replaced = self._rollout_steps = 0


__all__ = ["ExecutedActionCallback", "EXECUTED_KEY"]
