"""The result of a heuristic's parameter search (:func:`agents.optimise.optimise_heuristic`) and
its JSON file, the tuned heuristic that ``--policy FILE`` takes (:mod:`agents.policy_spec`).

Plain data with no dependency on the search itself (optuna, the evaluation pool), so that the
policy names resolve without importing the search; :mod:`agents.optimise` re-exports it.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from solver.atomic_io import atomic_write_text
from tunnelgym import retired_id_message

from .heuristics import HEURISTICS, HeuristicPolicy, make_heuristic

__all__ = ["OptimisationResult", "FORMAT", "FORMATS"]

FORMAT = "tunnelgym-optimised-heuristic/2"
#: formats :meth:`OptimisationResult.from_json` reads (version 1: without validation, which is None)
FORMATS = ("tunnelgym-optimised-heuristic/1", FORMAT)


@dataclass
class OptimisationResult:
    """Outcome of :func:`agents.optimise.optimise_heuristic` (plain data; JSON round trip with
    to/from_json).

    ``best_params`` / ``default_params`` are full parameter sets (searched and fixed ones);
    ``trials`` lists every trial in order as ``{"number", "params", "mean_cost", "state"}``
    (``params`` = the searched parameters as evaluated, ``mean_cost`` None for a pruned trial, or
    one another process of a shared study is still running).

    ``tuning`` and ``validation``: ``{"best": summary, "default": summary}`` on the tuning seeds
    and on the validation seeds ``validation_seed ..`` (``validation_episodes`` of them), a summary
    holding the keys :data:`agents.optimise.SUMMARY_KEYS` of :func:`agents.evaluation.summarize` (an undefined
    interval, of one episode, is None); ``validation`` adds ``"difference"``, the paired
    difference best - defaults on the validation seeds of ``"cost"`` and ``"safety_incidents"``
    (``{"mean", "se", "ci_low", "ci_high", "n_episodes"}`` each). Both are None in a file of
    format version 1, ``validation`` also when no validation episodes were asked for.
    ``study_name``: the optuna study's name in a shared storage (None: in memory).
    """

    heuristic: str
    env_id: str
    env_kwargs: dict
    seed: int
    n_episodes: int
    n_trials: int
    sampler: str
    searched: list[str]
    best_params: dict[str, float]
    best_value: float
    default_params: dict[str, float]
    default_value: float
    trials: list[dict[str, Any]] = field(default_factory=list)
    validation_seed: int | None = None
    validation_episodes: int = 0
    tuning: dict[str, Any] | None = None
    validation: dict[str, Any] | None = None
    study_name: str | None = None

    @property
    def episode_seeds(self) -> list[int]:
        return list(range(self.seed, self.seed + self.n_episodes))

    @property
    def validation_seeds(self) -> list[int]:
        if self.validation_seed is None:
            return []
        return list(range(self.validation_seed, self.validation_seed + self.validation_episodes))

    @property
    def improvement(self) -> float:
        """``default_value - best_value`` (>= 0)."""
        return self.default_value - self.best_value

    @property
    def validation_within_tuning_ci(self) -> bool | None:
        """Whether the best parameters' mean validation cost lies within the 95 % CI of their
        tuning cost (None without validation or without a tuning CI)."""
        if not self.validation or not self.tuning:
            return None
        lo, hi = self.tuning["best"]["ci_low"], self.tuning["best"]["ci_high"]
        if lo is None or hi is None:
            return None
        return bool(lo <= self.validation["best"]["mean_cost"] <= hi)

    def policy(self, env: Any) -> HeuristicPolicy:
        """The tuned heuristic for ``env``'s spaces."""
        return make_heuristic(self.heuristic, env, **self.best_params)

    def to_dict(self) -> dict[str, Any]:
        return {"format": FORMAT, **asdict(self)}

    def to_json(self, path: str | os.PathLike | None = None) -> str:
        """The result as JSON text; written atomically to ``path`` when given."""
        text = json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"
        if path is not None:
            atomic_write_text(path, text)
        return text

    @classmethod
    def from_json(cls, source: str | os.PathLike) -> "OptimisationResult":
        """From JSON text (a string starting with ``{``) or a file path."""
        if isinstance(source, str) and source.lstrip().startswith("{"):
            text = source
        else:
            text = Path(source).read_text(encoding="utf-8")
        data = json.loads(text)
        if not isinstance(data, dict) or data.get("format") not in FORMATS:
            got = data.get("format") if isinstance(data, dict) else None
            raise ValueError(f"not an optimised-heuristic file: format {got!r} must be one of {list(FORMATS)}")
        data.pop("format")
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"optimised-heuristic file has unknown field(s) {unknown}: allowed are {sorted(known)}")
        if data.get("heuristic") not in HEURISTICS:
            raise ValueError(f"unknown heuristic {data.get('heuristic')!r}: must be one of {sorted(HEURISTICS)}")
        retired = retired_id_message(data.get("env_id", ""))
        if retired is not None:
            raise ValueError(f"optimised-heuristic file is refused: {retired}")
        res = cls(**data)
        HEURISTICS[res.heuristic]._validate(res.best_params)
        return res
