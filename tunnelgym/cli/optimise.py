"""``tunnelgym optimise``: tune a heuristic's parameters with optuna under common random numbers
(code in :mod:`agents.optimise`); the result is a JSON that evaluate and bench take as a policy."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from .options import add_executor_args, check_executor_args, nonneg_int, pos_int, show_progress

OPTIMISE_HELP = "tune a heuristic's parameters (optuna TPE or CMA-ES, same seeds every trial), check them on new seeds"
OPTIMISE_DESCRIPTION = (
    "Search the parameters of a parametric heuristic to minimise the mean episode cost over the reset "
    "seeds S..S+N-1 (the same for every trial: common random numbers), with optuna's TPE or CMA-ES "
    "sampler; the episodes of each trial run on a local process pool or a Dask cluster. The tuned "
    "parameters and the defaults are then evaluated on the tuning seeds and on the validation seeds "
    "V..V+M-1, which must be disjoint from them (and neither set may meet the benchmark's seeds "
    "1000..1999 or the training evaluations' from 100000): mean cost with its 95 % CI, incidents per "
    "episode, and the paired difference tuned - defaults on the validation seeds. With --storage the "
    "study lives in an optuna RDB storage that several processes or machines share (each runs its "
    "--trials). Writes the result as JSON (--out), which `tunnelgym evaluate --policy FILE` and "
    "`tunnelgym bench --policies FILE` accept.")
#: defaults of --validation-seed / --validation-episodes / --episodes (agents.optimise's
#: DEFAULT_VALIDATION_SEED, DEFAULT_VALIDATION_EPISODES, DEFAULT_TUNING_EPISODES, where their
#: sources are; not imported, so that the parser is built without the agents)
VALIDATION_SEED = 10_000
VALIDATION_EPISODES = 1000
TUNING_EPISODES = 200


def add_optimise_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--heuristic", required=True, metavar="NAME",
                   help="speed-restriction, threshold-maintenance, preventive-grouting, practice-rules or "
                        "index-guard")
    p.add_argument("--env", default="tunnelgym/TunnelMaintenanceSmall-v1", metavar="ID",
                   help="environment id (default: %(default)s)")
    p.add_argument("--trials", type=pos_int, default=50, metavar="N", help="trials (default: 50)")
    p.add_argument("--episodes", type=pos_int, default=TUNING_EPISODES, metavar="N",
                   help="episodes per trial (default: %(default)s)")
    p.add_argument("--seed", type=nonneg_int, default=0, metavar="S",
                   help="first reset seed of the tuning episodes (default: 0)")
    p.add_argument("--params", default=None, metavar="A,B,...",
                   help="comma-separated parameter names to search (default: all but capacity)")
    p.add_argument("--sampler", choices=("tpe", "cmaes"), default="tpe", help="optuna sampler (default: tpe)")
    p.add_argument("--horizon-months", type=pos_int, default=None, metavar="M",
                   help="episode length in months (default: the id's, 120)")
    p.add_argument("--scenario", default=None, metavar="NAME_OR_FILE", help="scenario preset or YAML file")
    p.add_argument("--out", required=True, metavar="FILE", help="result JSON (written atomically)")
    add_executor_args(p.add_argument_group("run"), "episodes")
    add_validation_and_study_arguments(p.add_argument_group("validation and shared study"))


def add_validation_and_study_arguments(g: argparse._ArgumentGroup) -> None:
    """``--validation-seed``, ``--validation-episodes``, ``--storage``, ``--study-name``."""
    g.add_argument("--validation-seed", type=nonneg_int, default=VALIDATION_SEED, metavar="V",
                   help="first reset seed of the validation episodes, disjoint from the tuning seeds "
                        "(default: %(default)s)")
    g.add_argument("--validation-episodes", type=pos_int, default=VALIDATION_EPISODES, metavar="M",
                   help="validation episodes for the tuned parameters and the defaults (default: %(default)s)")
    g.add_argument("--storage", default=None, metavar="URL",
                   help="optuna RDB storage of the study, shared by every process given the same URL and "
                        "study name: sqlite:///study.db or a database server's URL, e.g. "
                        "postgresql://user:password@host/db (default: none, the study lives in memory)")
    g.add_argument("--study-name", default=None, metavar="NAME",
                   help="the study's name in --storage (default: made of the heuristic, the env id, "
                        "--seed and --episodes)")


def run_optimise(args: argparse.Namespace) -> int:
    from agents.optimise import check_seed_sets, optimise_heuristic
    from solver.sweeps.parallel import make_executor

    kw: dict[str, Any] = {}
    if args.horizon_months is not None:
        kw["horizon_months"] = args.horizon_months
    if args.scenario is not None:
        kw["scenario"] = args.scenario
    params = None if args.params is None else [p.strip() for p in args.params.split(",") if p.strip()]
    check_seed_sets(args.seed, args.episodes, args.validation_seed, args.validation_episodes)
    check_executor_args(args)
    with make_executor(workers=args.workers, dask_address=args.dask) as ex:
        res = optimise_heuristic(args.heuristic, args.env, args.trials, args.episodes, args.seed, env_kwargs=kw,
                                 params_to_search=params, executor=ex, sampler=args.sampler,
                                 progress=show_progress(args),
                                 validation_seed=args.validation_seed, validation_episodes=args.validation_episodes,
                                 storage=args.storage, study_name=args.study_name)
    res.to_json(args.out)
    sys.stdout.write(report(res))
    sys.stdout.write(f"written to {args.out}\n")
    return 0


def _ci(s: dict, key: str = "mean_cost", low: str = "ci_low", high: str = "ci_high") -> str:
    lo, hi = s[low], s[high]
    return f"{s[key]:.4g}" + ("" if lo is None or hi is None else f" [{lo:.4g}, {hi:.4g}]")


def report(res: Any) -> str:
    """The text ``tunnelgym optimise`` prints for an :class:`agents.optimise.OptimisationResult`."""
    last = res.seed + res.n_episodes - 1
    study = f", study {res.study_name!r}" if res.study_name else ""
    lines = [f"{res.heuristic}: mean cost {res.default_value:.4g} (defaults) -> {res.best_value:.4g} "
             f"(tuned, {res.n_trials} trials x {res.n_episodes} episodes, seeds {res.seed}..{last}{study})"]
    lines += [f"  {k} = {v:g}" for k, v in res.best_params.items()]
    lines.append("cost per episode [95 % CI], incidents per episode [95 % CI]:")
    sets = [("tuning", f"seeds {res.seed}..{last}", res.tuning)]
    if res.validation is not None:
        sets.append(("validation", f"seeds {res.validation_seed}..{res.validation_seed + res.validation_episodes - 1}",
                     res.validation))
    for what, seeds, block in sets:
        if block is None:
            continue
        for who in ("best", "default"):
            s = block[who]
            label = "tuned" if who == "best" else "defaults"
            lines.append(f"  {what:<10} {label:<8} {_ci(s)}, incidents "
                         f"{_ci(s, 'mean_safety_incidents', 'safety_incidents_ci_low', 'safety_incidents_ci_high')}"
                         f" ({seeds})")
    if res.validation is not None:
        d = res.validation["difference"]
        lines.append(f"  validation tuned - defaults (paired): cost {_ci(d['cost'], 'mean')}, incidents "
                     f"{_ci(d['safety_incidents'], 'mean')}")
        within = res.validation_within_tuning_ci
        if within is not None:
            lines.append("  the tuned parameters' validation cost is " + ("within" if within else "outside")
                         + " the 95 % CI of their tuning cost")
    return "\n".join(lines) + "\n"
