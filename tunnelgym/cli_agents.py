"""``tunnelgym evaluate``: a maintenance policy over many episodes on fixed seeds.

The policies live in :mod:`agents` (imported when the command runs; the import direction
agents -> tunnelgym -> solver holds for every module the environments load).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from .cli_types import add_executor_args, check_executor_args, nonneg_int, pos_int, show_progress

EVALUATE_HELP = "evaluate a maintenance policy over many episodes (mean cost with a 95 %% CI)"
EVALUATE_DESCRIPTION = (
    "Run a maintenance policy (heuristic, tuned heuristic or saved learnt policy) on a tunnelgym "
    "environment for N episodes with reset seeds S, S+1, ..., S+N-1 (the same seeds for every "
    "policy, so differences are paired) and "
    "print the mean total cost (reward unit of the scenario, million CNY by default) with its "
    "standard error and 95 % bootstrap confidence interval; safety incidents per episode (95 % "
    "bootstrap CI), the share of episodes with an incident (95 % Wilson score interval) and the "
    "months run per episode (95 % bootstrap CI); comfort exceedances, restricted section-months "
    "and works per episode. With --against, also the mean paired differences of cost and of "
    "incidents per episode to another policy with their 95 % CIs. Interrupted (Ctrl-C), it prints "
    "the same for the episodes that finished and exits with 130.")


def add_evaluate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", required=True, metavar="NAME_OR_PATH",
                   help="a heuristic (do-nothing, speed-restriction, threshold-maintenance, "
                        "preventive-grouting, practice-rules), optionally with parameters "
                        "(speed-restriction:fraction=0.95), a shipped policy's name, or a JSON file: a "
                        "saved learnt policy (tunnelgym train writes OUT/policy.json) or a tuned heuristic")
    p.add_argument("--env", default="tunnelgym/TunnelMaintenanceSmall-v1", metavar="ID",
                   help="environment id (default: %(default)s)")
    p.add_argument("--episodes", type=pos_int, default=100, metavar="N",
                   help="number of episodes (default: %(default)s)")
    p.add_argument("--seed", type=nonneg_int, default=0, metavar="S",
                   help="first reset seed, >= 0 (default: %(default)s)")
    p.add_argument("--horizon-months", type=pos_int, default=None, metavar="M",
                   help="episode length in months (default: the id's, 120)")
    p.add_argument("--scenario", default=None, metavar="NAME_OR_FILE",
                   help="scenario preset or YAML file (default: the env's default)")
    p.add_argument("--against", default=None, metavar="NAME_OR_PATH",
                   help="also evaluate this policy on the same seeds and report the paired "
                        "difference (policy - against)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_executor_args(p.add_argument_group("run"), "episodes", workers_note="1 below 20 episodes")


def _seed_ranges(seeds: Any) -> str:
    """``[0, 1, 2, 5, 6]`` -> ``"0..2, 5..6"``."""
    vals = sorted(int(s) for s in seeds)
    spans: list[list[int]] = []
    for v in vals:
        if spans and v == spans[-1][1] + 1:
            spans[-1][1] = v
        else:
            spans.append([v, v])
    return ", ".join(f"{a}" if a == b else f"{a}..{b}" for a, b in spans)


def _evaluate(name: str, env_id: str, kw: dict[str, Any], episodes: int, seed: int, executor: Any,
              progress: bool = False):
    import gymnasium as gym

    from agents.parallel_evaluation import evaluate_parallel
    from agents.policy_spec import policy_spec

    spec = policy_spec(name)
    probe = gym.make(env_id, **kw)
    try:
        spec.build(probe)  # fails here, before any worker starts, for a policy of another env
    finally:
        probe.close()
    return evaluate_parallel(spec, env_id, episodes, seed, env_kwargs=kw, executor=executor,
                             progress=progress)


def run_evaluate(args: argparse.Namespace) -> int:
    import gymnasium as gym

    import tunnelgym  # noqa: F401  (registers the ids)
    from agents.evaluation import paired_difference, summarize
    from agents.parallel_evaluation import EvaluationInterrupted, select_seeds

    if args.env not in gym.registry:
        ids = sorted(i for i in gym.registry if i.startswith("tunnelgym/"))
        raise ValueError(f"--env {args.env!r} is not a registered id: must be one of {ids}")
    kw: dict[str, Any] = {}
    if args.horizon_months is not None:
        kw["horizon_months"] = args.horizon_months
    if args.scenario is not None:
        kw["scenario"] = args.scenario
    from solver.sweeps.parallel import make_executor

    check_executor_args(args)
    workers = args.workers if args.workers is not None else (None if args.episodes >= 20 else 1)
    progress = show_progress(args)
    stats = base = None
    interrupted: EvaluationInterrupted | None = None
    try:
        with make_executor(workers=workers, dask_address=args.dask) as ex:
            stats = _evaluate(args.policy, args.env, kw, args.episodes, args.seed, ex, progress)
            if args.against is not None:
                base = _evaluate(args.against, args.env, kw, args.episodes, args.seed, ex, progress)
    except EvaluationInterrupted as exc:  # report the episodes that finished
        interrupted = exc
        if stats is None:
            stats = exc.partial
        else:
            base = exc.partial
        if stats is None:
            raise
    out = summarize(stats, seed=args.seed)
    out.update(policy=args.policy, env=args.env, seed=args.seed)
    if interrupted is not None:
        out.update(interrupted=True, n_episodes_requested=args.episodes)
    if base is not None:
        paired = select_seeds(stats, base.seeds) if len(base) < len(stats) else stats
        d = paired_difference(paired, base, seed=args.seed)
        di = paired_difference(paired, base, metric="safety_incidents", seed=args.seed)
        b = summarize(base, seed=args.seed)
        out["against"] = {"policy": args.against, "mean_cost": b["mean_cost"],
                          "mean_difference": d["mean"], "ci_low": d["ci_low"], "ci_high": d["ci_high"],
                          "mean_safety_incidents": b["mean_safety_incidents"],
                          "safety_incidents_difference": di["mean"],
                          "safety_incidents_difference_ci_low": di["ci_low"],
                          "safety_incidents_difference_ci_high": di["ci_high"]}
    if base is not None and interrupted is not None:
        out["against"]["n_episodes"] = len(base)
    if args.json:
        from .cli import _json_safe

        print(json.dumps(_json_safe(out)))
        return _interrupted_exit(interrupted)
    episodes = (f"{out['n_episodes']} ({args.seed}..{args.seed + args.episodes - 1})" if len(stats) == args.episodes
                else f"{out['n_episodes']} of {args.episodes}, interrupted (seeds {_seed_ranges(stats.seeds)})")
    rows = [("policy", out["policy"]), ("env", out["env"]),
            ("episodes (seeds)", episodes),
            ("mean cost", f"{out['mean_cost']:.4g} +- {out['se_cost']:.2g} (SE), 95 % CI "
                          f"[{out['ci_low']:.4g}, {out['ci_high']:.4g}]"),
            ("safety incidents / episode", f"{out['mean_safety_incidents']:.3g}, 95 % CI "
                                           f"[{out['safety_incidents_ci_low']:.3g}, "
                                           f"{out['safety_incidents_ci_high']:.3g}]"),
            ("episodes with an incident", f"{100 * out['incident_fraction']:.3g} %, 95 % CI (Wilson) "
                                          f"[{100 * out['incident_fraction_ci_low']:.3g}, "
                                          f"{100 * out['incident_fraction_ci_high']:.3g}] %"),
            ("months run / episode", f"{out['mean_months']:.4g}" + (
                "" if out["months_ci_low"] == out["months_ci_high"] == out["mean_months"] else
                f", 95 % CI [{out['months_ci_low']:.4g}, {out['months_ci_high']:.4g}]")),
            ("comfort exceedances / episode", f"{out['mean_comfort_exceedances']:.3g}"),
            ("restricted section-months / episode", f"{out['mean_restricted_section_months']:.3g}"),
            ("works / episode", f"{out['mean_works']:.3g}")]
    if "against" in out:
        a = out["against"]
        if interrupted is not None:
            rows.append((f"episodes of {a['policy']}",
                         f"{len(base)} of {args.episodes} (the differences: on these seeds)"))
        rows.append((f"cost difference vs {a['policy']} (paired)",
                     f"{a['mean_difference']:.4g}, 95 % CI [{a['ci_low']:.4g}, {a['ci_high']:.4g}]"))
        rows.append((f"incidents / episode difference vs {a['policy']} (paired)",
                     f"{a['safety_incidents_difference']:.3g}, 95 % CI [{a['safety_incidents_difference_ci_low']:.3g}, "
                     f"{a['safety_incidents_difference_ci_high']:.3g}]"))
    w = max(len(k) for k, _ in rows)
    for k, v in rows:
        sys.stdout.write(f"{k:<{w}}  {v}\n")
    sys.stdout.write("(costs in the scenario's reward unit, million CNY by default)\n")
    return _interrupted_exit(interrupted)


def _interrupted_exit(exc: BaseException | None) -> int:
    """0, or after an interruption its message on stderr and 130 (as :func:`tunnelgym.cli.main`)."""
    if exc is None:
        return 0
    print(f"tunnelgym: interrupted: {exc}; the summary covers the episodes that finished", file=sys.stderr)
    return 130
