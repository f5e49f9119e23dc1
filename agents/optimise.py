"""Parameter search of a heuristic policy with optuna, under common random numbers, checked on
seeds it never saw.

::

    from agents.optimise import OptimisationResult, optimise_heuristic

    res = optimise_heuristic("practice-rules", "tunnelgym/TunnelMaintenanceSmall-v1", n_trials=20,
                             n_episodes=10, seed=0, env_kwargs={"horizon_months": 24},
                             validation_seed=10_000, validation_episodes=200)
    res.default_value, res.best_value, res.best_params
    res.tuning["best"]["ci_low"], res.validation["best"]["mean_cost"], res.validation_within_tuning_ci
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
* Validation: the best parameters and the defaults are evaluated again on the tuning seeds and on
  the validation seeds ``validation_seed, ..., validation_seed + validation_episodes - 1``, each
  summarised by :func:`agents.evaluation.summarize` (mean cost with its 95 % bootstrap CI,
  incidents per episode, the fraction of episodes with an incident), with the paired difference
  best - defaults on the validation seeds (:func:`agents.evaluation.paired_difference`). A
  search fitted to its own episodes shows as a validation cost outside the tuning CI
  (:attr:`OptimisationResult.validation_within_tuning_ci`). The seed sets are checked
  (:func:`check_seed_sets`): the validation seeds must not meet the tuning seeds, and neither
  set may meet the benchmark's seeds (:data:`BENCHMARK_SEEDS`, 1000-1999) or the training
  runs' evaluation seeds (from :data:`TRAINING_EVAL_SEED`, 100000).
* ``storage``: an optuna RDB storage URL (``sqlite:///study.db``, or a database server's,
  ``postgresql://user:password@host/db``); the study ``study_name`` is created there or, when
  it exists, joined (``optuna.create_study(storage=..., study_name=..., load_if_exists=True)``),
  so several processes or machines run trials of one study, each ``n_trials`` of its own, and
  every trial's sampler sees all the trials done so far. The study records its configuration
  (heuristic, env, env kwargs, seeds, searched parameters, sampler); joining it with another is
  refused. The result lists every trial of the study at the end of this process's run.
* The sampler is reseeded for every trial from ``(seed, trial number)``: one process gives the
  same trials for the same seed, and processes sharing a study never draw the same parameters
  from the same seed (trial numbers are unique within a study).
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
import socket
import time
from typing import Any, Sequence

import numpy as np

from solver.sweeps.parallel import blas_threads, chunk

from .evaluation import evaluate_policy_episodes, full_env_id, paired_difference, summarize
from .heuristics import HEURISTICS, make_heuristic
from .parallel_evaluation import evaluate_parallel
from .policy_spec import PolicySpec
from .tuned_heuristic import FORMAT, FORMATS, OptimisationResult

__all__ = ["OptimisationResult", "optimise_heuristic", "evaluate_params", "check_seed_sets", "SAMPLERS",
           "ORDER_CONSTRAINTS", "FORMAT", "FORMATS", "BENCHMARK_SEEDS", "TRAINING_EVAL_SEED",
           "DEFAULT_VALIDATION_SEED", "DEFAULT_VALIDATION_EPISODES", "DEFAULT_TUNING_EPISODES"]

SAMPLERS = ("tpe", "cmaes")
NEVER_SEARCHED = ("capacity",)

#: the benchmark's reset seeds (``tunnelgym bench --seed 1000 --episodes 1000``, results/)
BENCHMARK_SEEDS = range(1000, 2000)
#: first reset seed of a training run's evaluations (``tunnelgym train --eval-seed``); every seed
#: from it on is kept for them
TRAINING_EVAL_SEED = 100_000
DEFAULT_VALIDATION_SEED = 10_000
#: validation episodes: the costs are heavy-tailed, so 500 episodes of the Small env put the same
#: tuned parameters at 4.02 (seeds 10000-10499) or 3.54 (10000-10999) M CNY; with 1000, 7 of
#: the 9 tuned heuristics of results/v1/tuning lay within the CI of their tuning cost and the
#: other two within 0.15 M CNY of its bound
DEFAULT_VALIDATION_EPISODES = 1000
#: episodes per trial: with 50 the Small env's practice-rules search overstated its gain over the
#: defaults by 1.1 M CNY per episode, with 200 by 0.0 (results/v1/tuning/episodes-per-trial)
DEFAULT_TUNING_EPISODES = 200
#: attempts at opening a storage (processes starting together on a new database race to create it)
STORAGE_ATTEMPTS = 5
#: keys of a :func:`agents.evaluation.summarize` summary kept in the result
SUMMARY_KEYS = ("n_episodes", "mean_cost", "se_cost", "ci_low", "ci_high", "mean_safety_incidents",
                "safety_incidents_ci_low", "safety_incidents_ci_high", "incident_fraction",
                "incident_fraction_ci_low", "incident_fraction_ci_high", "mean_restricted_section_months",
                "mean_works")

#: heuristic name -> chains of parameter names that must be non-decreasing
ORDER_CONSTRAINTS: dict[str, tuple[tuple[str, ...], ...]] = {
    "practice-rules": (("level1_chord_mm", "level2_chord_mm", "level3_chord_mm"),
                       ("grout_reserve_mm", "shim_reserve_mm")),
    "threshold-maintenance": (("grout_reserve_mm", "shim_reserve_mm"),),
}


def _episode_costs(task: tuple) -> list[float]:
    """Task: per-episode costs of heuristic ``name`` with ``params`` on seeds ``start .. start+count-1``.

    Module level and built from plain data, so it pickles to any worker process.
    """
    import gymnasium as gym

    name, env_id, env_kwargs, params, start, count = task
    with blas_threads(1):
        env = gym.make(full_env_id(env_id), **env_kwargs)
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


def check_seed_sets(seed: int, n_episodes: int, validation_seed: int | None = None,
                    validation_episodes: int = 0) -> None:
    """Refuse (ValueError) seed sets that overlap: the validation seeds
    ``validation_seed .. validation_seed + validation_episodes - 1`` must not meet the tuning seeds
    ``seed .. seed + n_episodes - 1``, and neither set may meet :data:`BENCHMARK_SEEDS` or the
    seeds from :data:`TRAINING_EVAL_SEED` on. ``validation_episodes=0``: no validation set."""
    seed = _check_int("seed", seed, 0)
    n_episodes = _check_int("n_episodes", n_episodes, 1)
    validation_episodes = _check_int("validation_episodes", validation_episodes, 0)
    sets = [("tuning", "seed", seed, "n_episodes", n_episodes)]
    if validation_episodes:
        if validation_seed is None:
            raise ValueError("validation_seed=None is invalid: must be an integer >= 0 when validation_episodes > 0")
        validation_seed = _check_int("validation_seed", validation_seed, 0)
        sets.append(("validation", "validation_seed", validation_seed, "validation_episodes", validation_episodes))
    bench = BENCHMARK_SEEDS
    for what, seed_name, first, count_name, count in sets:
        last = first + count - 1
        where = f"the {what} seeds {first}..{last} ({seed_name}={first}, {count_name}={count})"
        if first <= bench[-1] and last >= bench[0]:
            raise ValueError(f"{where} overlap the benchmark's seeds {bench[0]}..{bench[-1]}: a tuned heuristic "
                             f"must not have seen the episodes it is benchmarked on; choose seeds outside them")
        if last >= TRAINING_EVAL_SEED:
            raise ValueError(f"{where} reach the training runs' evaluation seeds (from {TRAINING_EVAL_SEED}): "
                             f"choose seeds below {TRAINING_EVAL_SEED}")
    if len(sets) == 2:
        (_, _, a, _, na), (_, _, b, _, nb) = sets
        if a <= b + nb - 1 and b <= a + na - 1:
            raise ValueError(f"the validation seeds {b}..{b + nb - 1} (validation_seed={b}, validation_episodes={nb}) "
                             f"overlap the tuning seeds {a}..{a + na - 1} (seed={a}, n_episodes={na}): the "
                             f"validation set must be disjoint from the tuning set")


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


def _summary(stats: Any, seed: int) -> dict[str, Any]:
    """:data:`SUMMARY_KEYS` of :func:`agents.evaluation.summarize` (NaN as None, for JSON)."""
    s = summarize(stats, seed=seed)
    return {k: _finite_or_none(s[k]) for k in SUMMARY_KEYS}


def _difference(a: Any, b: Any, metric: str, seed: int) -> dict[str, Any]:
    d = paired_difference(a, b, metric, seed=seed)
    return {k: _finite_or_none(d[k]) for k in ("mean", "se", "ci_low", "ci_high", "n_episodes")}


def _finite_or_none(v: Any) -> Any:
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return int(v)
    return v


def _evaluate_stats(name: str, env_id: str, env_kwargs: dict, params: dict[str, float], n_episodes: int,
                    seed: int, executor: Any) -> Any:
    """Per-episode :class:`~agents.evaluation.EpisodeStats` of heuristic ``name`` with ``params``."""
    spec = PolicySpec("heuristic", name, params=dict(params), heuristic=name)
    return evaluate_parallel(spec, env_id, n_episodes, seed, env_kwargs, executor)


def _redacted(url: str) -> str:
    """A storage URL with its password hidden (for messages)."""
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:
        return "<storage URL>"


def _make_sampler(sampler: str, seed: int) -> Any:
    """The sampler ``sampler`` reseeded for every trial from ``(seed, trial number)`` (see the
    module docstring): a fresh optuna sampler per trial, made in ``before_trial``."""
    import optuna

    def make(s: int) -> Any:
        if sampler == "tpe":
            return optuna.samplers.TPESampler(seed=s)
        return optuna.samplers.CmaEsSampler(seed=s, warn_independent_sampling=False)

    class TrialSeeded(optuna.samplers.BaseSampler):
        def __init__(self) -> None:
            self._inner = make(seed)

        def before_trial(self, study: Any, trial: Any) -> None:
            state = np.random.SeedSequence([seed, int(trial.number)]).generate_state(1)[0]
            self._inner = make(int(state))
            self._inner.before_trial(study, trial)

        def infer_relative_search_space(self, study: Any, trial: Any) -> Any:
            return self._inner.infer_relative_search_space(study, trial)

        def sample_relative(self, study: Any, trial: Any, search_space: Any) -> Any:
            return self._inner.sample_relative(study, trial, search_space)

        def sample_independent(self, study: Any, trial: Any, param_name: str, param_distribution: Any) -> Any:
            return self._inner.sample_independent(study, trial, param_name, param_distribution)

        def after_trial(self, study: Any, trial: Any, state: Any, values: Any) -> None:
            self._inner.after_trial(study, trial, state, values)

        def reseed_rng(self) -> None:
            self._inner.reseed_rng()

    return TrialSeeded()


def _is_creation_race(exc: BaseException) -> bool:
    """Whether ``exc`` is what a process meets when another creates the same new database's
    tables or study at the same moment (a unique-key clash, a table already there, a lock)."""
    text = f"{type(exc).__name__}: {exc}"
    return any(k in text for k in ("IntegrityError", "already exists", "database is locked"))


def _open_study(optuna: Any, smp: Any, storage: str | None, study_name: str | None,
                config: dict[str, Any]) -> Any:
    """A new in-memory study, or the study ``study_name`` of ``storage`` created or joined (its
    recorded configuration must equal ``config``)."""
    if storage is None:
        return optuna.create_study(direction="minimize", sampler=smp)
    # SQLite: wait up to 60 s for another process's write lock (sqlite3's default is 5 s)
    engine_kwargs = {"connect_args": {"timeout": 60}} if storage.startswith("sqlite") else None
    for attempt in range(STORAGE_ATTEMPTS):
        try:
            rdb = optuna.storages.RDBStorage(storage, engine_kwargs=engine_kwargs)
            study = optuna.create_study(storage=rdb, study_name=study_name, load_if_exists=True,
                                        direction="minimize", sampler=smp)
            break
        except Exception as exc:      # a bad URL, an unreachable server, a missing driver, or a race
            # (processes that start together on a new database both create its tables: try again)
            if attempt + 1 == STORAGE_ATTEMPTS or not _is_creation_race(exc):
                raise ValueError(f"storage={_redacted(storage)!r} could not be opened: {type(exc).__name__}: "
                                 f"{exc}") from None
            time.sleep(0.5 * (attempt + 1))
    if study.direction != optuna.study.StudyDirection.MINIMIZE:
        raise ValueError(f"study {study_name!r} in storage {_redacted(storage)!r} maximises: it is not a "
                         f"tunnelgym optimise study")
    recorded = study.user_attrs.get("tunnelgym")
    if recorded is None:
        if study.trials:
            raise ValueError(f"study {study_name!r} in storage {_redacted(storage)!r} has trials but no tunnelgym "
                             f"configuration: it is not a tunnelgym optimise study")
        study.set_user_attr("tunnelgym", config)
    elif recorded != config:
        diff = sorted(k for k in set(config) | set(recorded) if config.get(k) != recorded.get(k))
        raise ValueError(f"study {study_name!r} in storage {_redacted(storage)!r} was made with other settings "
                         f"({', '.join(f'{k}={recorded.get(k)!r}' for k in diff)}; this run has "
                         f"{', '.join(f'{k}={config.get(k)!r}' for k in diff)}): give another --study-name")
    return study


def optimise_heuristic(name: str, env_id: str, n_trials: int, n_episodes: int, seed: int,
                       env_kwargs: dict | None = None, params_to_search: Sequence[str] | None = None,
                       executor: Any = None, sampler: str = "tpe", progress: bool = False,
                       n_chunks: int | None = None, validation_seed: int | None = DEFAULT_VALIDATION_SEED,
                       validation_episodes: int = DEFAULT_VALIDATION_EPISODES, storage: str | None = None,
                       study_name: str | None = None) -> OptimisationResult:
    """Search the parameters of heuristic ``name`` minimising the mean episode cost (see module doc).

    ``n_chunks``: episode chunks per trial with an executor (default: the pool's worker count
    when it exposes one, else one chunk per episode). ``validation_seed``,
    ``validation_episodes`` (0: no validation): the validation set (checked by
    :func:`check_seed_sets`). ``storage``, ``study_name``: a shared optuna study (``study_name``
    defaults to one made of the heuristic, the env id, ``seed`` and ``n_episodes``); this process
    runs ``n_trials`` trials of it. Returns an :class:`OptimisationResult`.
    """
    if not isinstance(name, str) or name not in HEURISTICS:
        raise ValueError(f"unknown heuristic {name!r}: must be one of {sorted(HEURISTICS)}")
    if not isinstance(env_id, str) or not env_id:
        raise ValueError(f"env_id={env_id!r} is invalid: must be a registered env id")
    n_trials = _check_int("n_trials", n_trials, 1)
    n_episodes = _check_int("n_episodes", n_episodes, 1)
    seed = _check_int("seed", seed, 0)
    validation_episodes = _check_int("validation_episodes", validation_episodes, 0)
    check_seed_sets(seed, n_episodes, validation_seed, validation_episodes)
    if not validation_episodes:
        validation_seed = None
    if sampler not in SAMPLERS:
        raise ValueError(f"sampler={sampler!r} is invalid: must be one of {list(SAMPLERS)}")
    if env_kwargs is not None and not isinstance(env_kwargs, dict):
        raise ValueError(f"env_kwargs={env_kwargs!r} is invalid: must be a dict or None")
    if n_chunks is not None:
        n_chunks = _check_int("n_chunks", n_chunks, 1)
    if storage is not None and (not isinstance(storage, str) or "://" not in storage):
        raise ValueError(f"storage={storage!r} is invalid: must be a database URL such as sqlite:///study.db "
                         f"(optuna's RDB storage)")
    if study_name is not None and (not isinstance(study_name, str) or not study_name.strip()):
        raise ValueError(f"study_name={study_name!r} is invalid: must be a non-empty string")
    if study_name is not None and storage is None:
        raise ValueError(f"study_name={study_name!r} needs a storage (a study in memory is not shared)")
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
    if sampler == "cmaes":
        try:
            import cmaes  # noqa: F401
        except ImportError:
            raise ValueError("sampler='cmaes' needs the optional package cmaes (pip install cmaes)") from None
    config: dict[str, Any] = {"format": FORMAT, "heuristic": name, "env_id": env_id, "seed": seed,
                              "n_episodes": n_episodes, "searched": searched, "sampler": sampler}
    if storage is not None:
        try:
            config["env_kwargs"] = json.loads(json.dumps(kwargs))
        except (TypeError, ValueError):
            raise ValueError(f"env_kwargs={kwargs!r} is invalid with a storage: must be JSON data (the study "
                             f"records it)") from None
        if study_name is None:
            study_name = f"tunnelgym-optimise:{name}:{env_id}:seed={seed}:episodes={n_episodes}"

    space = cls.search_space(searched)
    seeds = list(range(seed, seed + n_episodes))
    chunks = n_chunks if n_chunks is not None else _n_chunks(executor, n_episodes)
    process = f"{socket.gethostname()}:{os.getpid()}"      # which process ran a trial (a shared study's)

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
        trial.set_user_attr("params", used)
        trial.set_user_attr("process", process)
        try:
            cls._validate(full)
        except ValueError:
            raise optuna.TrialPruned() from None
        return _mean_cost(name, env_id, kwargs, full, seeds, executor, chunks)

    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        study = _open_study(optuna, _make_sampler(sampler, seed), storage, study_name, config)
        study.enqueue_trial({k: defaults[k] for k in searched}, user_attrs={"defaults": True},
                            skip_if_exists=storage is not None)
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
        frozen = sorted(study.get_trials(deepcopy=False), key=lambda t: t.number)
    finally:
        optuna.logging.set_verbosity(verbosity)

    complete = optuna.trial.TrialState.COMPLETE
    trials = []
    default_value = None
    for t in frozen:
        done = t.state == complete
        value = float(t.value) if done else None
        trials.append({"number": int(t.number),
                       "params": dict(t.user_attrs.get("params", {k: float(v) for k, v in t.params.items()})),
                       "mean_cost": value, "state": t.state.name.lower()})
        if done and default_value is None and t.user_attrs.get("defaults"):
            default_value = value
    done = [t for t in trials if t["mean_cost"] is not None]
    default_stats = _evaluate_stats(name, env_id, kwargs, defaults, n_episodes, seed, executor)
    if default_value is None:          # the defaults' trial still runs in another process
        default_value = float(np.mean(default_stats.cost))
    best = min(done, key=lambda t: (t["mean_cost"], t["number"])) if done else None  # first of equal values
    if best is None or best["mean_cost"] > default_value:
        best_params, best_value = dict(defaults), default_value
    else:
        best_params, best_value = {**defaults, **best["params"]}, float(best["mean_cost"])
    same = best_params == defaults
    best_stats = default_stats if same else _evaluate_stats(name, env_id, kwargs, best_params, n_episodes, seed,
                                                            executor)
    tuning = {"best": _summary(best_stats, seed), "default": _summary(default_stats, seed)}
    validation = None
    if validation_episodes:
        v_default = _evaluate_stats(name, env_id, kwargs, defaults, validation_episodes, validation_seed, executor)
        v_best = v_default if same else _evaluate_stats(name, env_id, kwargs, best_params, validation_episodes,
                                                        validation_seed, executor)
        validation = {"best": _summary(v_best, validation_seed), "default": _summary(v_default, validation_seed),
                      "difference": {m: _difference(v_best, v_default, m, validation_seed)
                                     for m in ("cost", "safety_incidents")}}
    return OptimisationResult(heuristic=name, env_id=env_id, env_kwargs=kwargs, seed=seed,
                              n_episodes=n_episodes, n_trials=len(trials), sampler=sampler,
                              searched=searched, best_params=best_params,
                              best_value=best_value, default_params=defaults,
                              default_value=float(default_value), trials=trials,
                              validation_seed=validation_seed, validation_episodes=validation_episodes,
                              tuning=tuning, validation=validation, study_name=study_name)
