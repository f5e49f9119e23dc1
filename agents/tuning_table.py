"""A table of tuned heuristics: tuning cost against validation cost, from ``tunnelgym optimise`` files.

::

    python -m agents.tuning_table agents/policies/tuned-*.json --out results/v1/tuning.md

One row per :class:`agents.optimise.OptimisationResult` file: the heuristic, the env id, trials x
episodes per trial, the tuned parameters' mean cost per episode on the tuning seeds and on the
validation seeds (each with its 95 % bootstrap CI), whether the validation mean lies within the
tuning CI (the test of a search that fitted its own episodes), the optimism validation - tuning
mean, the defaults' validation cost, the paired difference tuned - defaults on the validation
seeds (95 % CI) and the optimism of that gain,

    (V_tuned - V_defaults) - (T_tuned - T_defaults),

the validation gain less the tuning gain: the same comparison on both seed sets, so the sets'
own difference of difficulty (which moves the defaults' cost as much as the tuned one's) drops
out and what is left is the search's fit to its own episodes.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Sequence

from solver.atomic_io import atomic_write_text

from .optimise import OptimisationResult

__all__ = ["tuning_rows", "tuning_markdown", "main"]

HEADER = ("| file | heuristic | env | trials x episodes | tuning cost [95 % CI] | validation cost [95 % CI] "
          "| within | validation - tuning | defaults, validation | tuned - defaults, validation [95 % CI] "
          "| tuned - defaults, tuning | optimism of the gain | validation incidents |")


def _ci(mean: float | None, lo: float | None, hi: float | None) -> str:
    if mean is None:
        return "-"
    return f"{mean:.4g}" + ("" if lo is None or hi is None else f" [{lo:.4g}, {hi:.4g}]")


def tuning_rows(paths: Sequence[str | os.PathLike]) -> list[dict]:
    """One dict per file: ``file``, ``result`` (the :class:`OptimisationResult`). A file without a
    validation (format version 1, or ``validation_episodes`` 0) is refused (ValueError)."""
    rows = []
    for p in paths:
        res = OptimisationResult.from_json(p)
        if res.validation is None or res.tuning is None:
            raise ValueError(f"{p}: has no validation (run `tunnelgym optimise` with --validation-episodes)")
        rows.append({"file": Path(p).name, "result": res})
    return rows


def tuning_markdown(paths: Sequence[str | os.PathLike]) -> str:
    """The Markdown table of :func:`tuning_rows` (costs per episode in the reward unit)."""
    lines = [HEADER, "|" + "---|" * HEADER.count(" | ") + "---|"]
    for row in tuning_rows(paths):
        r = row["result"]
        t, v, d = r.tuning["best"], r.validation["best"], r.validation["difference"]["cost"]
        within = r.validation_within_tuning_ci
        gain_t = t["mean_cost"] - r.tuning["default"]["mean_cost"]
        lines.append(
            f"| {row['file']} | {r.heuristic} | {r.env_id.removeprefix('tunnelgym/')} | {r.n_trials} x {r.n_episodes} "
            f"| {_ci(t['mean_cost'], t['ci_low'], t['ci_high'])} "
            f"| {_ci(v['mean_cost'], v['ci_low'], v['ci_high'])} ({v['n_episodes']} eps) "
            f"| {'-' if within is None else ('yes' if within else 'no')} "
            f"| {v['mean_cost'] - t['mean_cost']:+.4g} "
            f"| {_ci(r.validation['default']['mean_cost'], None, None)} "
            f"| {_ci(d['mean'], d['ci_low'], d['ci_high'])} "
            f"| {gain_t:.4g} | {d['mean'] - gain_t:+.4g} "
            f"| {v['mean_safety_incidents']:.3g} |")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m agents.tuning_table", description=__doc__.split("\n")[0])
    ap.add_argument("files", nargs="+", help="tunnelgym optimise result JSON files")
    ap.add_argument("--out", default=None, metavar="FILE", help="write the table here (atomically); default stdout")
    args = ap.parse_args(argv)
    try:
        text = tuning_markdown(args.files)
    except (OSError, ValueError) as exc:
        print(f"tuning_table: error: {exc}", file=sys.stderr)
        return 2
    if args.out:
        atomic_write_text(args.out, text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
