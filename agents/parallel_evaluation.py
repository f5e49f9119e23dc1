"""Episode evaluation spread over an executor (a local process pool or a Dask cluster).

::

    from solver.sweeps.parallel import make_executor
    with make_executor(workers=2) as ex:
        stats = evaluate_parallel(policy_spec("practice-rules"), "tunnelgym/TunnelMaintenanceSmall-v1",
                                  10_000, seed=0, executor=ex)

The seeds ``seed .. seed + n_episodes - 1`` are split into contiguous chunks
(:func:`solver.sweeps.parallel.chunk`); each chunk is a module-level task built from plain data (a
:class:`agents.policy_spec.PolicySpec`, the env id, kwargs, first seed and count) that makes its
policy (and its env, or takes the one its worker's previous chunk left) in the worker, runs
:func:`agents.evaluation.evaluate_on_env` with one BLAS/torch thread and returns its
:class:`~agents.evaluation.EpisodeStats`. The chunks are joined
in seed order, so the result equals the serial evaluation whatever the executor or chunking.

Interrupted (Ctrl-C), :func:`evaluate_parallel` raises :class:`EvaluationInterrupted`, a
KeyboardInterrupt carrying the chunks that finished (``partial``, joined in seed order), so a
caller can still report them; :func:`recording` collects every evaluation finished inside a block
(``tunnelgym bench`` reports the policies done before the interruption).
"""

from __future__ import annotations

import contextlib
import contextvars
import pickle
import threading
from collections import OrderedDict
from typing import Any, Iterator

import numpy as np

from solver.sweeps.parallel import blas_threads, chunk, executor_kind, run_tasks

from .evaluation import METRICS, EpisodeStats, evaluate_on_env, full_env_id
from .policy_spec import PolicySpec


class EvaluationInterrupted(KeyboardInterrupt):
    """An evaluation interrupted (KeyboardInterrupt): ``partial`` holds the episodes of the chunks
    that finished, joined in seed order (None if none did), of ``n_episodes`` asked for."""

    def __init__(self, partial: EpisodeStats | None, n_episodes: int, policy: str = ""):
        self.partial = partial
        self.n_episodes = int(n_episodes)
        self.policy = policy
        done = 0 if partial is None else len(partial)
        super().__init__(f"{done} of {self.n_episodes} episodes of {policy or 'the policy'} finished")


_RECORD: contextvars.ContextVar[list | None] = contextvars.ContextVar("_RECORD", default=None)


@contextlib.contextmanager
def recording() -> Iterator[list[EpisodeStats]]:
    """``with recording() as done:``: every :func:`evaluate_parallel` that finishes inside the
    block appends its EpisodeStats to ``done`` (in the order they finish)."""
    done: list[EpisodeStats] = []
    token = _RECORD.set(done)
    try:
        yield done
    finally:
        _RECORD.reset(token)


def select_seeds(stats: EpisodeStats, seeds: Any) -> EpisodeStats:
    """The episodes of ``stats`` with the given reset seeds, in that order (ValueError naming
    the missing ones)."""
    pos = {int(s): i for i, s in enumerate(stats.seeds)}
    want = [int(s) for s in np.asarray(seeds).ravel()]
    missing = [s for s in want if s not in pos]
    if missing:
        raise ValueError(f"seeds={missing[:10]} are not among the episodes of {stats.policy!r}")
    idx = np.array([pos[s] for s in want], dtype=int)
    arrays = {m: np.asarray(getattr(stats, m))[idx] for m in ("seeds",) + METRICS}
    return EpisodeStats(policy=stats.policy, env=stats.env, env_kwargs=dict(stats.env_kwargs), **arrays)


#: most episodes in one chunk of :func:`evaluate_parallel`'s default chunking on a local pool
CHUNK_EPISODES = 50


def _single_threaded_torch() -> None:
    """One intra-op thread: the workers are the parallelism (a small MLP gains nothing more)."""
    import torch

    torch.set_num_threads(1)


#: idle envs of this process by (env id, pickled kwargs), for the next chunk a worker runs
_IDLE_ENVS: "OrderedDict[tuple[str, bytes], list[Any]]" = OrderedDict()
_IDLE_LOCK = threading.Lock()
_IDLE_KEYS = 2          # env configurations kept per process (the oldest is closed)


@contextlib.contextmanager
def _chunk_env(env_id: str, env_kwargs: dict, reuse: bool) -> Iterator[Any]:
    """The env a chunk runs on: new (closed afterwards), or with ``reuse`` one left by an earlier
    chunk in this process with the same id and kwargs (each episode is reset with its seed, so
    an env's earlier episodes change nothing; an env whose chunk failed is closed, not kept).
    Taken out of the idle list while in use, so threads (a Dask worker's) never share one."""
    import gymnasium as gym

    key = None
    env = None
    if reuse:
        try:
            key = (env_id, pickle.dumps(env_kwargs))
        except Exception:          # unpicklable kwargs: no reuse
            key = None
    if key is not None:
        with _IDLE_LOCK:
            idle = _IDLE_ENVS.get(key)
            if idle:
                env = idle.pop()
    if env is None:
        env = gym.make(full_env_id(env_id), **env_kwargs)
    done = False
    try:
        yield env
        done = True
    finally:
        if not (done and key is not None):
            env.close()
        else:
            stale: list[Any] = []
            with _IDLE_LOCK:
                _IDLE_ENVS.setdefault(key, []).append(env)
                _IDLE_ENVS.move_to_end(key)
                while len(_IDLE_ENVS) > _IDLE_KEYS:
                    stale.extend(_IDLE_ENVS.popitem(last=False)[1])
            for e in stale:
                e.close()


def evaluate_chunk(task: tuple) -> EpisodeStats:
    """Task ``(spec, env_id, env_kwargs, first_seed, count, deterministic[, reuse_env])`` ->
    EpisodeStats. ``reuse_env`` (default False): run on an env an earlier chunk left in this
    process (a pool worker's), and leave it for the next; results are the same either way."""
    spec, env_id, env_kwargs, start, count, deterministic = task[:6]
    reuse = bool(task[6]) if len(task) > 6 else False
    with blas_threads(1):
        if spec.kind == "learnt":
            _single_threaded_torch()
        with _chunk_env(env_id, env_kwargs, reuse) as env:
            policy = spec.build(env)
            stats = evaluate_on_env(policy, env, count, start, deterministic)
    return EpisodeStats(**{**stats.__dict__, "env": env_id, "env_kwargs": dict(env_kwargs)})


def join_stats(parts: list[EpisodeStats]) -> EpisodeStats:
    """Concatenate per-chunk statistics (in the given order)."""
    if not parts:
        raise ValueError("parts is empty: nothing to join")
    arrays = {m: np.concatenate([getattr(p, m) for p in parts]) for m in ("seeds",) + METRICS}
    return EpisodeStats(policy=parts[0].policy, env=parts[0].env, env_kwargs=parts[0].env_kwargs, **arrays)


def evaluate_parallel(spec: PolicySpec, env_id: str, n_episodes: int, seed: int,
                      env_kwargs: dict | None = None, executor: Any = None, n_chunks: int | None = None,
                      deterministic: bool = True, progress: bool = False) -> EpisodeStats:
    """Evaluate ``spec`` on ``n_episodes`` seeds from ``seed`` (see the module docstring).

    ``executor=None`` runs in this process; ``n_chunks`` defaults, for a pool that exposes its
    size (``_max_workers``), to chunks of at most :data:`CHUNK_EPISODES` episodes and at least
    4 per worker (small chunks keep both workers busy to the end on a shared machine; a worker
    reuses its env from chunk to chunk, so a chunk costs little more than its episodes), else
    one per 10 episodes.
    """
    if not isinstance(spec, PolicySpec):
        raise TypeError(f"spec={spec!r} is invalid: must be a PolicySpec (agents.policy_spec.policy_spec)")
    for name, value, low in (("n_episodes", n_episodes, 1), ("seed", seed, 0)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ValueError(f"{name}={value!r} is invalid: must be an integer >= {low}")
    kwargs = dict(env_kwargs or {})
    seeds = list(range(seed, seed + n_episodes))
    if executor is None:
        try:
            stats = evaluate_chunk((spec, env_id, kwargs, seed, n_episodes, deterministic))
        except KeyboardInterrupt:
            raise EvaluationInterrupted(None, n_episodes, spec.name) from None
        return _recorded(stats)
    if n_chunks is None:
        workers = getattr(executor, "_max_workers", None)
        if isinstance(workers, int) and workers > 0:
            n_chunks = max(4 * workers, -(-n_episodes // CHUNK_EPISODES))
        else:
            n_chunks = max(1, n_episodes // 10)
    if isinstance(n_chunks, bool) or not isinstance(n_chunks, (int, np.integer)) or n_chunks < 1:
        raise ValueError(f"n_chunks={n_chunks!r} is invalid: must be an integer >= 1")
    parts = chunk(seeds, min(int(n_chunks), n_episodes))
    tasks = [(spec, env_id, kwargs, p[0], len(p), deterministic, True) for p in parts]
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_episodes, unit="episode", desc=spec.name, leave=False)
    done: dict[int, EpisodeStats] = {}

    def keep(i: int, stats: EpisodeStats) -> None:
        done[i] = stats
        if bar is not None:
            bar.update(len(stats))

    try:
        run_tasks(evaluate_chunk, tasks, executor, progress=False, on_result=keep)
    except KeyboardInterrupt:
        partial = join_stats([done[i] for i in sorted(done)]) if done else None
        raise EvaluationInterrupted(partial, n_episodes, spec.name) from None
    finally:
        if bar is not None:
            bar.close()
        if executor_kind(executor) != "processes":
            _close_idle_envs()          # chunks that ran in this process leave no env behind
    return _recorded(join_stats([done[i] for i in range(len(tasks))]))


def _recorded(stats: EpisodeStats) -> EpisodeStats:
    record = _RECORD.get()
    if record is not None:
        record.append(stats)
    return stats


def _close_idle_envs() -> None:
    """Close the envs this process keeps for later chunks."""
    with _IDLE_LOCK:
        envs = [e for idle in _IDLE_ENVS.values() for e in idle]
        _IDLE_ENVS.clear()
    for e in envs:
        e.close()


__all__ = ["evaluate_parallel", "evaluate_chunk", "join_stats", "select_seeds", "recording",
           "EvaluationInterrupted", "CHUNK_EPISODES"]
