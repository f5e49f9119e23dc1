"""``tunnelgym bench``: every heuristic, the tuned heuristics and the shipped learnt policies on
the same seeds, as a Markdown table, a CSV, a JSON and a plot (code in :mod:`agents.bench`)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from .cli_types import nonneg_int, pos_int

BENCH_HELP = "benchmark all policies on the same seeds (Markdown, CSV, JSON, plot)"
BENCH_DESCRIPTION = (
    "Evaluate every heuristic, the shipped tuned heuristics and the shipped learnt policies for --env "
    "(or the --policies given) on the reset seeds S..S+N-1, and report per episode the mean cost, the "
    "safety incidents and the months run, each with its 95 % bootstrap CI, the share of episodes with an "
    "incident with its 95 % Wilson score interval, comfort exceedances, restrictions and works, and each "
    "policy's mean paired difference to the best heuristic with its CI. --out DIR writes bench.md, "
    "bench.csv, bench.json and bench.png (cost and incidents per episode); --json prints the rows as a "
    "JSON list.")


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
    p.add_argument("--workers", type=pos_int, default=None, metavar="N", help="worker processes (default: all cores)")
    p.add_argument("--dask", default=None, metavar="ADDRESS", help="run the episodes on a Dask cluster")
    p.add_argument("--out", default=None, metavar="DIR", help="write bench.md, bench.csv, bench.json, bench.png")
    p.add_argument("--json", action="store_true", help="print the rows as one JSON list")


def run_bench(args: argparse.Namespace) -> int:
    import gymnasium as gym

    import tunnelgym  # noqa: F401
    from agents.bench import markdown_table, write_bench
    from agents.bench import run_bench as bench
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
    with make_executor(workers=args.workers, dask_address=args.dask) as ex:
        rows = bench(args.env, args.episodes, args.seed, env_kwargs=kw, policies=policies, executor=ex,
                     progress=sys.stderr.isatty())
    if args.out is not None:
        paths = write_bench(rows, args.out, args.env, args.seed)
        print(f"tunnelgym: wrote {', '.join(str(p) for p in paths.values())}", file=sys.stderr)
    if args.json:
        from .cli import _json_safe

        print(json.dumps(_json_safe(rows)))
    else:
        sys.stdout.write(markdown_table(rows, args.env, args.seed))
    return 0
