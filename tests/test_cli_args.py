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
