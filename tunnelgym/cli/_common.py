"""What the command modules of the CLI share: the program name, the exit codes, the user-error
exception, warnings on stderr, the seed lists of an interrupted run (the ``--json`` output goes
through :func:`tunnelgym.json_output.json_safe`; the argparse types and shared options are
:mod:`tunnelgym.cli.options`).

The bottom of :mod:`tunnelgym.cli`: it imports no other module of the package, so every command
module can import it (and :mod:`tunnelgym.cli` the command modules) without a cycle.
"""

from __future__ import annotations

import sys
from typing import Any

__all__ = ["PROG", "EXIT_OK", "EXIT_USAGE", "EXIT_DIVERGED", "EXIT_INTERRUPTED", "CLIError", "warn",
           "interrupted_exit", "seed_ranges"]

PROG = "tunnelgym"

EXIT_OK = 0
EXIT_USAGE = 2
EXIT_DIVERGED = 3
EXIT_INTERRUPTED = 130


class CLIError(Exception):
    """A user error detected by the CLI itself (reported like a ValueError: exit code 2)."""


def warn(message: str) -> None:
    """``tunnelgym: warning: MESSAGE`` on stderr (stdout stays for the results)."""
    print(f"{PROG}: warning: {message}", file=sys.stderr)


def interrupted_exit(exc: BaseException | None, what: str = "the summary covers the episodes that finished") -> int:
    """:data:`EXIT_OK`, or after an interruption ``exc`` its message and ``what`` on stderr and
    :data:`EXIT_INTERRUPTED` (as :func:`tunnelgym.cli.main` does for a Ctrl-C it catches)."""
    if exc is None:
        return EXIT_OK
    print(f"{PROG}: interrupted: {exc}; {what}", file=sys.stderr)
    return EXIT_INTERRUPTED


def seed_ranges(seeds: Any) -> str:
    """``[0, 1, 2, 5, 6]`` -> ``"0..2, 5..6"``."""
    vals = sorted(int(s) for s in seeds)
    spans: list[list[int]] = []
    for v in vals:
        if spans and v == spans[-1][1] + 1:
            spans[-1][1] = v
        else:
            spans.append([v, v])
    return ", ".join(f"{a}" if a == b else f"{a}..{b}" for a, b in spans)
