"""Speed of the maintenance environments (prints Markdown tables for docs/speed.md).

* steps per second on one core with the fast evaluator, Small / standard / Large ids, random
  actions (works included), and the share of a step spent in the evaluator and in the
  settlement -> rail map (settlement sum, rail map, shims: ``_update_profiles``; timed by
  wrapping them in the same run); against a baseline in the
  same run: the same env judging every step with ``FastEvaluator.evaluate_rows`` on the wheels'
  full profiles (the evaluator path before :class:`solver.fast.LineEvaluator`);
* the evaluation harness's loop (:mod:`agents.evaluation`): episodes of the
  threshold-maintenance heuristic (its actions recorded once, then replayed) on the base env
  with ``lean_info`` on (the harness's infos), each reset by its seed, ms per step with the resets included,
  against the same evaluate_rows baseline replaying the same actions in the same run;
* the full time-domain evaluator: seconds per step of the Small env;
* a vector env of 8 standard envs (gymnasium AsyncVectorEnv, 8 processes) on the machine's
  cores, against 8 envs stepped one after another in one process in the same run, with the
  default info and with ``info_profiles=False`` (no per-section profile arrays in ``info``).

Every timing is repeated (``--repeat``, interleaved) and reported as the median with the
range; ratios are taken within a repetition. On a shared machine read the ratios, not the
absolute figures.

Usage: python benchmarks/bench_env.py [--steps N] [--episodes E] [--repeat R] [--quick] [--no-vector]
       [--no-full]
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import tunnelgym  # noqa: E402,F401

IDS = ("tunnelgym/TunnelMaintenanceSmall-v1", "tunnelgym/TunnelMaintenance-v1",
       "tunnelgym/TunnelMaintenanceLarge-v1")
NO_STOP = {"safety": {"terminate_on_incident": False}}


class _Timer:
    """Wrap a callable and add up its wall time."""

    def __init__(self, fn: Callable[..., Any]) -> None:
        self.fn, self.total = fn, 0.0

    def __call__(self, *a: Any, **k: Any) -> Any:
        t = time.perf_counter()
        try:
            return self.fn(*a, **k)
        finally:
            self.total += time.perf_counter() - t


def _actions(env: gym.Env, n: int, seed: int = 0) -> list[np.ndarray]:
    env.action_space.seed(seed)
    return [env.action_space.sample() for _ in range(n)]


def _make_fast(env_id: str, n_steps: int, baseline: bool):
    """A warmed-up env (compiled, evaluator caches filled) and its action sequence."""
    env = gym.make(env_id, scenario=NO_STOP)
    u = env.unwrapped
    if baseline:
        u._judge_sections = u._judge_sections_reference
    env.reset(seed=0)
    acts = _actions(env, n_steps)
    for a in acts[:40]:  # warm-up: compile, fill the evaluator's caches
        env.step(a)
    for a in acts[:40]:
        env.step(np.where(np.arange(a.size) % 2 == 0, u.n_levels - 1, a))   # all restricted
    return env, acts


def _run_fast(env: gym.Env, acts: list[np.ndarray]) -> dict:
    u = env.unwrapped
    env.reset(seed=1)
    ev = rm = None
    if u._judge_sections.__func__ is type(u)._judge_sections:
        le = u.line_evaluator
        name = "peaks_line" if hasattr(type(le), "peaks_line") else "evaluate_line"  # the env's call
        ev = _Timer(getattr(type(le), name).__get__(le))
        setattr(le, name, ev)
    rm = u._update_profiles = _Timer(type(u)._update_profiles.__get__(u))   # settlement -> rail
    t0 = time.perf_counter()
    resets = 0
    for a in acts:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
            resets += 1
    wall = time.perf_counter() - t0
    del u._update_profiles
    if ev is not None:
        delattr(u.line_evaluator, name)
    n = len(acts)
    return {"ms_per_step": 1e3 * wall / n, "evaluator_share": (ev.total / wall) if ev else np.nan,
            "rail_map_share": rm.total / wall, "resets": resets}


def bench_fast(env_id: str, n_steps: int, repeat: int) -> dict:
    """The env with the fast path and the baseline env, run in turn ``repeat`` times."""
    new, acts = _make_fast(env_id, n_steps, baseline=False)
    base, _ = _make_fast(env_id, n_steps, baseline=True)
    runs_new, runs_base = [], []
    for _ in range(repeat):
        runs_base.append(_run_fast(base, acts))
        runs_new.append(_run_fast(new, acts))
    ms = np.array([r["ms_per_step"] for r in runs_new])
    ms_base = np.array([r["ms_per_step"] for r in runs_base])
    return {"id": env_id, "n_sections": new.unwrapped.n_sections, "ms": ms, "ms_base": ms_base,
            "ratio": ms / ms_base,
            "evaluator_share": float(np.median([r["evaluator_share"] for r in runs_new])),
            "rail_map_share": float(np.median([r["rail_map_share"] for r in runs_new]))}


def _episode_env(env_id: str, baseline: bool) -> gym.Env:
    env = gym.make(env_id, info_profiles=False)
    env.unwrapped.lean_info = True          # as agents.evaluation steps the base env
    if baseline:
        env.unwrapped._judge_sections = env.unwrapped._judge_sections_reference
    return env


def _heuristic_actions(env_id: str, n_episodes: int, seed: int) -> list[list[np.ndarray]]:
    """The threshold-maintenance heuristic's actions of ``n_episodes`` episodes (reset seeds
    seed + i), each until it ends or the registered time limit."""
    from agents.heuristics import make_heuristic

    env = _episode_env(env_id, False)
    u = env.unwrapped
    limit = u.horizon_months
    pol = make_heuristic("threshold-maintenance", env)
    out = []
    for ep in range(n_episodes):
        obs, _ = u.reset(seed=seed + ep)
        acts = []
        for _ in range(limit):
            a, _ = pol.predict(obs, action_masks=u.action_masks())
            acts.append(a)
            obs, _, term, trunc, _ = u.step(a)
            if term or trunc:
                break
        out.append(acts)
    return out


def _replay(env: gym.Env, episodes: list[list[np.ndarray]], seed: int) -> float:
    """ms per step of replaying the episodes on the base env, resets (by seed) included."""
    u = env.unwrapped
    t0 = time.perf_counter()
    for ep, acts in enumerate(episodes):
        u.reset(seed=seed + ep)
        for a in acts:
            u.step(a)
    return 1e3 * (time.perf_counter() - t0) / sum(len(a) for a in episodes)


def bench_episodes(env_id: str, n_episodes: int, repeat: int, seed: int = 1000) -> dict:
    """The evaluation harness's loop: heuristic episodes replayed on the env and on the
    evaluate_rows baseline, in turn ``repeat`` times."""
    episodes = _heuristic_actions(env_id, n_episodes, seed)
    new, base = _episode_env(env_id, False), _episode_env(env_id, True)
    _replay(new, episodes[:2], seed)     # warm-up: compile, fill the caches
    _replay(base, episodes[:2], seed)
    ms, ms_base = [], []
    for _ in range(repeat):
        ms_base.append(_replay(base, episodes, seed))
        ms.append(_replay(new, episodes, seed))
    ms, ms_base = np.array(ms), np.array(ms_base)
    return {"id": env_id, "n_sections": new.unwrapped.n_sections, "ms": ms, "ms_base": ms_base,
            "ratio": ms / ms_base, "steps": float(np.mean([len(a) for a in episodes]))}


def bench_full(n_steps: int) -> dict:
    env = gym.make(IDS[0], evaluator="full", scenario=NO_STOP)
    env.reset(seed=0)
    acts = [a * 0 for a in _actions(env, n_steps + 1)]
    env.step(acts[0])  # warm-up
    t0 = time.perf_counter()
    for a in acts[1:]:
        env.step(a)
    wall = time.perf_counter() - t0
    env.close()
    return {"s_per_step": wall / n_steps}


def _vector_fns(n_envs: int, **kw):
    return [lambda: gym.make("tunnelgym:" + IDS[1], scenario=NO_STOP, **kw) for _ in range(n_envs)]


def _time_async(n_envs: int, acts: list[np.ndarray], **kw) -> float:
    venv = gym.vector.AsyncVectorEnv(_vector_fns(n_envs, **kw), context="spawn")
    try:
        venv.reset(seed=list(range(n_envs)))
        for a in acts[:20]:
            venv.step(a)
        t0 = time.perf_counter()
        for a in acts:
            venv.step(a)
        return time.perf_counter() - t0
    finally:
        venv.close()


def _time_serial(n_envs: int, acts: list[np.ndarray]) -> float:
    envs = [f() for f in _vector_fns(n_envs)]
    for k, e in enumerate(envs):
        e.reset(seed=k)
    for a in acts[:20]:
        for k, e in enumerate(envs):
            e.step(a[k])
    t1 = time.perf_counter()
    for a in acts:
        for k, e in enumerate(envs):
            _, _, term, trunc, _ = e.step(a[k])
            if term or trunc:
                e.reset()
    return time.perf_counter() - t1


def bench_vector(n_envs: int, n_steps: int, repeat: int) -> dict:
    env = _vector_fns(1)[0]()
    env.action_space.seed(0)
    acts = [np.stack([env.action_space.sample() for _ in range(n_envs)]) for _ in range(n_steps)]
    env.close()
    rows = []
    for _ in range(repeat):
        serial = _time_serial(n_envs, acts)
        full = _time_async(n_envs, acts)
        light = _time_async(n_envs, acts, info_profiles=False)
        rows.append((serial, full, light))
    serial, full, light = (np.array(c) for c in zip(*rows))
    k = n_envs * n_steps
    return {"n_envs": n_envs, "cores": os.cpu_count(), "serial": k / serial, "async": k / full,
            "async_light": k / light, "speedup": serial / full, "speedup_light": serial / light}


def _fmt(a: np.ndarray, spec: str = ".3f") -> str:
    a = np.asarray(a, float)
    if a.size == 1:
        return format(float(a[0]), spec)
    med, lo, hi = (format(float(v), spec) for v in (np.median(a), a.min(), a.max()))
    return f"{med} ({lo}-{hi})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, allow_abbrev=False)
    ap.add_argument("--steps", type=int, default=2000,
                    help="steps per env and repetition (default 2000)")
    ap.add_argument("--episodes", type=int, default=20,
                    help="heuristic episodes per env and repetition (default 20; 0: skip)")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions, interleaved (default 3)")
    ap.add_argument("--quick", action="store_true", help="fewer steps (a smoke run)")
    ap.add_argument("--no-vector", action="store_true", help="skip the vector-env benchmark")
    ap.add_argument("--no-full", action="store_true", help="skip the full evaluator")
    args = ap.parse_args()
    n = 100 if args.quick else args.steps
    rep = 1 if args.quick else max(1, args.repeat)
    rows = [bench_fast(i, n, rep) for i in IDS]
    base = float(np.median(rows[1]["ms"]))
    print(f"{n} random-action steps per env, {rep} repetition(s): median (range)\n")
    print("| env | sections | ms per step | steps/s | ratio to standard | in evaluator "
          "| in rail map | ratio to the evaluate_rows baseline (same run) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| `{r['id'].split('/')[1]}` | {r['n_sections']} | {_fmt(r['ms'])} | "
              f"{1e3 / np.median(r['ms']):.0f} | {np.median(r['ms']) / base:.2f} | "
              f"{100 * r['evaluator_share']:.0f} % | {100 * r['rail_map_share']:.0f} % | "
              f"{_fmt(r['ratio'], '.2f')} (baseline {_fmt(r['ms_base'])} ms) |")
    n_ep = 3 if args.quick else max(0, args.episodes)
    if n_ep:
        print(f"\nthreshold-maintenance episodes as the evaluation harness runs them (base env, "
              f"lean_info, resets included), {n_ep} per env, {rep} repetition(s)\n")
        print("| env | sections | steps per episode | ms per step | ratio to the evaluate_rows "
              "baseline (same run) |")
        print("|---|---|---|---|---|")
        for env_id in IDS:
            r = bench_episodes(env_id, n_ep, rep)
            print(f"| `{r['id'].split('/')[1]}` | {r['n_sections']} | {r['steps']:.1f} | "
                  f"{_fmt(r['ms'])} | {_fmt(r['ratio'], '.2f')} (baseline {_fmt(r['ms_base'])} "
                  f"ms) |")
    if not args.no_full:
        full = bench_full(2 if args.quick else 5)
        small = float(np.median(rows[0]["ms"])) / 1e3
        print(f"\nfull evaluator, Small env: {full['s_per_step']:.2f} s per step "
              f"({full['s_per_step'] / small:.0f}x the fast evaluator's step in the same run)")
    if not args.no_vector:
        vec = bench_vector(8, 50 if args.quick else 300, rep)
        print(f"\nAsyncVectorEnv of {vec['n_envs']} standard envs on {vec['cores']} cores: "
              f"{_fmt(vec['async'], '.0f')} env-steps/s, with info_profiles=False "
              f"{_fmt(vec['async_light'], '.0f')}; the same 8 stepped in turn in one process: "
              f"{_fmt(vec['serial'], '.0f')} env-steps/s (speed-up {_fmt(vec['speedup'], '.2f')}x, "
              f"{_fmt(vec['speedup_light'], '.2f')}x)")


if __name__ == "__main__":
    main()
