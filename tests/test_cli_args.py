"""Argument parsing: no prefix matching, seeds and counts range-checked (exit 2, named)."""

from __future__ import annotations

import pytest

from tunnelgym.cli import main


@pytest.mark.parametrize("argv,message", [
    (["simulate", "--speed", "80", "--wavelength", "20", "--depth", "0.01", "--seed", "-1"],
     "argument --seed: '-1' is out of range: must be >= 0"),
    (["thresholds", "--speeds", "80", "--wavelengths", "20", "--seed", "7"],
     "unrecognized arguments: --seed 7"),
    (["simulate", "--spe", "80", "--wavelength", "20", "--depth", "0.01"],
     "the following arguments are required: --speed"),
    (["thresholds", "--speeds", "80", "--wavelengths", "20", "--seeds", "0"],
     "argument --seeds: '0' is out of range: must be >= 1"),
    (["surface", "--speeds", "80", "--wavelengths", "20", "--depths", "0.01", "--seed", "x"],
     "argument --seed: 'x' is not an integer"),
    (["evaluate", "--policy", "do-nothing", "--episode", "3"], "unrecognized arguments: --episode"),
])
def test_usage_errors_exit_2_and_name_the_argument(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


#: every command that runs many tasks on an executor
EXECUTOR_COMMANDS = ("thresholds", "surface", "calibrate", "sensitivity", "evaluate", "bench", "optimise")


def _options(command: str) -> dict:
    import argparse

    from tunnelgym.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return {s: a for a in sub.choices[command]._actions for s in a.option_strings}


def test_every_parallel_command_has_the_same_executor_options():
    from tunnelgym.cli.options import pos_int

    for command in EXECUTOR_COMMANDS:
        opts = _options(command)
        for name in ("--workers", "--dask", "--no-progress"):
            assert name in opts, (command, name)
        workers, dask, progress = opts["--workers"], opts["--dask"], opts["--no-progress"]
        assert (workers.type, workers.default, workers.metavar) == (pos_int, None, "N"), command
        assert workers.help.startswith("local worker processes (default: one per CPU core"), command
        assert (dask.default, dask.metavar) == (None, "ADDRESS"), command
        assert dask.help.startswith("run the ") and "on a Dask distributed scheduler" in dask.help, command
        assert progress.default is False and progress.help == _options("thresholds")["--no-progress"].help


@pytest.mark.parametrize("command", EXECUTOR_COMMANDS)
def test_workers_zero_is_a_usage_error_everywhere(command, capsys):
    assert main([command, "--workers", "0"]) == 2
    assert "argument --workers: '0' is out of range: must be >= 1" in capsys.readouterr().err
