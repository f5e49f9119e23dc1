"""The policy architectures a saved policy or a hyperparameter file can name, in one registry.

=================  ====================  =================================================
``architecture``   ``policy:`` (YAML)    classes (PPO / MaskablePPO)
=================  ====================  =================================================
``mlp``            ``MlpPolicy``         SB3's ``ActorCriticPolicy`` / sb3-contrib's
                                         ``MaskableActorCriticPolicy``
``sections``       ``SectionPolicy``     :mod:`agents.section_policy`
``residual``       ``ResidualPolicy``    :mod:`agents.residual_policy`
=================  ====================  =================================================

:func:`policy_class` maps (algorithm, architecture) to the class, :func:`architecture_of` a
policy object back to its architecture; :mod:`agents.policy_io` writes the architecture into a
saved policy's JSON and :mod:`agents.training` reads the ``policy:`` names.
"""

from __future__ import annotations

from typing import Any

#: ``policy:`` value of a hyperparameter file -> architecture
POLICY_NAMES = {"MlpPolicy": "mlp", "SectionPolicy": "sections", "ResidualPolicy": "residual"}
ARCHITECTURES = tuple(POLICY_NAMES.values())


def policy_class(algo: str, architecture: str = "sections") -> type:
    """The policy class for ``algo`` (``ppo`` / ``maskable-ppo``) and ``architecture``
    (:data:`ARCHITECTURES`; see the module docstring)."""
    if architecture == "mlp":
        if algo == "maskable-ppo":
            from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
            return MaskableActorCriticPolicy
        from stable_baselines3.common.policies import ActorCriticPolicy
        return ActorCriticPolicy
    if architecture == "residual":
        from .residual_policy import MaskableResidualActorCriticPolicy, ResidualActorCriticPolicy

        return MaskableResidualActorCriticPolicy if algo == "maskable-ppo" else ResidualActorCriticPolicy
    if architecture != "sections":
        raise ValueError(f"architecture={architecture!r} is invalid: must be one of {list(ARCHITECTURES)}")
    from .section_policy import MaskableSectionActorCriticPolicy, SectionActorCriticPolicy

    return MaskableSectionActorCriticPolicy if algo == "maskable-ppo" else SectionActorCriticPolicy


def architecture_of(policy: Any) -> str:
    """``"sections"`` for :mod:`agents.section_policy`'s policies, ``"residual"`` for
    :mod:`agents.residual_policy`'s, ``"mlp"`` otherwise."""
    from .residual_policy import is_residual
    from .section_policy import is_section_policy

    if is_residual(policy):
        return "residual"
    return "sections" if is_section_policy(policy) else "mlp"


__all__ = ["policy_class", "architecture_of", "POLICY_NAMES", "ARCHITECTURES"]
