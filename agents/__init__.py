"""Maintenance agents built on tunnelgym (heuristics, optimised heuristic, PPO baselines,
evaluation); see docs/agents.md for what exists."""

from .evaluation import EpisodeStats, evaluate_policy_episodes, paired_difference, summarize
from .heuristics import (
    HEURISTICS,
    DoNothing,
    HeuristicPolicy,
    PracticeRules,
    PreventiveGrouting,
    SpeedRestrictionOnExceedance,
    ThresholdMaintenance,
    make_heuristic,
)
from .optimise import OptimisationResult, evaluate_params, optimise_heuristic

__all__ = ["HEURISTICS", "DoNothing", "HeuristicPolicy", "PracticeRules", "PreventiveGrouting",
           "SpeedRestrictionOnExceedance", "ThresholdMaintenance", "make_heuristic",
           "EpisodeStats", "evaluate_policy_episodes", "paired_difference", "summarize",
           "OptimisationResult", "evaluate_params", "optimise_heuristic"]
