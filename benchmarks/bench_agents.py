"""Speed of training and evaluation (prints Markdown tables for docs/speed.md).

* PPO / MaskablePPO training throughput: env steps per second of ``model.learn`` with K envs
  (DummyVecEnv in one process, and SubprocVecEnv), against the baseline of the same K envs
  stepped with random actions in one process in the same run (the env's own cost), and where
  the time of ``learn`` goes: rollouts (the envs' steps, VecNormalize, the policy's forward
  passes, the action masks, the rest: buffers, tensors, callbacks) and updates (forward passes
  of ``evaluate_actions``, the rest: backward passes, clipping, optimiser steps);
* heuristic evaluation (``threshold-maintenance``): episodes per second of ``evaluate_parallel``
  in-process and on a pool of all cores, the time that makes for 10,000 episodes (extrapolated
  from --episodes), against the baseline of the env alone in the same run: the same episodes'
  resets and steps with their actions replayed on the bare env in one process (no policy, no
  harness, no wrappers).

Every figure comes with the 1-minute load average when it was measured; on a shared machine
compare the ratios. Usage: python benchmarks/bench_agents.py [--env ID] [--n-envs 8]
[--timesteps 16384] [--eval-env ID] [--episodes 400] [--only training|evaluation]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import tempfile
import time
from collections import defaultdict

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import tunnelgym  # noqa: E402,F401
from agents.parallel_evaluation import evaluate_parallel  # noqa: E402
from agents.policy_spec import policy_spec  # noqa: E402
from agents.training import load_hyperparameters, make_training_env, train  # noqa: E402
from solver.sweeps.parallel import default_workers, make_executor  # noqa: E402

#: the budget of the Lagrangian rows (incidents per episode; the throughput does not depend on it)
LAGRANGIAN_COST_LIMIT = 0.1


def _load() -> float:
    return os.getloadavg()[0]


def bench_random_steps(env_id: str, n_envs: int, n_steps: int) -> float:
    """Env steps/s of ``n_envs`` envs stepped in one process with random actions."""
    venv = make_training_env(env_id, n_envs, 0)
    venv.reset()
    rng = np.random.default_rng(0)
    nvec = venv.action_space.nvec
    for _ in range(20):
        venv.step(rng.integers(0, nvec, size=(n_envs, nvec.size)))
    t = time.perf_counter()
    for _ in range(n_steps // n_envs):
        venv.step(rng.integers(0, nvec, size=(n_envs, nvec.size)))
    dt = time.perf_counter() - t
    venv.close()
    return (n_steps // n_envs) * n_envs / dt


class _Timers:
    """Wall time spent in chosen methods (patched on their classes while :meth:`patched` is on)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)

    def _wrap(self, key: str, fn):
        seconds = self.seconds

        def timed(*args, **kwargs):
            t = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                seconds[key] += time.perf_counter() - t

        return timed

    @contextlib.contextmanager
    def patched(self, targets: list[tuple[type, str, str]]):
        saved = []
        try:
            for owner, attr, key in targets:
                if attr in owner.__dict__:
                    saved.append((owner, attr, owner.__dict__[attr]))
                    setattr(owner, attr, self._wrap(key, owner.__dict__[attr]))
            yield self
        finally:
            for owner, attr, fn in reversed(saved):
                setattr(owner, attr, fn)


def _split_targets() -> list[tuple[type, str, str]]:
    from sb3_contrib import MaskablePPO
    from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
    from stable_baselines3 import PPO
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    return [(OnPolicyAlgorithm, "collect_rollouts", "rollout"), (MaskablePPO, "collect_rollouts", "rollout"),
            (PPO, "train", "update"), (MaskablePPO, "train", "update"),
            (ActorCriticPolicy, "forward", "forward"), (MaskableActorCriticPolicy, "forward", "forward"),
            (ActorCriticPolicy, "evaluate_actions", "update_forward"),
            (MaskableActorCriticPolicy, "evaluate_actions", "update_forward"),
            (DummyVecEnv, "step_wait", "env"), (SubprocVecEnv, "step_wait", "env"),
            (DummyVecEnv, "env_method", "masks"), (SubprocVecEnv, "env_method", "masks"),
            (VecNormalize, "step_wait", "vecnormalize")]


def bench_training(algo: str, env_id: str, n_envs: int, timesteps: int, vec: str,
                   cost_limit: float | None = None) -> tuple[float, dict, float]:
    """(env steps/s, {part: share of learn's wall time}, load) of a short training run
    (``cost_limit``: the Lagrangian variant with that budget of incidents per episode)."""
    hp = load_hyperparameters(algo, env_id)
    d = tempfile.mkdtemp(prefix="bench_train_")
    timers = _Timers()
    load = _load()
    try:
        with timers.patched(_split_targets()):
            r = train(algo, env_id, timesteps, 0, d, n_envs=n_envs, hyperparams=hp, eval_freq=0, cost_limit=cost_limit,
                      eval_episodes=1, checkpoint_freq=10 ** 9, vec=vec, progress=False,
                      tensorboard=False, torch_threads=1)
    finally:
        shutil.rmtree(d, ignore_errors=True)
    s, wall = timers.seconds, r.wall_time_s
    parts = {"env": s["env"], "vecnormalize": max(0.0, s["vecnormalize"] - s["env"]),
             "forward": s["forward"], "masks": s["masks"]}
    parts["rollout_other"] = max(0.0, s["rollout"] - sum(parts.values()))
    parts["update_forward"] = s["update_forward"]
    parts["update_backward"] = max(0.0, s["update"] - s["update_forward"])
    parts["other"] = max(0.0, wall - s["rollout"] - s["update"])
    return r.env_steps_per_s, {k: v / wall for k, v in parts.items()}, load


def _recorded_actions(env_id: str, name: str, seeds: range) -> list[list[np.ndarray]]:
    import gymnasium as gym

    from agents.heuristics import make_heuristic

    env = gym.make(env_id)
    pol = make_heuristic(name, env)
    out = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        acts = []
        while True:
            a, _ = pol.predict(obs, action_masks=env.unwrapped.action_masks())
            acts.append(a)
            obs, _, term, trunc, _ = env.step(a)
            if term or trunc:
                break
        out.append(acts)
    env.close()
    return out


def bench_env_alone(env_id: str, actions: list[list[np.ndarray]], first_seed: int) -> float:
    """Episodes/s of the bare env (no wrappers) resetting and stepping the recorded actions."""
    import gymnasium as gym

    base = gym.make(env_id, info_profiles=False).unwrapped
    base.lean_info = True                   # the infos the harness asks for
    base.reset(seed=first_seed)
    t = time.perf_counter()
    for i, acts in enumerate(actions):
        base.reset(seed=first_seed + i)
        for a in acts:
            base.step(a)
    dt = time.perf_counter() - t
    base.close()
    return len(actions) / dt


def bench_evaluation(env_id: str, episodes: int, repeats: int = 2) -> list[tuple[str, float, float, float]]:
    """[(where, episodes/s, ratio to the env alone, load)]: the env alone, in-process and on a
    pool of all cores, each the best of ``repeats`` interleaved runs."""
    name = "threshold-maintenance"
    spec = policy_spec(name)
    n_in = max(episodes // 4, 1)
    actions = _recorded_actions(env_id, name, range(n_in))
    evaluate_parallel(spec, env_id, 2, 0)  # warm-up (compilation cache)
    w = default_workers()
    best: dict[str, tuple[float, float]] = {}

    def keep(where: str, eps: float, load: float) -> None:
        if where not in best or eps > best[where][0]:
            best[where] = (eps, load)

    with make_executor(workers=w) as ex:
        evaluate_parallel(spec, env_id, w, 0, executor=ex, n_chunks=w)  # start the workers
        for _ in range(repeats):
            load = _load()
            keep("env alone (replayed actions), 1 process", bench_env_alone(env_id, actions, 0), load)
            load = _load()
            t = time.perf_counter()
            evaluate_parallel(spec, env_id, n_in, 0)
            keep("harness in-process", n_in / (time.perf_counter() - t), load)
            load = _load()
            t = time.perf_counter()
            evaluate_parallel(spec, env_id, episodes, 0, executor=ex)
            keep(f"harness, pool of {w}", episodes / (time.perf_counter() - t), load)
    alone = best["env alone (replayed actions), 1 process"][0]
    return [(where, eps, eps / alone, load) for where, (eps, load) in best.items()]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="tunnelgym/TunnelMaintenance-v1")
    ap.add_argument("--eval-env", default="tunnelgym/TunnelMaintenance-v1")
    ap.add_argument("--n-envs", type=int, default=8)
    ap.add_argument("--timesteps", type=int, default=16384)
    ap.add_argument("--episodes", type=int, default=400)
    ap.add_argument("--only", choices=("training", "evaluation"), default=None)
    args = ap.parse_args()

    if args.only != "evaluation":
        load = _load()
        base = bench_random_steps(args.env, args.n_envs, args.timesteps // 2)
        print(f"Training on `{args.env}`, {args.n_envs} envs, {args.timesteps} steps, {default_workers()} cores "
              f"(baseline: the same envs stepped with random actions in one process, {base:.0f} steps/s, "
              f"load {load:.1f}); shares of `learn`'s wall time:\n")
        print("| algorithm | vec env | env steps/s | ratio to random stepping | load | envs' steps "
              "| VecNormalize | policy forward | masks | rollout rest | update forward | update backward + step "
              "| other |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
        runs = [(algo, vec, None) for algo in ("ppo", "maskable-ppo") for vec in ("dummy", "subproc")]
        runs += [(algo, "dummy", LAGRANGIAN_COST_LIMIT) for algo in ("ppo", "maskable-ppo")]
        for algo, vec, cost_limit in runs:
            sps, parts, load = bench_training(algo, args.env, args.n_envs, args.timesteps, vec, cost_limit)
            name = algo if cost_limit is None else f"{algo}-lagrangian (cost limit {cost_limit:g})"
            shares = " | ".join(f"{100 * parts[k]:.0f} %" for k in (
                "env", "vecnormalize", "forward", "masks", "rollout_other", "update_forward",
                "update_backward", "other"))
            print(f"| {name} | {vec} | {sps:.0f} | {sps / base:.2f} | {load:.1f} | {shares} |")
    if args.only != "training":
        print(f"\nHeuristic evaluation (threshold-maintenance) on `{args.eval_env}`, 120-month episodes "
              f"(baseline: the env alone, the same episodes' actions replayed on the bare env):\n")
        print("| where | episodes/s | ratio to the env alone | 10,000 episodes (extrapolated) | load |")
        print("|---|---|---|---|---|")
        for where, eps, ratio, load in bench_evaluation(args.eval_env, args.episodes):
            print(f"| {where} | {eps:.2f} | {ratio:.2f} | {10_000 / eps / 60:.1f} min | {load:.1f} |")


if __name__ == "__main__":
    main()
