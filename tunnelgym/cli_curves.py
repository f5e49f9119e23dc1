"""``tunnelgym curves``: learning curves of training runs, with reference policies on the same
evaluation seeds (code in :mod:`agents.learning_curves`)."""

from __future__ import annotations

import argparse
import sys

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
