"""agents.architectures: the one registry of policy architectures (names <-> classes)."""

from __future__ import annotations

import gymnasium as gym
import pytest

import tunnelgym  # noqa: F401  (registers the ids)
from agents.architectures import ARCHITECTURES, POLICY_NAMES, architecture_of, policy_class
from agents.training import _ARCHITECTURES

SMALL = "tunnelgym/TunnelMaintenanceSmall-v1"


@pytest.mark.parametrize("algo", ["ppo", "maskable-ppo"])
@pytest.mark.parametrize("architecture", ARCHITECTURES)
def test_every_architecture_builds_and_is_recognised(algo, architecture):
    """policy_class(algo, a) builds a policy on the Small env whose architecture_of is a;
    the maskable classes come with maskable-ppo only."""
    env = gym.make(SMALL)
    cls = policy_class(algo, architecture)
    kwargs = {"teacher": {"heuristic": "practice-rules"}} if architecture == "residual" else {}
    pol = cls(env.observation_space, env.action_space, lambda _: 1e-3, **kwargs)
    assert architecture_of(pol) == architecture
    assert ("Maskable" in cls.__name__) == (algo == "maskable-ppo")
    env.close()


def test_names_and_errors():
    assert set(POLICY_NAMES.values()) == set(ARCHITECTURES)
    assert _ARCHITECTURES == POLICY_NAMES
    allowed = r"\['mlp', 'sections', 'residual'\]"
    with pytest.raises(ValueError, match=r"architecture='cnn' is invalid: must be one of " + allowed):
        policy_class("ppo", "cnn")
    assert architecture_of(object()) == "mlp"
