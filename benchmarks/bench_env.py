"""Speed of the maintenance environments (prints Markdown tables for the README).

* steps per second on one core with the fast evaluator, Small / standard / Large ids, random
  actions (works included), and the share of a step spent in the evaluator and in the
  settlement -> rail map (timed by wrapping them in the same run);
* the full time-domain evaluator: seconds per step of the Small env;
* a vector env of 8 standard envs (gymnasium AsyncVectorEnv, 8 processes) on the machine's
  cores, against 8 envs stepped one after another in one process in the same run.

Usage: python benchmarks/bench_env.py [--steps N] [--quick]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import tunnelgym  # noqa: E402,F401

IDS = ("tunnelgym/TunnelMaintenanceSmall-v0", "tunnelgym/TunnelMaintenance-v0",
       "tunnelgym/TunnelMaintenanceLarge-v0")


class _Timer:
    """Wrap a callable and add up its wall time."""

    def __init__(self, fn):
        self.fn, self.total = fn, 0.0

    def __call__(self, *a, **k):
        t = time.perf_counter()
        try:
            return self.fn(*a, **k)
        finally:
            self.total += time.perf_counter() - t


def _actions(env, n, seed=0):
    env.action_space.seed(seed)
    return [env.action_space.sample() for _ in range(n)]


def bench_fast(env_id: str, n_steps: int) -> dict:
    env = gym.make(env_id, scenario={"safety": {"terminate_on_incident": False}})
    u = env.unwrapped
    env.reset(seed=0)
    acts = _actions(env, n_steps)
    for a in acts[:20]:  # warm-up: compile, fill the evaluator's caches
        env.step(a)
    env.reset(seed=1)
    ev = _Timer(u.evaluator.evaluate_rows)
    u._evaluator = type("E", (), {"evaluate_rows": ev})()
    op = u.rail_operator
    rm = _Timer(op.apply)
    u._rail_op = type("R", (), {"apply": rm})()
    t0 = time.perf_counter()
    resets = 0
    for a in acts:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
            resets += 1
    wall = time.perf_counter() - t0
    return {"id": env_id, "n_sections": u.n_sections, "ms_per_step": 1e3 * wall / n_steps,
            "steps_per_s": n_steps / wall, "evaluator_share": ev.total / wall,
            "rail_map_share": rm.total / wall, "resets": resets}


def bench_full(n_steps: int) -> dict:
    env = gym.make(IDS[0], evaluator="full", scenario={"safety": {"terminate_on_incident": False}})
    env.reset(seed=0)
    acts = [a * 0 for a in _actions(env, n_steps + 1)]
    env.step(acts[0])  # warm-up
    t0 = time.perf_counter()
    for a in acts[1:]:
        env.step(a)
    wall = time.perf_counter() - t0
    env.close()
    return {"s_per_step": wall / n_steps}


def bench_vector(n_envs: int, n_steps: int) -> dict:
    fns = [lambda: gym.make("tunnelgym:" + IDS[1], scenario={"safety": {"terminate_on_incident": False}})
           for _ in range(n_envs)]
    venv = gym.vector.AsyncVectorEnv(fns, context="spawn")
    venv.reset(seed=list(range(n_envs)))
    venv.action_space.seed(0)
    acts = [venv.action_space.sample() for _ in range(n_steps)]
    for a in acts[:10]:
        venv.step(a)
    t0 = time.perf_counter()
    for a in acts:
        venv.step(a)
    wall = time.perf_counter() - t0
    venv.close()
    # baseline in the same run: the same 8 envs stepped in turn in this process
    envs = [f() for f in fns]
    for k, e in enumerate(envs):
        e.reset(seed=k)
    for a in acts[:10]:
        for k, e in enumerate(envs):
            e.step(a[k])
    t1 = time.perf_counter()
    for a in acts:
        for k, e in enumerate(envs):
            _, _, term, trunc, _ = e.step(a[k])
            if term or trunc:
                e.reset()
    serial = time.perf_counter() - t1
    return {"n_envs": n_envs, "steps_per_s": n_envs * n_steps / wall,
            "serial_steps_per_s": n_envs * n_steps / serial, "speedup": serial / wall,
            "cores": os.cpu_count()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, allow_abbrev=False)
    ap.add_argument("--steps", type=int, default=2000, help="steps per env (default 2000)")
    ap.add_argument("--quick", action="store_true", help="fewer steps (a smoke run)")
    args = ap.parse_args()
    n = 100 if args.quick else args.steps
    rows = [bench_fast(i, n) for i in IDS]
    base = rows[1]["ms_per_step"]
    print("| env | sections | ms per step | steps/s | ratio to standard | in evaluator | in rail map |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| `{r['id'].split('/')[1]}` | {r['n_sections']} | {r['ms_per_step']:.3f} | "
              f"{r['steps_per_s']:.0f} | {r['ms_per_step'] / base:.2f} | "
              f"{100 * r['evaluator_share']:.0f} % | {100 * r['rail_map_share']:.0f} % |")
    full = bench_full(2 if args.quick else 5)
    small = rows[0]["ms_per_step"] / 1e3
    print(f"\nfull evaluator, Small env: {full['s_per_step']:.2f} s per step "
          f"({full['s_per_step'] / small:.0f}x the fast evaluator's step in the same run)")
    vec = bench_vector(8, 50 if args.quick else 300)
    print(f"\nAsyncVectorEnv of {vec['n_envs']} standard envs on {vec['cores']} cores: "
          f"{vec['steps_per_s']:.0f} env-steps/s; the same 8 stepped in turn in one process: "
          f"{vec['serial_steps_per_s']:.0f} env-steps/s (speed-up {vec['speedup']:.2f}x)")


if __name__ == "__main__":
    main()
