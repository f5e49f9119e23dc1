"""Parameter files: a value of the wrong type fails with the field's name (exit 2), never a traceback."""

from __future__ import annotations

import pytest

from solver.params import ModelParams, load_params
from tunnelgym.cli import main

BAD = [
    ("vehicle:\n  n_cars: null\n", "vehicle.n_cars=None is invalid: must be an integer"),
    ("simulation:\n  record_every: [1, 2]\n", "simulation.record_every=[1, 2] is invalid: must be an integer"),
    ("tunnel:\n  soil_layers: 5\n", "tunnel.soil_layers=5 is invalid: must be a list"),
    ("vehicle:\n  n_cars: two\n", "vehicle.n_cars='two' is invalid: must be an integer"),
    ("vehicle:\n  n_cars: 1.5\n", "vehicle.n_cars=1.5 is invalid: must be an integer"),
    ("simulation:\n  dt_s: {a: 1}\n", "simulation.dt_s={'a': 1} is invalid: must be a number or null"),
    ("track:\n  fastener_kz_N_m: true\n", "track.fastener_kz_N_m=True is invalid: must be a number"),
    ("tunnel:\n  outer_diameter_m: [8]\n", "tunnel.outer_diameter_m=[8] is invalid: must be a number"),
    ("tunnel:\n  soil_layers:\n    - {thickness_m: x, density_kg_m3: 1800, youngs_modulus_Pa: 7.0e+6, poisson: 0.3}\n",
     "tunnel.soil_layers[0].thickness_m='x' is invalid: must be a number"),
]


@pytest.mark.parametrize("text,message", BAD)
def test_wrong_types_name_the_field(tmp_path, text, message, capsys):
    p = tmp_path / "p.yaml"
    p.write_text(text)
    with pytest.raises(ValueError) as err:
        load_params(p)
    assert message in str(err.value)
    assert main(["params", "--show", "--params", str(p)]) == 2
    assert message in capsys.readouterr().err


def test_numbers_written_as_yaml_text_are_read_as_numbers(tmp_path):
    """YAML 1.1 reads 2.059e11 (no dot-sign exponent) as a string: it is converted."""
    p = tmp_path / "p.yaml"
    p.write_text("track:\n  rail_youngs_modulus_Pa: 2.059e11\nvehicle:\n  car_body_mass_kg: '48800'\n"
                 "simulation:\n  dt_s: null\n")
    params = load_params(p)
    assert params.track.rail_youngs_modulus_Pa == 2.059e11
    assert isinstance(params.vehicle.car_body_mass_kg, float)
    assert params == ModelParams()


@pytest.mark.parametrize("argv,message", [
    (["--wavelength", "0.001"], "must be >= 4 profile grid steps = 0.2 m (SimulationParams.profile_dx_m = 0.05 m)"),
    (["--wavelength", "1e6"], "wavelength_m=1000000.0 is out of range: must be > 0 and <= 10000"),
    (["--wavelength", "20", "--centre", "1e9"], "centre_m=1000000000.0 is out of range"),
])
def test_inputs_outside_the_model_are_refused_by_name(argv, message, capsys):
    assert main(["simulate", "--speed", "80", "--depth", "0.01"] + argv) == 2
    assert message in capsys.readouterr().err


def test_fast_path_refuses_an_unresolved_trough():
    from solver.fast import fast_indices
    from solver.settlement import CosineTrough

    with pytest.raises(ValueError, match="shortest length scale"):
        fast_indices(80.0, CosineTrough(0.1, 0.01))
