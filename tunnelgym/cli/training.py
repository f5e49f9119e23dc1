"""``tunnelgym train``: PPO or MaskablePPO on a tunnelgym env, with checkpoints and resume.

The training code lives in :mod:`agents.training` (imported when the command runs, so the
environments never import the agents).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..json_output import json_safe
from ._common import EXIT_DIVERGED
from .options import add_executor_args, check_executor_args, nonneg_int, pos_int

TRAIN_HELP = "train a PPO or MaskablePPO maintenance policy (checkpoints, --resume, tensorboard)"
TRAIN_DESCRIPTION = (
    "Train PPO (stable-baselines3) or MaskablePPO (sb3-contrib) on a tunnelgym environment. "
    "Hyperparameters come from agents/hyperparams/<algo>.yml keyed by env id, or --hyperparams "
    "FILE of the same form. Writes to --out: run.json, checkpoints/ (every --checkpoint-freq "
    "steps, on Ctrl-C and at the end), eval.csv (mean cost over fixed evaluation seeds every "
    "--eval-freq steps: the learning curve), best.{json,safetensors}, policy.{json,safetensors} "
    "(load with --policy PATH in evaluate/bench), tb/ (tensorboard --logdir OUT/tb). An "
    "interrupted run continues with the same command plus --resume.")


def add_train_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--algo", required=True, choices=("ppo", "maskable-ppo", "ppo-lagrangian",
                                                     "maskable-ppo-lagrangian"),
                   help="algorithm; the -lagrangian ones keep the incidents per episode under --cost-limit "
                        "with a learnt Lagrange multiplier (its curve in eval.csv and lagrangian.json)")
    p.add_argument("--cost-limit", type=float, default=None, metavar="C",
                   help="with a -lagrangian algorithm: the budget of incidents per episode (>= 0)")
    p.add_argument("--env", default="tunnelgym/TunnelMaintenanceSmall-v1", metavar="ID",
                   help="environment id (default: %(default)s)")
    p.add_argument("--timesteps", type=pos_int, default=None, metavar="N",
                   help="total env steps (default: n_timesteps of the hyperparameter entry; rounded up "
                        "to whole rollouts of n_steps x n_envs)")
    p.add_argument("--seed", type=nonneg_int, default=0, metavar="S", help="training seed (default: 0)")
    p.add_argument("--seeds", default=None, metavar="LIST",
                   help="train one run per seed instead (e.g. 0-4 or 0,2,5-7), each in --out/seed-<k>, "
                        "resumed where it stopped, on --workers local processes or --dask; writes "
                        "--out/seeds.json (final evaluation cost per seed, mean and CI) and "
                        "--out/learning_curves.png")
    p.add_argument("--n-envs", type=pos_int, default=None, metavar="K",
                   help="vectorised envs (default: n_envs of the hyperparameter entry, 8)")
    p.add_argument("--out", required=True, metavar="DIR", help="run directory")
    p.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --out")
    p.add_argument("--hyperparams", default=None, metavar="FILE",
                   help="hyperparameter YAML keyed by env id (default: the shipped one)")
    p.add_argument("--horizon-months", type=pos_int, default=None, metavar="M",
                   help="episode length in months (default: the id's, 120)")
    p.add_argument("--scenario", default=None, metavar="NAME_OR_FILE",
                   help="scenario preset or YAML file (default: the env's default)")
    p.add_argument("--pretrain", default=None, metavar="NAME_OR_PATH",
                   help="clone this policy (heuristic name, tuned-heuristic or policy file) before PPO starts")
    p.add_argument("--pretrain-episodes", type=pos_int, default=200, metavar="N",
                   help="demonstration episodes for --pretrain, reset seeds from 200000 (default: %(default)s)")
    p.add_argument("--pretrain-epochs", type=pos_int, default=20, metavar="N",
                   help="passes over the demonstrations (default: %(default)s)")
    p.add_argument("--pretrain-dagger", type=nonneg_int, default=0, metavar="ROUNDS",
                   help="DAgger rounds after cloning: the clone plays --pretrain-episodes episodes, the "
                        "--pretrain policy labels them, the clone is refitted (default: %(default)s)")
    p.add_argument("--init-from", default=None, metavar="POLICY_JSON",
                   help="start from a saved policy's weights (same algorithm and architecture; a "
                        "SectionPolicy may come from an env with another number of sections)")
    p.add_argument("--eval-freq", type=nonneg_int, default=20_000, metavar="N",
                   help="evaluate every N steps, 0: only at the end (default: %(default)s)")
    p.add_argument("--eval-episodes", type=pos_int, default=10, metavar="N",
                   help="episodes per evaluation (default: %(default)s)")
    p.add_argument("--eval-seed", type=nonneg_int, default=100_000, metavar="S",
                   help="first evaluation reset seed (default: %(default)s)")
    p.add_argument("--checkpoint-freq", type=pos_int, default=20_000, metavar="N",
                   help="checkpoint every N steps (default: %(default)s)")
    p.add_argument("--vec", choices=("dummy", "subproc"), default="dummy",
                   help="DummyVecEnv (one process) or SubprocVecEnv (default: %(default)s)")
    p.add_argument("--torch-threads", type=pos_int, default=None, metavar="N",
                   help="torch intra-op threads (default: torch's)")
    p.add_argument("--no-tensorboard", action="store_true", help="no tensorboard logs")
    p.add_argument("--json", action="store_true", help="print one JSON object at the end")
    add_executor_args(p.add_argument_group("where the runs train (--workers and --dask with --seeds)"),
                      "seeds' runs", workers_note="at most one per seed")


def _algo_of(args: argparse.Namespace) -> str:
    """The training algorithm of ``--algo`` (a -lagrangian name trains its base algorithm with
    ``--cost-limit``, which it needs and no other algorithm takes)."""
    lagrangian = args.algo.endswith("-lagrangian")
    if lagrangian and args.cost_limit is None:
        raise ValueError(f"--algo {args.algo} needs --cost-limit C (incidents per episode)")
    if not lagrangian and args.cost_limit is not None:
        raise ValueError(f"--cost-limit is for --algo ppo-lagrangian or maskable-ppo-lagrangian, not {args.algo}")
    if args.cost_limit is not None and not args.cost_limit >= 0:
        raise ValueError(f"--cost-limit {args.cost_limit!r} is out of range: must be >= 0 (incidents per episode)")
    return args.algo.removesuffix("-lagrangian")


def _train_kwargs(args: argparse.Namespace, env_kwargs: dict) -> dict:
    """The keyword arguments of :func:`agents.training.train` that the options set (all but the
    algorithm, env, timesteps, seed, output and resume)."""
    return dict(cost_limit=args.cost_limit, n_envs=args.n_envs, hyperparams=args.hyperparams, env_kwargs=env_kwargs,
                eval_freq=args.eval_freq, eval_episodes=args.eval_episodes, eval_seed=args.eval_seed,
                checkpoint_freq=args.checkpoint_freq, vec=args.vec, tensorboard=not args.no_tensorboard,
                torch_threads=args.torch_threads, pretrain=args.pretrain,
                pretrain_episodes=args.pretrain_episodes, pretrain_epochs=args.pretrain_epochs,
                pretrain_dagger=args.pretrain_dagger, init_from=args.init_from)


def run_train_seeds(args: argparse.Namespace, env_kwargs: dict) -> int:
    """``train --seeds LIST``: one run per seed (:func:`agents.training_seeds.train_seeds`)."""
    from agents.training_seeds import parse_seeds, train_seeds, write_summary
    from solver.sweeps.parallel import default_workers, make_executor

    seeds = parse_seeds(args.seeds)
    check_executor_args(args)
    workers = min(args.workers if args.workers is not None else default_workers(), len(seeds))
    if args.resume:
        raise ValueError("--resume is implied with --seeds: every seed's run continues where it stopped")
    kw = _train_kwargs(args, env_kwargs)
    if kw["torch_threads"] is None:
        kw["torch_threads"] = 1
    try:
        with make_executor(workers, args.dask, mp_context="spawn") as ex:
            records = train_seeds(_algo_of(args), args.env, seeds, args.out, executor=ex,
                                  timesteps=args.timesteps, **kw)
    except KeyboardInterrupt:
        write_summary(args.out)
        print(f"tunnelgym: interrupted: every run keeps its checkpoints in {args.out}/seed-<k>; the same "
              f"command continues them", file=sys.stderr)
        raise
    summary = json.loads((Path(args.out) / "seeds.json").read_text())
    out = {"out": str(args.out), "runs": records, "summary": summary}
    if args.json:
        print(json.dumps(json_safe(out)))
        return 0
    for r in summary["runs"]:
        sys.stdout.write(f"seed {r['seed']:>3}  {r['timesteps']:>9} steps  final mean cost {r['final_mean_cost']:.4g}"
                         f"  best {r['best_mean_cost']:.4g}  ({r['run_dir']})\n")
    if "ci_low" in summary:
        sys.stdout.write(f"mean final cost over {summary['n_runs']} seeds {summary['mean_final_cost']:.4g}, "
                         f"95 % CI [{summary['ci_low']:.4g}, {summary['ci_high']:.4g}] (t interval over seeds)\n")
    sys.stdout.write(f"written: {args.out}/seeds.json, {args.out}/learning_curves.png\n")
    return 0


def run_train(args: argparse.Namespace) -> int:
    from agents.training import TrainingDivergedError, train

    kw = {}
    if args.horizon_months is not None:
        kw["horizon_months"] = args.horizon_months
    if args.scenario is not None:
        kw["scenario"] = args.scenario
    if args.seeds is not None:
        try:
            return run_train_seeds(args, kw)
        except TrainingDivergedError as exc:
            print(f"tunnelgym: error: {exc}", file=sys.stderr)
            return EXIT_DIVERGED
    try:
        r = train(_algo_of(args), args.env, args.timesteps, args.seed, args.out, resume=args.resume,
                  progress=not args.no_progress, **_train_kwargs(args, kw))
    except KeyboardInterrupt:
        print(f"tunnelgym: checkpoint written to {args.out}/checkpoints; continue with the same command "
              f"and --resume", file=sys.stderr)
        raise
    except TrainingDivergedError as exc:
        print(f"tunnelgym: error: {exc}", file=sys.stderr)
        return EXIT_DIVERGED  # the CLI's exit code of a numerical blow-up
    last = r.learning_curve[-1] if r.learning_curve else {}
    out = {"run_dir": str(r.run_dir), "policy": str(r.policy_path),
           "best": str(r.best_path) if r.best_path else None, "timesteps": r.timesteps,
           "wall_time_s": r.wall_time_s, "env_steps_per_s": r.env_steps_per_s,
           "eval_mean_cost": last.get("mean_cost")}
    if args.json:
        print(json.dumps(json_safe(out)))
        return 0
    w = max(len(k) for k in out)
    for k, v in out.items():
        sys.stdout.write(f"{k:<{w}}  {v:.4g}\n" if isinstance(v, float) else f"{k:<{w}}  {v}\n")
    return 0
