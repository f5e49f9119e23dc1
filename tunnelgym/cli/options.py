"""argparse value types and options shared by the subcommands (errors name the value and the range):
counts, seeds and finite numbers, ``--params FILE|PRESET``, the executor options of the commands
that run many tasks."""

from __future__ import annotations

import argparse
import math
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from solver.params import ModelParams


def nonneg_int(text: str) -> int:
    """An integer >= 0 (seeds)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is out of range: must be >= 0")
    return v


def pos_int(text: str) -> int:
    """An integer >= 1 (counts)."""
    v = nonneg_int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is out of range: must be >= 1")
    return v


def finite_float(text: str) -> float:
    """A finite float (the solver checks the ranges and names the parameter)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is out of range: must be finite")
    return v


# ----------------------------------------------------------------------------- --params
#: metavar of every ``--params`` option: a YAML file or a shipped preset's name
PARAMS_METAVAR = "FILE|PRESET"
_PARAMS_SUFFIX = ("a YAML parameter file or the name of a shipped preset, e.g. "
                  "published_calibrated (`tunnelgym params --list-presets`; a file wins over a "
                  "preset of the same name)")


def add_params_argument(group: argparse.ArgumentParser | argparse._ArgumentGroup,
                        what: str = "model parameters") -> None:
    """Add the ``--params FILE|PRESET`` option to ``group`` (a parser or an argument group);
    ``what`` says what the parameters are for (the help text). Resolve it with
    :func:`load_params_arg`."""
    group.add_argument("--params", metavar=PARAMS_METAVAR, default=None,
                       help=f"{what}: {_PARAMS_SUFFIX}; default: the solver defaults")


# ----------------------------------------------------------------------------- executor options
def add_executor_args(group: argparse.ArgumentParser | argparse._ArgumentGroup, what: str, *,
                      workers_note: str | None = None, cache: bool = False) -> None:
    """Add the executor options of a command that runs many tasks to ``group`` (a parser or an
    argument group), the same on every such command, in this order: ``--workers N`` (local
    worker processes, an integer >= 1, None = one per CPU core; ``workers_note`` adds a clause
    to that default in the help, e.g. "at most one per cell"), ``--dask ADDRESS`` (run the
    ``what``, e.g. "cells", on a Dask distributed scheduler), with ``cache`` ``--no-cache`` (the
    on-disk result cache), and ``--no-progress``. Check them with :func:`check_executor_args`."""
    default = "one per CPU core" + (f", {workers_note}" if workers_note else "")
    group.add_argument("--workers", type=pos_int, default=None, metavar="N",
                       help=f"local worker processes (default: {default}; 1 = in-process)")
    group.add_argument("--dask", metavar="ADDRESS", default=None,
                       help=f"run the {what} on a Dask distributed scheduler (e.g. "
                            "tcp://host:8786) instead of local processes")
    if cache:
        group.add_argument("--no-cache", action="store_true",
                           help="neither read nor write the on-disk result cache")
    group.add_argument("--no-progress", action="store_true",
                       help="no progress bar on stderr (it is shown only on a terminal anyway)")


def check_executor_args(args: argparse.Namespace) -> None:
    """Warn (stderr) about ``--workers`` given with ``--dask``, where the cluster sets the workers."""
    if getattr(args, "dask", None) is not None and getattr(args, "workers", None) is not None:
        print("tunnelgym: warning: --workers is ignored with --dask (the cluster sets the workers)",
              file=sys.stderr)


def show_progress(args: argparse.Namespace) -> bool:
    """Whether to draw a progress bar: not ``--no-progress`` and stderr is a terminal."""
    return not getattr(args, "no_progress", False) and sys.stderr.isatty()


def load_params_arg(value: str | None, option: str = "--params") -> ModelParams:
    """The :class:`~solver.params.ModelParams` of a ``--params`` value: the defaults for ``None``,
    else a YAML file or a shipped preset's name (:func:`solver.params.load_params`, a file wins).
    Neither: ``ValueError`` naming the option and the value and listing the presets (exit 2)."""
    from solver.params import ModelParams, load_params

    return ModelParams() if value is None else load_params(value, what=option)
