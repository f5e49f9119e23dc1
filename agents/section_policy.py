"""Per-section actor-critic policies: one small network shared by every tunnel section.

The tunnelgym observation is a table of ``n`` sections x ``F`` features (flattened section by
section) plus the time left; the action is, per section, a speed level and a works choice
(``nvec = [L, W, L, W, ...]``). A flat MLP must learn the same rule once per section; here the
rule is learnt once. For section ``i`` the shared networks see

    x_i = [f_i, f_(i-1), f_(i+1), mean_j f_j, max_j f_j, r_i, p_i, t_left,
           mean_j g(f_i, f_j, f_j - f_i, p_j - p_i)]

(neighbours zero beyond the line's ends; ``p_i = i / (n - 1)`` the section's place on the line;
``r_i = mean_j [f_j > f_i]`` per feature, its rank; ``g`` a learnt pairwise layer of
:data:`PAIR_WIDTH` units: rules that give the month's limited works to the worst sections first,
ties to the lower index, need to compare a section with every other);
the actor maps ``x_i`` through ``net_arch["pi"]`` and one shared linear head to section ``i``'s
``L + W`` logits, so the logits come out in the MultiDiscrete order SB3 expects; the critic maps
``x_i`` through ``net_arch["vf"]``, averages over the sections and one linear layer gives the
value. The number of weights does not grow with the number of sections.

Observations are used as the env scales them (order one, the same scale for every section):
per-dimension normalisation (VecNormalize ``norm_obs``) would give each section its own scale and
undo the sharing, so the hyperparameter files turn it off for these policies.

``SectionActorCriticPolicy`` (PPO) and ``MaskableSectionActorCriticPolicy`` (MaskablePPO) are
selected by ``policy: SectionPolicy`` in ``agents/hyperparams/*.yml``; :mod:`agents.policy_io`
saves them as ``architecture: "sections"``.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np
import torch as th
from torch import nn

#: the name the hyperparameter files and saved-policy JSONs use for these policies
POLICY_NAME = "SectionPolicy"
#: width of the pairwise layer g(f_i, f_j) (see the module docstring)
PAIR_WIDTH = 32
ARCHITECTURE = "sections"


def section_layout(obs_dim: int, nvec: np.ndarray) -> tuple[int, int, int]:
    """``(n_sections, n_features, n_choices_per_section)`` of a flat tunnelgym observation of
    ``obs_dim`` entries and an action space ``nvec`` (``[L, W] * n``); raises ValueError if the
    spaces do not have that layout."""
    nvec = np.asarray(nvec, np.int64).ravel()
    if nvec.size < 2 or nvec.size % 2:
        raise ValueError(f"action nvec={nvec.tolist()} is invalid for a per-section policy: must be "
                         f"[speed levels, works choices] repeated per section")
    n = nvec.size // 2
    per = nvec.reshape(n, 2)
    if not np.all(per == per[0]):
        raise ValueError(f"action nvec={nvec.tolist()} is invalid for a per-section policy: every section "
                         f"must have the same choices")
    if (obs_dim - 1) % n or obs_dim <= n:
        raise ValueError(f"observation of {obs_dim} entries is invalid for a per-section policy with {n} "
                         f"sections: must be n_sections x features + 1 (time left)")
    return n, (obs_dim - 1) // n, int(per[0].sum())


def _mlp(n_in: int, sizes: list[int], activation_fn: type[nn.Module]) -> tuple[nn.Sequential, int]:
    layers: list[nn.Module] = []
    for size in sizes:
        layers += [nn.Linear(n_in, int(size)), activation_fn()]
        n_in = int(size)
    return nn.Sequential(*layers), n_in


def _arch(net_arch: Any) -> tuple[list[int], list[int]]:
    if net_arch is None:
        return [64, 64], [64, 64]
    if isinstance(net_arch, dict):
        return list(net_arch.get("pi", [])), list(net_arch.get("vf", []))
    return list(net_arch), list(net_arch)


class SectionExtractor(nn.Module):
    """The shared per-section trunks; ``latent_pi`` is ``(batch, n * h_pi)`` (section-major),
    ``latent_vf`` is ``(batch, h_vf)`` (averaged over sections)."""

    def __init__(self, n_sections: int, n_features: int, net_arch: Any, activation_fn: type[nn.Module]) -> None:
        super().__init__()
        self.n_sections, self.n_features = int(n_sections), int(n_features)
        pi, vf = _arch(net_arch)
        f = self.n_features
        self.pair_net, pair_dim = _mlp(3 * f + 1, [PAIR_WIDTH], activation_fn)
        n_in = 6 * f + 2 + pair_dim
        position = th.linspace(0.0, 1.0, self.n_sections) if self.n_sections > 1 else th.zeros(1)
        self.register_buffer("position", position, persistent=False)
        self.policy_net, self.section_dim_pi = _mlp(n_in, pi, activation_fn)
        self.value_net, self.latent_dim_vf = _mlp(n_in, vf, activation_fn)
        self.latent_dim_pi = self.n_sections * self.section_dim_pi

    def section_inputs(self, features: th.Tensor) -> th.Tensor:
        """``(batch, n, inputs)``: the per-section inputs ``x_i`` of the module docstring."""
        b = features.shape[0]
        n, f = self.n_sections, self.n_features
        table = features[:, : n * f].reshape(b, n, f)
        zero = table.new_zeros(b, 1, f)
        left = th.cat([zero, table[:, :-1]], dim=1)
        right = th.cat([table[:, 1:], zero], dim=1)
        mean = table.mean(dim=1, keepdim=True).expand(b, n, f)
        top = table.amax(dim=1, keepdim=True).expand(b, n, f)
        own, other = table.unsqueeze(2).expand(b, n, n, f), table.unsqueeze(1).expand(b, n, n, f)
        rank = (other > own).to(table.dtype).mean(dim=2)
        pos = self.position.to(table.dtype)
        after = (pos.reshape(1, n) - pos.reshape(n, 1)).reshape(1, n, n, 1).expand(b, n, n, 1)
        pairs = self.pair_net(th.cat([own, other, other - own, after], dim=3)).mean(dim=2)
        t_left = features[:, n * f:n * f + 1].reshape(b, 1, 1).expand(b, n, 1)
        where = pos.reshape(1, n, 1).expand(b, n, 1)
        return th.cat([table, left, right, mean, top, rank, where, t_left, pairs], dim=2)

    def forward(self, features: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        x = self.section_inputs(features)
        return self._actor(x), self._critic(x)

    def forward_actor(self, features: th.Tensor) -> th.Tensor:
        return self._actor(self.section_inputs(features))

    def forward_critic(self, features: th.Tensor) -> th.Tensor:
        return self._critic(self.section_inputs(features))

    def _actor(self, x: th.Tensor) -> th.Tensor:
        return self.policy_net(x).reshape(x.shape[0], -1)

    def _critic(self, x: th.Tensor) -> th.Tensor:
        return self.value_net(x).mean(dim=1)


class SectionHead(nn.Module):
    """One linear layer shared by the sections: ``(batch, n * h)`` -> ``(batch, n * k)`` logits."""

    def __init__(self, n_sections: int, section_dim: int, n_choices: int) -> None:
        super().__init__()
        self.n_sections, self.section_dim = int(n_sections), int(section_dim)
        self.linear = nn.Linear(self.section_dim, int(n_choices))

    def forward(self, latent: th.Tensor) -> th.Tensor:
        b = latent.shape[0]
        return self.linear(latent.reshape(b, self.n_sections, self.section_dim)).reshape(b, -1)


class _SectionMixin:
    """Replaces SB3's MLP extractor and action net by the shared per-section ones."""

    def _build_mlp_extractor(self) -> None:
        self.section_layout = section_layout(int(np.prod(self.observation_space.shape)), self.action_space.nvec)
        n, f, _ = self.section_layout
        self.mlp_extractor = SectionExtractor(n, f, self.net_arch, self.activation_fn).to(self.device)

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)  # type: ignore[misc]  (calls _build_mlp_extractor)
        n, _, k = self.section_layout
        self.action_net = SectionHead(n, self.mlp_extractor.section_dim_pi, k).to(self.device)
        if self.ortho_init:
            self.action_net.apply(partial(self.init_weights, gain=0.01))
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)


def _classes() -> tuple[type, type]:
    from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
    from stable_baselines3.common.policies import ActorCriticPolicy

    class SectionActorCriticPolicy(_SectionMixin, ActorCriticPolicy):
        """PPO policy with per-section shared networks (see :mod:`agents.section_policy`)."""

    class MaskableSectionActorCriticPolicy(_SectionMixin, MaskableActorCriticPolicy):
        """MaskablePPO policy with per-section shared networks (see :mod:`agents.section_policy`)."""

    return SectionActorCriticPolicy, MaskableSectionActorCriticPolicy


SectionActorCriticPolicy, MaskableSectionActorCriticPolicy = _classes()


def is_section_policy(policy: Any) -> bool:
    """Whether ``policy`` is one of this module's policies."""
    return isinstance(policy, _SectionMixin)


__all__ = ["SectionActorCriticPolicy", "MaskableSectionActorCriticPolicy", "SectionExtractor", "SectionHead",
           "section_layout", "is_section_policy", "POLICY_NAME",
           "ARCHITECTURE"]
