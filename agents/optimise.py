"""Parameter search of a heuristic policy with optuna, under common random numbers.

::

    from agents.optimise import OptimisationResult, optimise_heuristic

    res = optimise_heuristic("practice-rules", "tunnelgym/TunnelMaintenanceSmall-v1", n_trials=20,
                             n_episodes=10, seed=0, env_kwargs={"horizon_months": 24})
    res.default_value, res.best_value, res.best_params
    policy = res.policy(env)                      # the tuned heuristic for an env's spaces
    res.to_json("tuned.json"); OptimisationResult.from_json("tuned.json")

* The search space is the heuristic's :meth:`~agents.heuristics.HeuristicPolicy.search_space`:
  the parameters of its ``SEARCH`` table over their physically meaningful ranges (chord offsets
  and reserves within the fastener's 30 mm, depths within 150 mm); ``params_to_search`` names
  others to search over their full valid range. Unsearched parameters stay at their defaults.
  ``capacity`` (the env enforces its own) is never searched.
* The objective is the mean episode cost (minus the summed reward) over the episode seeds
  ``seed, ..., seed + n_episodes - 1``, the same for every trial (common random numbers), computed
  with :func:`agents.evaluation.evaluate_policy_episodes`.
* The defaults are enqueued as trial 0, so ``best_value <= default_value`` by construction.
* Cross-parameter constraints of a heuristic (``level1 <= level2 <= level3`` chord offsets,
  ``grout_reserve_mm <= shim_reserve_mm``) are repaired before a trial is evaluated: a searched
  parameter that breaks an order is moved to its neighbour's value (fixed parameters are never
  moved). The recorded trial parameters are the repaired ones, those actually evaluated. A trial
  that still fails the heuristic's validation is pruned (recorded with ``mean_cost=None``).
* ``executor``: any :class:`concurrent.futures.Executor` (e.g.
  ``solver.sweeps.parallel.make_executor``, a local pool or a Dask cluster). The episode seeds
  of each trial are split into contiguous chunks (:func:`solver.sweeps.parallel.chunk`)
  evaluated by a module-level task that builds the env by id (``"tunnelgym:" + env_id``, which
  registers the ids in a spawned worker). Tasks run with one BLAS thread and the mean is taken
  over the per-episode costs in seed order, so the result does not depend on the executor or
  the chunking. Trials run one after the other (the sampler is
  sequential); the episodes of one trial run in parallel.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from solver.atomic_io import atomic_write_text
from solver.sweeps.parallel import blas_threads, chunk
from tunnelgym import retired_id_message

from .heuristics import HEURISTICS, HeuristicPolicy, make_heuristic

__all__ = ["OptimisationResult", "optimise_heuristic", "evaluate_params", "SAMPLERS",
           "ORDER_CONSTRAINTS"]

SAMPLERS = ("tpe", "cmaes")
NEVER_SEARCHED = ("capacity",)
FORMAT = "tunnelgym-optimised-heuristic/1"

#: heuristic name -> chains of parameter names that must be non-decreasing
ORDER_CONSTRAINTS: dict[str, tuple[tuple[str, ...], ...]] = {
    "practice-rules": (("level1_chord_mm", "level2_chord_mm", "level3_chord_mm"),
                       ("grout_reserve_mm", "shim_reserve_mm")),
    "threshold-maintenance": (("grout_reserve_mm", "shim_reserve_mm"),),
}


def _full_env_id(env_id: str) -> str:
    return env_id if ":" in env_id else "tunnelgym:" + env_id


def _episode_costs(task: tuple) -> list[float]:
    """Task: per-episode costs of heuristic ``name`` with ``params`` on seeds ``start .. start+count-1``.

    Module level and built from plain data, so it pickles to any worker process.
    """
    import gymnasium as gym

    from .evaluation import evaluate_policy_episodes

    name, env_id, env_kwargs, params, start, count = task
    with blas_threads(1):
        env = gym.make(_full_env_id(env_id), **env_kwargs)
        try:
            policy = make_heuristic(name, env, **params)
        except BaseException:
            env.close()
            raise
        # the env made here for the spaces is the one evaluated (closed by the evaluation)
        stats = evaluate_policy_episodes(policy, lambda **_: env, count, seed=start)
    return [float(c) for c in stats.cost]


def _mean_cost(name: str, env_id: str, env_kwargs: dict, params: dict[str, float], seeds: list[int],
               executor: Any, n_chunks: int) -> float:
    if executor is None:
        parts = [seeds]
    else:
        parts = chunk(seeds, n_chunks)
    tasks = [(name, env_id, env_kwargs, params, part[0], len(part)) for part in parts]
    if executor is None:
        results = [_episode_costs(t) for t in tasks]
    else:
        futures = [executor.submit(_episode_costs, t) for t in tasks]
        try:
            results = [f.result() for f in futures]
        except BaseException:
            for f in futures:
                f.cancel()
            raise
    costs = [c for r in results for c in r]
    return float(np.mean(np.asarray(costs, float)))


def evaluate_params(name: str, env_id: str, params: dict[str, float], n_episodes: int, seed: int,
                    env_kwargs: dict | None = None, executor: Any = None) -> float:
    """Mean episode cost of heuristic ``name`` with ``params`` on seeds ``seed .. seed+n_episodes-1``."""
    _check_int("n_episodes", n_episodes, 1)
    _check_int("seed", seed, 0)
    seeds = list(range(seed, seed + n_episodes))
    return _mean_cost(name, env_id, dict(env_kwargs or {}), dict(params), seeds, executor,
                      _n_chunks(executor, n_episodes))


def _n_chunks(executor: Any, n_episodes: int) -> int:
    workers = getattr(executor, "_max_workers", None)
    if isinstance(workers, int) and workers >= 1:
        return min(n_episodes, workers)
    return n_episodes


def _check_int(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) < low:
        raise ValueError(f"{name}={value!r} is invalid: must be an integer >= {low}")
    return int(value)


def _repair(name: str, params: dict[str, float], searched: Sequence[str]) -> dict[str, float]:
    """Restore the order constraints of ``name`` by moving searched parameters only."""
    p = dict(params)
    chains = ORDER_CONSTRAINTS.get(name, ())
    for _ in range(8):
        changed = False
        for chain in chains:
            for a, b in zip(chain, chain[1:]):
                if p[a] > p[b]:
                    if b in searched:
                        p[b] = p[a]
                    elif a in searched:
                        p[a] = p[b]
                    else:
                        continue
                    changed = True
        if not changed:
            break
    return p


@dataclass
class OptimisationResult:
    """Outcome of :func:`optimise_heuristic` (plain data; JSON round trip with to/from_json).

    ``best_params`` / ``default_params`` are full parameter sets (searched and fixed ones);
    ``trials`` lists every trial in order as ``{"number", "params", "mean_cost", "state"}``
    (``params`` = the searched parameters as evaluated, ``mean_cost`` None for a pruned trial).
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

    @property
    def episode_seeds(self) -> list[int]:
        return list(range(self.seed, self.seed + self.n_episodes))

    @property
    def improvement(self) -> float:
        """``default_value - best_value`` (>= 0)."""
        return self.default_value - self.best_value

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
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise ValueError(f"not an optimised-heuristic file (format must be {FORMAT!r})")
        data.pop("format")
        if data.get("heuristic") not in HEURISTICS:
            raise ValueError(f"unknown heuristic {data.get('heuristic')!r}: must be one of {sorted(HEURISTICS)}")
        retired = retired_id_message(data.get("env_id", ""))
        if retired is not None:
            raise ValueError(f"optimised-heuristic file is refused: {retired}")
        res = cls(**data)
        HEURISTICS[res.heuristic]._validate(res.best_params)
        return res


def optimise_heuristic(name: str, env_id: str, n_trials: int, n_episodes: int, seed: int,
                       env_kwargs: dict | None = None, params_to_search: Sequence[str] | None = None,
                       executor: Any = None, sampler: str = "tpe", progress: bool = False,
                       n_chunks: int | None = None) -> OptimisationResult:
    """Search the parameters of heuristic ``name`` minimising the mean episode cost (see module doc).

    ``n_chunks``: episode chunks per trial with an executor (default: the pool's worker count
    when it exposes one, else one chunk per episode). Returns an :class:`OptimisationResult`.
    """
    if not isinstance(name, str) or name not in HEURISTICS:
        raise ValueError(f"unknown heuristic {name!r}: must be one of {sorted(HEURISTICS)}")
    if not isinstance(env_id, str) or not env_id:
        raise ValueError(f"env_id={env_id!r} is invalid: must be a registered env id")
    n_trials = _check_int("n_trials", n_trials, 1)
    n_episodes = _check_int("n_episodes", n_episodes, 1)
    seed = _check_int("seed", seed, 0)
    if sampler not in SAMPLERS:
        raise ValueError(f"sampler={sampler!r} is invalid: must be one of {list(SAMPLERS)}")
    if env_kwargs is not None and not isinstance(env_kwargs, dict):
        raise ValueError(f"env_kwargs={env_kwargs!r} is invalid: must be a dict or None")
    if n_chunks is not None:
        n_chunks = _check_int("n_chunks", n_chunks, 1)
    cls = HEURISTICS[name]
    specs = {k: v for k, v in cls.param_specs().items() if k not in NEVER_SEARCHED}
    if params_to_search is None:
        searched = list(cls.search_space())
    else:
        if isinstance(params_to_search, str):
            params_to_search = [params_to_search]
        searched = list(dict.fromkeys(params_to_search))
        bad = [k for k in searched if k not in specs]
        if bad:
            raise ValueError(f"unknown parameter(s) {bad} of {name!r}: searchable are {sorted(specs)}"
                             + (" (capacity is never searched)" if "capacity" in bad else ""))
    if not searched:
        raise ValueError(f"heuristic {name!r} has no parameter to search (searchable: {sorted(specs)})")
    kwargs = dict(env_kwargs or {})
    defaults = {k: v[0] for k, v in cls.param_specs().items()}

    try:
        import optuna
    except ImportError:  # pragma: no cover - optional dependency
        raise ValueError("optimise_heuristic needs optuna (pip install 'tunnelgym[rl]')") from None
    if sampler == "tpe":
        smp = optuna.samplers.TPESampler(seed=seed)
    else:
        try:
            import cmaes  # noqa: F401
        except ImportError:
            raise ValueError("sampler='cmaes' needs the optional package cmaes (pip install cmaes)") from None
        smp = optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)

    space = cls.search_space(searched)
    seeds = list(range(seed, seed + n_episodes))
    chunks = n_chunks if n_chunks is not None else _n_chunks(executor, n_episodes)
    evaluated: dict[int, tuple[dict[str, float], float | None]] = {}

    def objective(trial: "optuna.Trial") -> float:
        raw = {}
        for k in searched:
            _, low, high, integer = space[k]
            if integer:
                raw[k] = float(trial.suggest_int(k, int(math.ceil(low)), int(math.floor(high))))
            else:
                raw[k] = float(trial.suggest_float(k, low, high))
        full = _repair(name, {**defaults, **raw}, searched)
        used = {k: full[k] for k in searched}
        try:
            cls._validate(full)
        except ValueError:
            evaluated[trial.number] = (used, None)
            raise optuna.TrialPruned() from None
        value = _mean_cost(name, env_id, kwargs, full, seeds, executor, chunks)
        evaluated[trial.number] = (used, value)
        return value

    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        study = optuna.create_study(direction="minimize", sampler=smp)
        study.enqueue_trial({k: defaults[k] for k in searched})
        bar = None
        callbacks = []
        if progress:
            import sys

            from tqdm import tqdm

            bar = tqdm(total=n_trials, desc=f"optimise {name}", file=sys.stderr, unit="trial")
            callbacks.append(lambda s, t: bar.update(1))
        try:
            study.optimize(objective, n_trials=n_trials, callbacks=callbacks, catch=())
        finally:
            if bar is not None:
                bar.close()
    finally:
        optuna.logging.set_verbosity(verbosity)

    trials = []
    for t in study.trials:
        used, value = evaluated.get(t.number, ({}, None))
        trials.append({"number": int(t.number), "params": used,
                       "mean_cost": value, "state": t.state.name.lower()})
    done = [t for t in trials if t["mean_cost"] is not None]
    default_value = trials[0]["mean_cost"]
    best = min(done, key=lambda t: (t["mean_cost"], t["number"]))  # first of equal values
    return OptimisationResult(heuristic=name, env_id=env_id, env_kwargs=kwargs, seed=seed,
                              n_episodes=n_episodes, n_trials=n_trials, sampler=sampler,
                              searched=searched, best_params={**defaults, **best["params"]},
                              best_value=float(best["mean_cost"]), default_params=defaults,
                              default_value=float(default_value), trials=trials)
