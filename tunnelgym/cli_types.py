"""argparse value types shared by the subcommands (errors name the value and the range)."""

from __future__ import annotations

import argparse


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
