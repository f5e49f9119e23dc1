"""One padded tensor for a MultiDiscrete action distribution (same values as SB3's, fewer kernels).

SB3's ``MultiCategoricalDistribution`` (and sb3-contrib's masked one) builds one torch
``Categorical`` per action component at every forward pass: 24 of them for the standard env's
``MultiDiscrete([4, 3] * 12)``, each with its own softmax, sample and log-prob kernels. This
module holds the K components' logits in one ``(batch, K, n_max)`` tensor, the components with
fewer than ``n_max`` choices padded with a logit of -2e8 (below sb3-contrib's -1e8 of a masked
choice; probability exactly 0 in float32), and computes in one pass

    log p(a)  = sum_k  [ l_k,a_k - logsumexp_j l_k,j ]
    H         = - sum_k sum_j p_k,j log p_k,j ,   p_k,j = softmax_j(l_k,j)
    mode      = argmax_j l_k,j                    (per component)
    sample    a_k ~ Categorical(p_k,.)            (per component, torch.multinomial)

with masks applied as sb3-contrib does (a masked choice's logit becomes -1e8, its term in H is
0). The action net and its weights are SB3's (``Linear(latent, sum(nvec))``), so a policy trained
with either distribution loads into the other; only the random stream of ``sample`` differs.
:func:`use_padded_distribution` swaps it into a built policy (``agents.training.train`` does so
for every MultiDiscrete run). Equivalence with SB3's classes: ``tests/test_distributions.py``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from sb3_contrib.common.maskable.distributions import MaskableMultiCategoricalDistribution
from stable_baselines3.common.distributions import MultiCategoricalDistribution
from torch import nn

HUGE_NEG = -1e8
"""Logit of a masked choice (sb3-contrib's ``MaskableCategorical`` uses the same)."""
PAD_LOGIT = 2 * HUGE_NEG
"""Logit of a padding slot: below a masked choice, so that a component whose every choice is
masked stays uniform over its own choices (as in sb3-contrib) and never draws a padding slot."""


def padding_index(action_dims: list[int]) -> tuple[th.Tensor, th.Tensor]:
    """``(index, valid)``, both ``(K, n_max)``: ``flat[:, index]`` lays the flat logits of the K
    components out padded, ``valid`` marks the real choices (``index`` is 0 where not valid)."""
    dims = [int(n) for n in action_dims]
    if not dims or min(dims) < 1:
        raise ValueError(f"action_dims={dims!r} is invalid: must be a non-empty list of integers >= 1")
    n_max = max(dims)
    offsets = np.concatenate([[0], np.cumsum(dims)[:-1]])
    j = np.arange(n_max)
    valid = j[None, :] < np.asarray(dims)[:, None]
    index = np.where(valid, offsets[:, None] + j[None, :], 0)
    return th.as_tensor(index, dtype=th.long), th.as_tensor(valid)


class _PaddedCore:
    """The padded computations shared by the plain and the masked distribution."""

    action_dims: list[int]

    def _setup(self, action_dims: list[int]) -> None:
        self._index, self._valid = padding_index(action_dims)
        self._flat_index = self._index.reshape(-1)
        self._padded: th.Tensor | None = None  # (batch, K, n_max) masked logits
        self._log_p: th.Tensor | None = None   # their log-softmax
        self._flat: th.Tensor | None = None    # the flat logits, before masks

    def _lay_out(self, flat_logits: th.Tensor, masks: Any = None) -> None:
        """Pad (and mask) the flat logits ``(batch, sum(nvec))`` into ``(batch, K, n_max)``."""
        flat = flat_logits.reshape(-1, sum(self.action_dims))
        self._flat = flat
        if self._index.device != flat.device:
            self._index, self._valid = self._index.to(flat.device), self._valid.to(flat.device)
            self._flat_index = self._index.reshape(-1)
        if masks is not None:
            m = th.as_tensor(masks, dtype=th.bool, device=flat.device).reshape(flat.shape)
            flat = th.where(m, flat, th.tensor(HUGE_NEG, dtype=flat.dtype, device=flat.device))
        padded = flat[:, self._flat_index].reshape(flat.shape[0], *self._index.shape)
        self._padded = th.where(self._valid, padded, th.tensor(PAD_LOGIT, dtype=flat.dtype, device=flat.device))
        self._log_p = th.log_softmax(self._padded, dim=-1)

    def _need(self) -> th.Tensor:
        if self._log_p is None:
            raise RuntimeError("the distribution has no parameters: call proba_distribution(action_logits) first")
        return self._log_p

    def log_prob(self, actions: th.Tensor) -> th.Tensor:
        """sum_k log p_k(a_k), one value per batch row."""
        log_p = self._need()
        a = actions.reshape(-1, len(self.action_dims)).long()
        return log_p.gather(-1, a.unsqueeze(-1)).squeeze(-1).sum(dim=1)

    def entropy(self) -> th.Tensor:
        """- sum_k sum_j p_kj log p_kj (padded and masked choices contribute 0: p_kj = 0 there)."""
        log_p = self._need()
        p_log_p = th.exp(log_p) * log_p
        return -p_log_p.sum(dim=(1, 2))

    def sample(self) -> th.Tensor:
        """One draw per component and batch row (torch's global generator, as SB3 samples)."""
        log_p = self._need()
        b, k, n = log_p.shape
        return th.multinomial(th.exp(log_p).reshape(b * k, n), 1).reshape(b, k)

    def mode(self) -> th.Tensor:
        """argmax per component of the probabilities (as SB3: the first of equal maxima)."""
        self._need()
        return th.argmax(th.softmax(self._padded, dim=-1), dim=-1)

    def actions_from_params(self, action_logits: th.Tensor, deterministic: bool = False) -> th.Tensor:
        self.proba_distribution(action_logits)  # type: ignore[attr-defined]
        return self.get_actions(deterministic=deterministic)  # type: ignore[attr-defined]

    def log_prob_from_params(self, action_logits: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        actions = self.actions_from_params(action_logits)
        return actions, self.log_prob(actions)


class PaddedMultiCategoricalDistribution(_PaddedCore, MultiCategoricalDistribution):
    """Drop-in for SB3's :class:`MultiCategoricalDistribution` (PPO), computed padded."""

    def __init__(self, action_dims: list[int]) -> None:
        MultiCategoricalDistribution.__init__(self, [int(n) for n in action_dims])
        self._setup(self.action_dims)

    def proba_distribution(self, action_logits: th.Tensor) -> PaddedMultiCategoricalDistribution:
        self._lay_out(action_logits)
        return self


class PaddedMaskableMultiCategoricalDistribution(_PaddedCore, MaskableMultiCategoricalDistribution):
    """Drop-in for sb3-contrib's :class:`MaskableMultiCategoricalDistribution` (MaskablePPO)."""

    def __init__(self, action_dims: list[int]) -> None:
        MaskableMultiCategoricalDistribution.__init__(self, [int(n) for n in action_dims])
        self._setup(self.action_dims)

    def proba_distribution(self, action_logits: th.Tensor) -> PaddedMaskableMultiCategoricalDistribution:
        self._lay_out(action_logits)
        return self

    def apply_masking(self, masks: Any) -> None:
        """Masked choices get the logit -1e8; ``None`` restores the unmasked logits."""
        if self._flat is None:
            raise RuntimeError("the distribution has no parameters: call proba_distribution(action_logits) first")
        self._lay_out(self._flat, masks)


def use_padded_distribution(policy: nn.Module) -> bool:
    """Swap the padded distribution into a built SB3 / sb3-contrib policy whose action
    distribution is a MultiCategorical one; returns whether it did (other spaces are left)."""
    dist = getattr(policy, "action_dist", None)
    if isinstance(dist, (PaddedMultiCategoricalDistribution, PaddedMaskableMultiCategoricalDistribution)):
        return True
    if isinstance(dist, MaskableMultiCategoricalDistribution):
        policy.action_dist = PaddedMaskableMultiCategoricalDistribution(dist.action_dims)
        return True
    if isinstance(dist, MultiCategoricalDistribution):
        policy.action_dist = PaddedMultiCategoricalDistribution(dist.action_dims)
        return True
    return False


__all__ = ["PaddedMultiCategoricalDistribution", "PaddedMaskableMultiCategoricalDistribution",
           "use_padded_distribution", "padding_index", "HUGE_NEG", "PAD_LOGIT"]
