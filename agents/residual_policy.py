"""Residual policies: a heuristic's decision as a logit prior, and a network that learns corrections.

For observation ``s`` the teacher (a heuristic of :mod:`agents.heuristics`, e.g. the optimised
``tuned-practice-rules-standard``) proposes the action ``a_T(s)``; the policy's logits are

    l(s) = f_theta(s) + c * onehot(a_T(s))

with ``f_theta`` SB3's MLP head (initialised near 0: orthogonal init with gain 0.01) and ``c`` a
learnt scalar, :data:`DEFAULT_PRIOR_LOGIT` at the start. So, before any training, the
deterministic policy (argmax per component) *is* the teacher, and sampling keeps the teacher's
choice with probability ``e^c / (e^c + n - 1)`` per component (0.87 for a speed level of 4, 0.91
for a works choice of 3 at c = 3). PPO then learns where to depart from the teacher (residual
policy learning: Silver et al. 2018, arXiv:1812.06298; Johannink et al. 2019). The critic is
SB3's MLP.

The teacher sees what it sees as a heuristic: the raw observation (so the hyperparameter files
turn VecNormalize's ``norm_obs`` off for these policies: :func:`check_raw_observations`) and,
under MaskablePPO, the action masks. Its decisions are computed in its compiled kernel for every
batch the policy evaluates (~3 us per observation).

``ResidualActorCriticPolicy`` (PPO) and ``MaskableResidualActorCriticPolicy`` (MaskablePPO) are
selected by ``policy: ResidualPolicy`` with ``policy_kwargs: {teacher: NAME}`` in a hyperparameter
file (``agents/hyperparams/maskable-ppo-residual.yml``); :mod:`agents.policy_io` saves them as
``architecture: "residual"`` with the teacher's heuristic name and parameters in the JSON, so a
saved policy rebuilds its teacher without the env. The classes take the teacher in that form,
``teacher={"heuristic": name, "params": {...}}``; a name (any ``--policy`` form of a heuristic or a
tuned heuristic) resolves to it with :func:`agents.policy_spec.teacher_spec`, as training does.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch as th
from torch import nn

from .heuristics import HEURISTICS, HeuristicPolicy, heuristic_data

POLICY_NAME = "ResidualPolicy"
ARCHITECTURE = "residual"
DEFAULT_PRIOR_LOGIT = 3.0
"""Initial ``c``: the teacher's choice keeps 87-91 % of a component's probability at the start
(measured on standard-env runs; 4 kept PPO on the teacher for 200k steps)."""


def check_raw_observations(normalize_kwargs: dict[str, Any] | None) -> None:
    """The teacher reads physical features: refuse VecNormalize observation normalisation."""
    if normalize_kwargs is not None and normalize_kwargs.get("norm_obs", True):
        raise ValueError("normalize.norm_obs must be false for policy: ResidualPolicy (the teacher heuristic "
                         "reads the env's own observation); set normalize: {norm_obs: false, ...}")


class _ResidualMixin:
    """Adds ``c * onehot(teacher action)`` to the action logits of an SB3 actor-critic policy."""

    def __init__(self, *args: Any, teacher: Any = None, prior_logit: float = DEFAULT_PRIOR_LOGIT,
                 **kwargs: Any) -> None:
        if teacher is None:
            raise ValueError("policy: ResidualPolicy needs policy_kwargs.teacher (a heuristic or tuned heuristic)")
        if not (isinstance(prior_logit, (int, float)) and math.isfinite(prior_logit) and prior_logit >= 0):
            raise ValueError(f"prior_logit={prior_logit!r} is invalid: must be a finite number >= 0")
        self._teacher_spec = heuristic_data(teacher)
        self._prior_logit0 = float(prior_logit)
        self._masks: Any = None
        super().__init__(*args, **kwargs)  # type: ignore[call-arg]  (calls _build)
        self.teacher: HeuristicPolicy = HEURISTICS[self._teacher_spec["heuristic"]](
            self.observation_space, self.action_space, **self._teacher_spec["params"])
        self._offsets = th.as_tensor(np.concatenate([[0], np.cumsum(self.action_space.nvec)[:-1]]), dtype=th.long)
        self._n_logits = int(np.sum(self.action_space.nvec))
        self._obs: th.Tensor | None = None

    def _build(self, lr_schedule: Any) -> None:
        self.prior_logit = nn.Parameter(th.tensor(self._prior_logit0, dtype=th.float32))
        super()._build(lr_schedule)  # type: ignore[misc]  (makes the optimiser over every parameter)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()  # type: ignore[misc]
        data.update(teacher=dict(self._teacher_spec), prior_logit=self._prior_logit0)
        return data

    @property
    def teacher_spec(self) -> dict[str, Any]:
        """The teacher as plain data (heuristic name and parameters)."""
        return dict(self._teacher_spec)

    def teacher_onehot(self, obs: th.Tensor, masks: Any = None) -> th.Tensor:
        """``onehot(a_T(s))`` in the flat MultiDiscrete logit layout, ``(batch, sum(nvec))``."""
        x = obs.detach().cpu().numpy().reshape(obs.shape[0], -1)
        m = None if masks is None else np.asarray(masks, dtype=bool).reshape(x.shape[0], -1)
        actions, _ = self.teacher.predict(x, action_masks=m)
        idx = th.as_tensor(actions, dtype=th.long, device=obs.device) + self._offsets.to(obs.device)
        out = th.zeros(obs.shape[0], self._n_logits, device=obs.device)
        return out.scatter_(1, idx, 1.0)

    def _get_action_dist_from_latent(self, latent_pi: th.Tensor) -> Any:
        if self._obs is None:
            raise RuntimeError("the residual policy's distribution needs the observation: call it through "
                               "forward / get_distribution / evaluate_actions")
        logits = self.action_net(latent_pi) + self.prior_logit * self.teacher_onehot(self._obs, self._masks)
        return self.action_dist.proba_distribution(action_logits=logits)


def _classes() -> tuple[type, type]:
    from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
    from stable_baselines3.common.policies import ActorCriticPolicy

    # the three entry points that build the action distribution keep the observation (and masks)
    # for _get_action_dist_from_latent, which SB3 calls with the latent only

    class ResidualActorCriticPolicy(_ResidualMixin, ActorCriticPolicy):
        """PPO policy: SB3's MLP as a residual on a teacher heuristic (see :mod:`agents.residual_policy`)."""

        def forward(self, obs: th.Tensor, deterministic: bool = False) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
            self._obs, self._masks = obs, None
            return super().forward(obs, deterministic)

        def get_distribution(self, obs: th.Tensor) -> Any:
            self._obs, self._masks = obs, None
            return super().get_distribution(obs)

        def evaluate_actions(self, obs: th.Tensor,
                             actions: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor | None]:
            self._obs, self._masks = obs, None
            return super().evaluate_actions(obs, actions)

    class MaskableResidualActorCriticPolicy(_ResidualMixin, MaskableActorCriticPolicy):
        """MaskablePPO policy: the teacher also sees the action masks."""

        def forward(self, obs: th.Tensor, deterministic: bool = False,
                    action_masks: np.ndarray | None = None) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
            self._obs, self._masks = obs, action_masks
            return super().forward(obs, deterministic, action_masks)

        def get_distribution(self, obs: th.Tensor, action_masks: np.ndarray | None = None) -> Any:
            self._obs, self._masks = obs, action_masks
            return super().get_distribution(obs, action_masks)

        def evaluate_actions(self, obs: th.Tensor, actions: th.Tensor,
                             action_masks: th.Tensor | None = None) -> tuple[th.Tensor, th.Tensor, th.Tensor | None]:
            self._obs = obs
            self._masks = None if action_masks is None else th.as_tensor(action_masks).detach().cpu().numpy()
            return super().evaluate_actions(obs, actions, action_masks)

    return ResidualActorCriticPolicy, MaskableResidualActorCriticPolicy


ResidualActorCriticPolicy, MaskableResidualActorCriticPolicy = _classes()


def is_residual(policy: Any) -> bool:
    """Whether ``policy`` is one of this module's policies."""
    return isinstance(policy, _ResidualMixin)


__all__ = ["ResidualActorCriticPolicy", "MaskableResidualActorCriticPolicy", "check_raw_observations", "is_residual",
           "POLICY_NAME", "ARCHITECTURE", "DEFAULT_PRIOR_LOGIT"]
