"""Command-line interface: ``tunnelgym <command> [options]`` (also ``python -m tunnelgym`` and
``python -m tunnelgym.cli``).

Commands are registered in :data:`COMMANDS` (name -> :class:`Command`: a help line, a function
that adds the command's arguments to its sub-parser and a function that runs it and returns the
exit code). One module per group of commands:

* :mod:`tunnelgym.cli.solver_commands`: ``simulate``, ``params``, ``thresholds``, ``surface``;
* :mod:`tunnelgym.cli.calibration`: ``calibrate``, ``sensitivity``;
* :mod:`tunnelgym.cli.evaluation`: ``evaluate``, ``bench``, ``curves``;
* :mod:`tunnelgym.cli.whatif`: ``whatif``; :mod:`tunnelgym.cli.optimise`: ``optimise``;
  :mod:`tunnelgym.cli.training`: ``train``;

beside :mod:`tunnelgym.cli.options` (argparse types, ``--params``, the executor options),
:mod:`tunnelgym.cli._common` (program name, exit codes, :class:`CLIError`) and
:mod:`tunnelgym.cli.reference` (the generated reference page, docs/cli.md). To add a command,
write ``add_<name>_arguments(parser)`` and ``run_<name>(args)`` in its group's module and add one
entry to the table. The command modules import the solver and :mod:`agents` when a command runs
(start-up stays cheap); this package is the one place of tunnelgym allowed to import agents
(the import contracts of pyproject.toml). Imports between its modules go one way, this
``__init__`` -> the command modules -> ``options``, ``_common`` (``calibration`` also takes the list
parser of ``solver_commands``); ``reference`` reads the parser from this ``__init__``, which does not
import it. tests/test_layering.py checks that no import cycle appears.

Exit codes: 0 success, 2 bad input (argument, parameter file, CSV, ``ValueError`` raised by the
solver), 3 the integration diverged (:class:`solver.exceptions.SolverDivergenceError`),
130 interrupted (Ctrl-C: the worker processes are stopped; a sweep, ``calibrate`` and
``sensitivity`` keep every finished cell, evaluation or sample chunk in their result cache and say
so, ``evaluate`` and ``bench`` print the episodes that finished). Errors
print ``tunnelgym: error: ...`` on stderr, never a traceback.
With ``--json`` stdout carries exactly one JSON object; warnings go to stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from dataclasses import dataclass
from typing import Callable, Sequence

from . import calibration, evaluation, optimise, solver_commands, training, whatif
from ._common import EXIT_DIVERGED, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, PROG, CLIError

__all__ = ["main", "build_parser", "COMMANDS", "Command", "CLIError", "PROG", "EXIT_OK", "EXIT_USAGE",
           "EXIT_DIVERGED", "EXIT_INTERRUPTED"]


@dataclass(frozen=True)
class Command:
    """One subcommand: help text, argument definition, runner returning the exit code."""

    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    description: str | None = None


def _command(module: object, name: str) -> Command:
    """The command ``name`` of ``module``: its ``NAME_HELP``, ``add_name_arguments``, ``run_name``
    and ``NAME_DESCRIPTION``."""
    key = name.upper()
    return Command(help=getattr(module, f"{key}_HELP"), add_arguments=getattr(module, f"add_{name}_arguments"),
                   run=getattr(module, f"run_{name}"), description=getattr(module, f"{key}_DESCRIPTION"))


COMMANDS: dict[str, Command] = {
    "simulate": _command(solver_commands, "simulate"),
    "params": _command(solver_commands, "params"),
    "thresholds": _command(solver_commands, "thresholds"),
    "surface": _command(solver_commands, "surface"),
    "evaluate": _command(evaluation, "evaluate"),
    "whatif": _command(whatif, "whatif"),
    "train": _command(training, "train"),
    "bench": _command(evaluation, "bench"),
    "optimise": _command(optimise, "optimise"),
    "curves": _command(evaluation, "curves"),
    "calibrate": _command(calibration, "calibrate"),
    "sensitivity": _command(calibration, "sensitivity"),
}


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors print as ``tunnelgym: error: ...`` (exit code 2)."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"{PROG}: error: {message}\n")


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("tunnelgym")
    except Exception:  # not installed (e.g. run from a source tree)
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, allow_abbrev=False, description="Vehicle-track-tunnel dynamics under shield-tunnel "
                     "settlement.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, cmd in COMMANDS.items():
        sp = sub.add_parser(name, help=cmd.help, description=cmd.description or cmd.help,
                            allow_abbrev=False)
        cmd.add_arguments(sp)
        sp.set_defaults(_run=cmd.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``tunnelgym`` console script; returns the exit code."""
    try:
        try:
            args = build_parser().parse_args(argv)
        except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
            code = exc.code
            return code if isinstance(code, int) else (0 if code is None else EXIT_USAGE)
        from solver.exceptions import SolverDivergenceError

        try:
            return int(args._run(args))
        except SolverDivergenceError as exc:
            print(f"{PROG}: error: {exc}", file=sys.stderr)
            return EXIT_DIVERGED
        except (ValueError, CLIError) as exc:
            print(f"{PROG}: error: {exc}", file=sys.stderr)
            return EXIT_USAGE
        except BrokenPipeError:  # e.g. `tunnelgym params --show | head`
            with contextlib.suppress(Exception):
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, sys.stdout.fileno())
            return 1
        except OSError as exc:
            name = f" {exc.filename!r}" if getattr(exc, "filename", None) else ""
            print(f"{PROG}: error: cannot access{name}: {exc.strerror or exc}", file=sys.stderr)
            return EXIT_USAGE
    except KeyboardInterrupt as exc:  # a sweep's says what it kept (solver.sweeps.driver.SweepInterrupted)
        print(f"{PROG}: interrupted" + (f": {exc}" if str(exc) else ""), file=sys.stderr)
        return EXIT_INTERRUPTED
