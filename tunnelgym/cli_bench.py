"""``tunnelgym bench``: every heuristic, the tuned heuristics and the shipped learnt policies on
the same seeds, as a Markdown table, a CSV, a JSON and a plot (code in :mod:`agents.bench`)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from .cli_types import add_executor_args, check_executor_args, nonneg_int, pos_int, show_progress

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
    import gymnasium as gym

    import tunnelgym  # noqa: F401
    from agents.bench import markdown_table, write_bench
    from agents.bench import run_bench as bench
    from agents.parallel_evaluation import EvaluationInterrupted, recording
    from solver.sweeps.parallel import make_executor

    if args.env not in gym.registry:
        ids = sorted(i for i in gym.registry if i.startswith("tunnelgym/"))
        raise ValueError(f"--env {args.env!r} is not a registered id: must be one of {ids}")
    kw: dict[str, Any] = {}
    if args.horizon_months is not None:
        kw["horizon_months"] = args.horizon_months
    if args.scenario is not None:
        kw["scenario"] = args.scenario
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
        from .cli import _json_safe

        print(json.dumps(_json_safe(rows)))
    else:
        sys.stdout.write(markdown_table(rows, args.env, args.seed))
    return 0


def _report_interrupted(finished: list[Any], args: argparse.Namespace) -> int:
    """The episodes that finished before an interruption, per policy (mean cost, incidents and the
    share of episodes with one, with their 95 % CIs), on stdout (``--json``: a JSON list); 130."""
    from agents.evaluation import summarize

    from .cli_agents import _seed_ranges

    rows = []
    for st in finished:
        s = summarize(st, seed=args.seed)
        s["seeds"] = _seed_ranges(st.seeds)
        rows.append(s)
    if args.json:
        from .cli import _json_safe

        print(json.dumps(_json_safe([{**r, "interrupted": True} for r in rows])))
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
