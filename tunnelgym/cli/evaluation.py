"""The commands that evaluate policies: ``tunnelgym evaluate`` (one policy, or two paired, over
many episodes on fixed seeds), ``tunnelgym bench`` (every heuristic, the tuned heuristics and the
shipped learnt policies on the same seeds: Markdown, CSV, JSON and a plot; :mod:`agents.bench`)
and ``tunnelgym curves`` (learning curves of training runs with reference policies on the same
evaluation seeds; :mod:`agents.learning_curves`).

The policies live in :mod:`agents` (imported when a command runs; the import direction
agents -> tunnelgym -> solver holds for every module the environments load).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from ..json_output import json_safe
from ._common import interrupted_exit, seed_ranges
from .options import add_executor_args, check_executor_args, nonneg_int, pos_int, show_progress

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


def _env_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """The env kwargs of ``--horizon-months`` and ``--scenario``, after checking that ``--env`` is a
    registered id (ValueError naming the registered tunnelgym ids)."""
    import gymnasium as gym

    import tunnelgym  # noqa: F401  (registers the ids)

    if args.env not in gym.registry:
        ids = sorted(i for i in gym.registry if i.startswith("tunnelgym/"))
        raise ValueError(f"--env {args.env!r} is not a registered id: must be one of {ids}")
    kw: dict[str, Any] = {}
    if args.horizon_months is not None:
        kw["horizon_months"] = args.horizon_months
    if args.scenario is not None:
        kw["scenario"] = args.scenario
    return kw


def run_evaluate(args: argparse.Namespace) -> int:
    from agents.evaluation import paired_difference, summarize
    from agents.parallel_evaluation import EvaluationInterrupted, select_seeds

    kw = _env_kwargs(args)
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
        print(json.dumps(json_safe(out)))
        return interrupted_exit(interrupted)
    episodes = (f"{out['n_episodes']} ({args.seed}..{args.seed + args.episodes - 1})" if len(stats) == args.episodes
                else f"{out['n_episodes']} of {args.episodes}, interrupted (seeds {seed_ranges(stats.seeds)})")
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
    return interrupted_exit(interrupted)


# ----------------------------------------------------------------------------- bench
BENCH_HELP = "benchmark all policies on the same seeds (Markdown, CSV, JSON, plot)"
BENCH_DESCRIPTION = (
    "Evaluate every heuristic, the shipped tuned heuristics and the shipped learnt policies for --env "
    "(or the --policies given) on the reset seeds S..S+N-1, and report per episode the mean cost, the "
    "safety incidents and the months run, each with its 95 % bootstrap CI, the share of episodes with an "
    "incident with its 95 % Wilson score interval, comfort exceedances, restrictions and works, and each "
    "policy's mean paired difference to the best heuristic with its CI. --out DIR writes bench.md, "
    "bench.csv, bench.json and bench.png (cost and incidents per episode); --json prints the rows as a "
    "JSON list. Interrupted (Ctrl-C), it prints the mean cost and incidents with their CIs of the episodes "
    "that finished, writes nothing and exits with 130.")


def add_bench_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--env", default="tunnelgym/TunnelMaintenanceSmall-v1", metavar="ID",
                   help="environment id (default: %(default)s)")
    p.add_argument("--episodes", type=pos_int, default=100, metavar="N", help="episodes per policy (default: 100)")
    p.add_argument("--seed", type=nonneg_int, default=0, metavar="S", help="first reset seed (default: 0)")
    p.add_argument("--horizon-months", type=pos_int, default=None, metavar="M",
                   help="episode length in months (default: the id's, 120)")
    p.add_argument("--scenario", default=None, metavar="NAME_OR_FILE", help="scenario preset or YAML file")
    p.add_argument("--policies", default=None, metavar="A,B,...",
                   help="comma-separated policy names or files instead of the default set")
    p.add_argument("--out", default=None, metavar="DIR", help="write bench.md, bench.csv, bench.json, bench.png")
    p.add_argument("--json", action="store_true", help="print the rows as one JSON list")
    add_executor_args(p.add_argument_group("run"), "episodes")


def run_bench(args: argparse.Namespace) -> int:
    from agents.bench import markdown_table, write_bench
    from agents.bench import run_bench as bench
    from agents.parallel_evaluation import EvaluationInterrupted, recording
    from solver.sweeps.parallel import make_executor

    kw = _env_kwargs(args)
    policies = None
    if args.policies is not None:
        policies = [p.strip() for p in args.policies.split(",") if p.strip()]
        if not policies:
            raise ValueError(f"--policies {args.policies!r} names no policy")
    check_executor_args(args)
    with recording() as done:
        try:
            with make_executor(workers=args.workers, dask_address=args.dask) as ex:
                rows = bench(args.env, args.episodes, args.seed, env_kwargs=kw, policies=policies, executor=ex,
                             progress=show_progress(args))
        except EvaluationInterrupted as exc:
            return _report_interrupted(list(done) + ([exc.partial] if exc.partial is not None else []), args)
    if args.out is not None:
        paths = write_bench(rows, args.out, args.env, args.seed)
        print(f"tunnelgym: wrote {', '.join(str(p) for p in paths.values())}", file=sys.stderr)
    if args.json:
        print(json.dumps(json_safe(rows)))
    else:
        sys.stdout.write(markdown_table(rows, args.env, args.seed))
    return 0


def _report_interrupted(finished: list[Any], args: argparse.Namespace) -> int:
    """The episodes that finished before an interruption, per policy (mean cost, incidents and the
    share of episodes with one, with their 95 % CIs), on stdout (``--json``: a JSON list); 130."""
    from agents.evaluation import summarize

    rows = []
    for st in finished:
        s = summarize(st, seed=args.seed)
        s["seeds"] = seed_ranges(st.seeds)
        rows.append(s)
    if args.json:
        print(json.dumps(json_safe([{**r, "interrupted": True} for r in rows])))
    elif rows:
        out = [f"Interrupted benchmark on `{args.env}`: the episodes that finished of {args.episodes} per policy; "
               "cost in M CNY per episode; 95 % CIs: bootstrap, Wilson score for the episodes with an incident.", "",
               "| policy | episodes | seeds | mean cost [95 % CI] | incidents / ep. [95 % CI] | "
               "episodes with an incident [95 % CI] |", "|---|---:|---|---:|---:|---:|"]
        for r in rows:
            out.append(f"| {r['policy']} | {r['n_episodes']} | {r['seeds']} | {r['mean_cost']:.4g} "
                       f"[{r['ci_low']:.4g}, {r['ci_high']:.4g}] | {r['mean_safety_incidents']:.3g} "
                       f"[{r['safety_incidents_ci_low']:.3g}, {r['safety_incidents_ci_high']:.3g}] | "
                       f"{100 * r['incident_fraction']:.3g} % [{100 * r['incident_fraction_ci_low']:.3g}, "
                       f"{100 * r['incident_fraction_ci_high']:.3g}] % |")
        sys.stdout.write("\n".join(out) + "\n")
    complete = sum(len(st) == args.episodes for st in finished)
    print(f"tunnelgym: interrupted: {complete} of the policies evaluated on all {args.episodes} episodes, "
          f"{len(finished) - complete} in part; the table covers the episodes that finished"
          + ("; nothing written to --out" if args.out is not None else ""), file=sys.stderr)
    return 130


# ----------------------------------------------------------------------------- curves
CURVES_HELP = "plot learning curves of training runs against reference policies"
CURVES_DESCRIPTION = (
    "Plot the mean evaluation cost of each training run (its eval.csv) against env steps, the mean over "
    "runs, and each --reference policy evaluated on the same evaluation episodes as a horizontal line.")


def add_curves_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("runs", nargs="+", metavar="RUN_DIR", help="run directories written by tunnelgym train")
    p.add_argument("--out", required=True, metavar="PNG", help="figure file")
    p.add_argument("--reference", action="append", default=[], metavar="NAME_OR_PATH",
                   help="a policy drawn as a line at its mean cost on the runs' evaluation seeds "
                        "(repeatable; default: none)")
    p.add_argument("--title", default=None, help="figure title")


def run_curves(args: argparse.Namespace) -> int:
    import tunnelgym  # noqa: F401
    from agents.learning_curves import common_eval_setup, load_runs, plot_learning_curves
    from agents.parallel_evaluation import evaluate_parallel
    from agents.policy_spec import policy_spec

    runs = load_runs(args.runs)
    refs = {}
    if args.reference:
        env_id, kw, seed, n = common_eval_setup(runs)
        for name in args.reference:
            spec = policy_spec(name)
            refs[spec.name] = float(evaluate_parallel(spec, env_id, n, seed, env_kwargs=kw).cost.mean())
    path = plot_learning_curves(runs, args.out, refs, args.title)
    print(f"tunnelgym: wrote {path}", file=sys.stderr)
    for k, v in refs.items():
        sys.stdout.write(f"{k}: {v:.4g}\n")
    for r in runs:
        sys.stdout.write(f"{r['dir']}: last {r['mean_cost'][-1]:.4g} at {int(r['timesteps'][-1])} steps, "
                         f"best {r['mean_cost'].min():.4g}\n")
    return 0
