"""``tunnelgym optimise``: tune a heuristic's parameters with optuna under common random numbers
(code in :mod:`agents.optimise`); the result is a JSON that evaluate and bench take as a policy."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from .cli_types import nonneg_int, pos_int

OPTIMISE_HELP = "tune a heuristic's parameters (optuna TPE or CMA-ES, same seeds every trial)"
OPTIMISE_DESCRIPTION = (
    "Search the parameters of a parametric heuristic to minimise the mean episode cost over the reset "
    "seeds S..S+N-1 (the same for every trial: common random numbers), with optuna's TPE or CMA-ES "
    "sampler; the episodes of each trial run on a local process pool or a Dask cluster. Writes the "
    "result as JSON (--out), which `tunnelgym evaluate --policy FILE` and `tunnelgym bench --policies "
    "FILE` accept. Check a tuned heuristic on other seeds: the search overfits its own episodes.")


def add_optimise_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--heuristic", required=True, metavar="NAME",
                   help="speed-restriction, threshold-maintenance, preventive-grouting or practice-rules")
    p.add_argument("--env", default="tunnelgym/TunnelMaintenanceSmall-v1", metavar="ID",
                   help="environment id (default: %(default)s)")
    p.add_argument("--trials", type=pos_int, default=50, metavar="N", help="trials (default: 50)")
    p.add_argument("--episodes", type=pos_int, default=50, metavar="N", help="episodes per trial (default: 50)")
    p.add_argument("--seed", type=nonneg_int, default=0, metavar="S", help="first reset seed (default: 0)")
    p.add_argument("--params", default=None, metavar="A,B,...",
                   help="comma-separated parameter names to search (default: all but capacity)")
    p.add_argument("--sampler", choices=("tpe", "cmaes"), default="tpe", help="optuna sampler (default: tpe)")
    p.add_argument("--horizon-months", type=pos_int, default=None, metavar="M",
                   help="episode length in months (default: the id's, 120)")
    p.add_argument("--scenario", default=None, metavar="NAME_OR_FILE", help="scenario preset or YAML file")
    p.add_argument("--workers", type=pos_int, default=None, metavar="N", help="worker processes (default: all cores)")
    p.add_argument("--dask", default=None, metavar="ADDRESS", help="run the episodes on a Dask cluster")
    p.add_argument("--out", required=True, metavar="FILE", help="result JSON (written atomically)")


def run_optimise(args: argparse.Namespace) -> int:
    from agents.optimise import optimise_heuristic
    from solver.sweeps.parallel import make_executor

    kw: dict[str, Any] = {}
    if args.horizon_months is not None:
        kw["horizon_months"] = args.horizon_months
    if args.scenario is not None:
        kw["scenario"] = args.scenario
    params = None if args.params is None else [p.strip() for p in args.params.split(",") if p.strip()]
    with make_executor(workers=args.workers, dask_address=args.dask) as ex:
        res = optimise_heuristic(args.heuristic, args.env, args.trials, args.episodes, args.seed, env_kwargs=kw,
                                 params_to_search=params, executor=ex, sampler=args.sampler,
                                 progress=sys.stderr.isatty())
    res.to_json(args.out)
    sys.stdout.write(f"{args.heuristic}: mean cost {res.default_value:.4g} (defaults) -> {res.best_value:.4g} "
                     f"(tuned, {args.trials} trials x {args.episodes} episodes, seeds {args.seed}.."
                     f"{args.seed + args.episodes - 1})\n")
    for k, v in res.best_params.items():
        sys.stdout.write(f"  {k} = {v:g}\n")
    sys.stdout.write(f"written to {args.out}\n")
    return 0
