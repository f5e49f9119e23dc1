"""Episode evaluation of maintenance policies on tunnelgym envs, in-process.

::

    stats = evaluate_policy_episodes(policy, "tunnelgym/TunnelMaintenanceSmall-v1", 20, seed=0,
                                     env_kwargs={"horizon_months": 24})
    summarize(stats)                       # mean cost, standard error, 95 % bootstrap CI, ...
    paired_difference(stats_a, stats_b)    # per-seed differences a - b, mean and 95 % CI

Episode ``i`` is reset with seed ``seed + i``: every policy evaluated with the same ``seed``
meets the same settlement, irregularity and survey noise as long as its actions agree, so
differences between policies are paired by seed.
"""

from __future__ import annotations

import contextlib
import inspect
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker, TimeLimit
from scipy import stats as sps

from solver.config import jit
from tunnelgym.env import TunnelMaintenanceEnv

METRICS = ("cost", "comfort_exceedances", "safety_incidents", "restricted_section_months",
           "works", "steps", "terminated")


@dataclass(frozen=True)
class EpisodeStats:
    """Per-episode statistics, one entry per episode (arrays of equal length).

    * ``cost``: minus the sum of the rewards (env reward unit, 1 M CNY by default);
    * ``comfort_exceedances``: section-steps with car-body acceleration above its limit;
    * ``safety_incidents``: sum of ``len(info["incidents"])``;
    * ``restricted_section_months``: section-steps with a speed limit below line speed;
    * ``works``: works carried out (after the env's overrides);
    * ``steps``: steps of the episode (months run);
    * ``terminated``: ended by termination (v1: at the horizon, or at an incident when the
      scenario sets ``safety.terminate_on_incident``).
    """

    seeds: np.ndarray
    cost: np.ndarray
    comfort_exceedances: np.ndarray
    safety_incidents: np.ndarray
    restricted_section_months: np.ndarray
    works: np.ndarray
    steps: np.ndarray
    terminated: np.ndarray
    policy: str = ""
    env: str = ""
    env_kwargs: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.seeds.size)

    def rows(self) -> list[dict[str, Any]]:
        """One dict per episode (for a table or a CSV)."""
        return [{"seed": int(self.seeds[i]), **{m: getattr(self, m)[i].item() for m in METRICS}}
                for i in range(len(self))]


def _accepts_action_masks(predict: Callable) -> bool:
    try:
        sig = inspect.signature(predict)
    except (TypeError, ValueError):
        return False
    return any(p.name == "action_masks" or p.kind is inspect.Parameter.VAR_KEYWORD
               for p in sig.parameters.values())


def _check_int(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) < low:
        raise ValueError(f"{name}={value!r} is invalid: must be an integer >= {low}")
    return int(value)


#: wrappers of ``gymnasium.make`` that change nothing an episode's statistics depend on
_PASSIVE_WRAPPERS = (TimeLimit, OrderEnforcing, PassiveEnvChecker)


def full_env_id(env_id: str) -> str:
    """``env_id`` with its module prefix (``"tunnelgym:" + env_id``, unless it has one): ``gym.make``
    imports the module first, which registers the ids in a fresh (spawned or remote) worker."""
    return env_id if ":" in env_id else "tunnelgym:" + env_id


def _direct_stepping(env: gym.Env) -> tuple[bool, int | None]:
    """Whether ``env`` is a :class:`~tunnelgym.env.TunnelMaintenanceEnv` under only the passive
    wrappers of ``gymnasium.make`` (time limit, order enforcing, passive checker), so its base
    env can be stepped directly with the time limit counted here; and that limit (None: none)."""
    if not isinstance(env.unwrapped, TunnelMaintenanceEnv):
        return False, None
    limit = None
    w = env
    while w is not env.unwrapped:
        if type(w) not in _PASSIVE_WRAPPERS:
            return False, None
        if type(w) is TimeLimit:
            m = w._max_episode_steps
            limit = m if limit is None else min(limit, m)
        w = w.env
    return True, limit


@contextlib.contextmanager
def _harness_info(base: Any, direct: bool) -> Iterator[None]:
    """While the base env's infos reach nothing but this harness (direct stepping: no wrapper
    reads them), its ``lean_info`` on (the five entries read here, not copied, so without the
    two profile arrays of ``info_profiles`` either); restored afterwards."""
    if not direct:                  # (direct: a TunnelMaintenanceEnv, which has lean_info)
        yield
        return
    before = base.lean_info
    base.lean_info = True
    try:
        yield
    finally:
        base.lean_info = before


@jit
def _step_counts(acc: np.ndarray, acc_limit: float, speed: np.ndarray, line_speed: float,
                 works: np.ndarray):
    """(sections with acc > acc_limit, sections with speed < line_speed, works != 0): one
    step's comfort exceedances, restricted sections and works."""
    comfort = 0
    for i in range(acc.shape[0]):
        if acc[i] > acc_limit:
            comfort += 1
    restricted = 0
    for i in range(speed.shape[0]):
        if speed[i] < line_speed:
            restricted += 1
    n_works = 0
    for i in range(works.shape[0]):
        if works[i] != 0:
            n_works += 1
    return comfort, restricted, n_works


def _counts_of(info: dict[str, Any], acc_limit: float, line_speed: float) -> tuple[int, int, int]:
    """:func:`_step_counts` of a step's ``info`` (any array-likes: as 1-D float / int arrays)."""
    acc, speed, works = info["indices"]["car_body_acc"], info["speed_kmh"], info["works"]
    if not (type(acc) is np.ndarray and acc.dtype == np.float64 and acc.ndim == 1):
        acc = np.asarray(acc, np.float64).reshape(-1)
    if not (type(speed) is np.ndarray and speed.dtype == np.float64 and speed.ndim == 1):
        speed = np.asarray(speed, np.float64).reshape(-1)
    if not (type(works) is np.ndarray and works.dtype == np.int64 and works.ndim == 1):
        works = np.asarray(works).reshape(-1).astype(np.int64)
    return _step_counts(acc, acc_limit, speed, line_speed, works)


def _run_episodes(env: gym.Env, step: Callable[[np.ndarray], tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]],
                  max_steps: int | None, predict: Callable[..., tuple[np.ndarray, Any]],
                  masks_of: Callable[[], np.ndarray] | None, deterministic: bool, seed: int, n_episodes: int,
                  acc_limit: float, line_speed: float, out: dict[str, np.ndarray]) -> None:
    """The episodes' statistics into ``out``: episode ``ep`` reset through ``env`` with seed
    ``seed + ep``, stepped with ``step`` (the wrapped env's, or the base env's with the time
    limit ``max_steps`` counted here as :class:`gymnasium.wrappers.TimeLimit` counts it)."""
    first = np.ones(1, bool)
    later = np.zeros(1, bool)
    first.setflags(write=False)
    later.setflags(write=False)
    for ep in range(n_episodes):
        obs, info = env.reset(seed=seed + ep)
        state, start = None, first
        cost = 0.0
        comfort = incidents = restricted = works = steps = 0
        while True:
            if masks_of is not None:
                action, state = predict(obs, state=state, episode_start=start,
                                        deterministic=deterministic, action_masks=masks_of())
            else:
                action, state = predict(obs, state=state, episode_start=start, deterministic=deterministic)
            start = later
            if type(action) is not np.ndarray:
                action = np.asarray(action)
            if action.ndim == 2 and action.shape[0] == 1:
                action = action[0]
            obs, reward, terminated, truncated, info = step(action)
            steps += 1
            if max_steps is not None and steps >= max_steps:
                truncated = True
            cost -= float(reward)
            c, r, w = _counts_of(info, acc_limit, line_speed)
            comfort += c
            incidents += len(info["incidents"])
            restricted += r
            works += w
            if terminated or truncated:
                break
        out["cost"][ep] = cost
        out["terminated"][ep] = bool(terminated)
        out["comfort_exceedances"][ep] = comfort
        out["safety_incidents"][ep] = incidents
        out["restricted_section_months"][ep] = restricted
        out["works"][ep] = works
        out["steps"][ep] = steps


def evaluate_policy_episodes(policy: Any, env_id_or_factory: str | Callable[..., gym.Env],
                             n_episodes: int, seed: int, env_kwargs: dict | None = None,
                             deterministic: bool = True) -> EpisodeStats:
    """Run ``n_episodes`` episodes of ``policy`` with reset seeds ``seed + i``.

    ``policy``: anything with SB3's ``predict(obs, state, episode_start, deterministic)``; the
    env's ``action_masks()`` is passed as ``action_masks=`` when ``predict`` accepts it (a
    MaskablePPO, the heuristics of :mod:`agents.heuristics`). ``env_id_or_factory``: a
    registered id (``gymnasium.make(id, **env_kwargs)``) or a callable returning an env
    (called as ``factory(**env_kwargs)``). The env is made once, reset per episode, closed at
    the end.

    A :class:`~tunnelgym.env.TunnelMaintenanceEnv` under only ``gymnasium.make``'s passive
    wrappers (time limit, order enforcing, passive checker) is reset through the wrappers and
    stepped directly, the time limit counted here as the wrapper counts it, and its infos
    hold only what is counted here, not copied (``lean_info`` on during the run, restored
    after): the same episodes and statistics to the bit, in less time. Any other wrapper
    (it might read or change what a step returns) gets the plain ``env.step`` loop.
    """
    if not callable(getattr(policy, "predict", None)):
        raise TypeError(f"policy={policy!r} is invalid: must have a predict(observation, ...) method")
    n_episodes = _check_int("n_episodes", n_episodes, 1)
    seed = _check_int("seed", seed, 0)
    if env_kwargs is not None and not isinstance(env_kwargs, dict):
        raise TypeError(f"env_kwargs={env_kwargs!r} is invalid: must be a dict or None")
    kwargs = dict(env_kwargs or {})
    if isinstance(env_id_or_factory, str):
        env = gym.make(env_id_or_factory, **kwargs)
        env_name = env_id_or_factory
    elif callable(env_id_or_factory):
        env = env_id_or_factory(**kwargs)
        env_name = getattr(env_id_or_factory, "__name__", repr(env_id_or_factory))
    else:
        raise TypeError(f"env_id_or_factory={env_id_or_factory!r} is invalid: must be an env id or a "
                        f"callable returning an env")
    try:
        return evaluate_on_env(policy, env, n_episodes, seed, deterministic, env_name=env_name,
                               env_kwargs=kwargs)
    finally:
        env.close()


def evaluate_on_env(policy: Any, env: gym.Env, n_episodes: int, seed: int, deterministic: bool = True,
                    env_name: str = "", env_kwargs: dict | None = None) -> EpisodeStats:
    """:func:`evaluate_policy_episodes` on an env the caller made and keeps (not closed here:
    a worker reuses its env for the next chunk of seeds). ``env_name`` and ``env_kwargs`` are
    only recorded in the result."""
    if not callable(getattr(policy, "predict", None)):
        raise TypeError(f"policy={policy!r} is invalid: must have a predict(observation, ...) method")
    n_episodes = _check_int("n_episodes", n_episodes, 1)
    seed = _check_int("seed", seed, 0)
    use_masks = _accepts_action_masks(policy.predict)
    out = {m: np.zeros(n_episodes, float if m == "cost" else (bool if m == "terminated" else np.int64))
           for m in METRICS}
    base = env.unwrapped
    has_masks = callable(getattr(base, "action_masks", None))
    masks_of = base.action_masks if (use_masks and has_masks) else None
    safety = base.scenario.safety
    line_speed = float(base.levels_kmh[0])
    direct, max_steps = _direct_stepping(env)
    with _harness_info(base, direct):
        _run_episodes(env, base.step if direct else env.step, max_steps if direct else None,
                      policy.predict, masks_of, deterministic, seed, n_episodes,
                      safety.car_body_acc_limit_m_s2, line_speed, out)
    name = getattr(policy, "name", None) or type(policy).__name__
    return EpisodeStats(seeds=seed + np.arange(n_episodes, dtype=np.int64), policy=str(name),
                        env=env_name, env_kwargs=dict(env_kwargs or {}), **out)


BOOTSTRAP_BLOCK = 1_000_000
"""Values per batch of :func:`bootstrap_ci` (resamples x sample size, 8 MB of float64)."""


def bootstrap_ci(values: Any, confidence_level: float = 0.95, n_resamples: int = 9999,
                 seed: int = 0) -> tuple[float, float]:
    """Bootstrap CI of the mean (``scipy.stats.bootstrap``, BCa, seeded ``rng``).

    Constant data give ``(v, v)`` exactly; fewer than 2 values give ``(nan, nan)``; a
    non-finite BCa interval (degenerate resamples) falls back to the percentile method.
    Resamples (and BCa's jackknife) are computed in batches of at most :data:`BOOTSTRAP_BLOCK`
    values: the same draws and interval as one block (the generator fills them in the same
    order), 8x faster for 10,000 episodes (0.9 s against 7.5 s; one block holds 9,999 x 10,000
    float64 resamples, 0.8 GB an array, a batch 8 MB).
    """
    x = np.asarray(values, float).ravel()
    if not 0.0 < confidence_level < 1.0:
        raise ValueError(f"confidence_level={confidence_level!r} is invalid: must be in (0, 1)")
    n_resamples = _check_int("n_resamples", n_resamples, 1)
    seed = _check_int("seed", seed, 0)
    if x.size < 2:
        return math.nan, math.nan
    if np.all(x == x[0]):
        return float(x[0]), float(x[0])
    for method in ("BCa", "percentile"):
        res = sps.bootstrap((x,), np.mean, n_resamples=n_resamples, confidence_level=confidence_level,
                            method=method, rng=np.random.default_rng(seed), vectorized=True,
                            batch=max(1, min(n_resamples, BOOTSTRAP_BLOCK // x.size)))
        lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
        if math.isfinite(lo) and math.isfinite(hi):
            return lo, hi
    return math.nan, math.nan


def _se(x: np.ndarray) -> float:
    return float(np.std(x, ddof=1) / math.sqrt(x.size)) if x.size > 1 else math.nan


def wilson_ci(k: int, n: int, confidence_level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of the proportion ``k / n``
    (``scipy.stats.binomtest(k, n).proportion_ci(confidence_level, method="wilson")``).

    ``k`` successes of ``n >= 1`` trials, ``0 <= k <= n``. Unlike a bootstrap interval it does
    not collapse to a point at ``k = 0`` (lower bound 0) or ``k = n`` (upper bound 1).
    """
    n = _check_int("n", n, 1)
    k = _check_int("k", k, 0)
    if k > n:
        raise ValueError(f"k={k!r} is invalid: must be <= n={n}")
    if not 0.0 < confidence_level < 1.0:
        raise ValueError(f"confidence_level={confidence_level!r} is invalid: must be in (0, 1)")
    ci = sps.binomtest(k, n).proportion_ci(confidence_level=confidence_level, method="wilson")
    return float(ci.low), float(ci.high)


def _mean_and_ci(x: np.ndarray, confidence_level: float, n_resamples: int, seed: int) -> tuple[float, float, float]:
    """(mean, bootstrap CI low, high) of ``x`` (nan for no values)."""
    return (float(x.mean()) if x.size else math.nan, *bootstrap_ci(x, confidence_level, n_resamples, seed))


def summarize(stats: EpisodeStats, confidence_level: float = 0.95, n_resamples: int = 9999,
              seed: int = 0) -> dict[str, Any]:
    """The episodes' summary, every interval at ``confidence_level``:

    * cost: ``mean_cost``, its standard error ``se_cost`` and bootstrap CI ``ci_low``, ``ci_high``;
    * safety: incidents per episode ``mean_safety_incidents`` with its bootstrap CI
      ``safety_incidents_ci_low``, ``safety_incidents_ci_high``; the fraction of episodes with
      any incident ``incident_fraction`` with its Wilson score interval
      ``incident_fraction_ci_low``, ``incident_fraction_ci_high`` (:func:`wilson_ci`);
    * months run per episode (``steps``): ``mean_months`` with its bootstrap CI
      ``months_ci_low``, ``months_ci_high``;
    * the means ``mean_comfort_exceedances``, ``mean_restricted_section_months``, ``mean_works``.

    The bootstrap CIs are :func:`bootstrap_ci`'s with the same ``seed`` (the same resamples of
    the episodes for every statistic); equal values give that value as both bounds.
    """
    if not isinstance(stats, EpisodeStats):
        raise TypeError(f"stats={stats!r} is invalid: must be an EpisodeStats")
    cost = np.asarray(stats.cost, float)
    mean, lo, hi = _mean_and_ci(cost, confidence_level, n_resamples, seed)
    out: dict[str, Any] = {"policy": stats.policy, "n_episodes": len(stats),
                           "mean_cost": mean, "se_cost": _se(cost),
                           "ci_low": lo, "ci_high": hi, "confidence_level": confidence_level}
    incidents = np.asarray(stats.safety_incidents, float)
    (out["mean_safety_incidents"], out["safety_incidents_ci_low"],
     out["safety_incidents_ci_high"]) = _mean_and_ci(incidents, confidence_level, n_resamples, seed)
    k = int(np.count_nonzero(incidents > 0))
    out["incident_fraction"] = k / incidents.size if incidents.size else math.nan
    out["incident_fraction_ci_low"], out["incident_fraction_ci_high"] = (
        wilson_ci(k, incidents.size, confidence_level) if incidents.size else (math.nan, math.nan))
    out["mean_months"], out["months_ci_low"], out["months_ci_high"] = _mean_and_ci(
        np.asarray(stats.steps, float), confidence_level, n_resamples, seed)
    for m in ("comfort_exceedances", "restricted_section_months", "works"):
        out[f"mean_{m}"] = float(np.mean(getattr(stats, m))) if len(stats) else math.nan
    return out


def paired_difference(stats_a: EpisodeStats, stats_b: EpisodeStats, metric: str = "cost",
                      confidence_level: float = 0.95, n_resamples: int = 9999,
                      seed: int = 0) -> dict[str, Any]:
    """Per-seed differences ``a - b`` of ``metric``: mean, standard error, bootstrap CI.

    Raises ValueError unless both were evaluated on the same seeds in the same order."""
    if not isinstance(stats_a, EpisodeStats) or not isinstance(stats_b, EpisodeStats):
        raise TypeError("stats_a and stats_b must be EpisodeStats")
    if metric not in METRICS:
        raise ValueError(f"metric={metric!r} is invalid: must be one of {list(METRICS)}")
    if stats_a.seeds.shape != stats_b.seeds.shape or not np.array_equal(stats_a.seeds, stats_b.seeds):
        raise ValueError(f"the seeds differ ({stats_a.seeds.tolist()} vs {stats_b.seeds.tolist()}): "
                         f"paired differences need the same seeds in the same order")
    d = np.asarray(getattr(stats_a, metric), float) - np.asarray(getattr(stats_b, metric), float)
    lo, hi = bootstrap_ci(d, confidence_level, n_resamples, seed)
    return {"metric": metric, "n_episodes": int(d.size), "mean": float(d.mean()), "se": _se(d),
            "ci_low": lo, "ci_high": hi, "confidence_level": confidence_level,
            "differences": d}


__all__ = ["EpisodeStats", "evaluate_policy_episodes", "evaluate_on_env", "summarize", "paired_difference",
           "bootstrap_ci", "wilson_ci", "METRICS"]
