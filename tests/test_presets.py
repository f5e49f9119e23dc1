"""Parameter presets (solver.presets) wherever parameters are read: every ``--params`` of the CLI
and :func:`solver.params.load_params` take a shipped preset's name or a file, through one
resolver (:func:`tunnelgym.cli.options.load_params_arg`).

For each command, ``--params published_calibrated`` gives the same result as ``--params
<the preset's file>``, and not the defaults' result (so the preset was applied); an unknown name
fails with exit code 2 and an error naming the option, the value and the presets; a file of the
preset's name wins over the preset. Runs are small (one cell, the fast evaluator or the vertical
model, in-process, no cache).
"""

from __future__ import annotations

import json

import pytest
import yaml

from solver.params import ModelParams, load_params, load_preset, params_to_dict
from solver.presets import PRESET_DESCRIPTIONS, PRESETS, list_presets, preset_path
from tunnelgym.cli import main

NAME = "published_calibrated"
KZ = "vehicle.secondary_kz_N_m"
RUN = ["--workers", "1", "--no-progress", "--no-cache"]
VOLATILE = ("wall_time_s", "inputs", "out", "executor", "params")


def _strip(obj):
    """A JSON result without run times and the echo of the inputs (recursively)."""
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in VOLATILE}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def _json(capsys, argv):
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(out)


def _calibrate_argv(tmp_path):
    target = tmp_path / "target.json"
    target.write_text(json.dumps({"comfort": {"100": {"20": 0.040}}}))
    return ["calibrate", "--target", str(target), "--fit", KZ, "--no-confirm",
            "--max-evaluations", "4", "--workers", "1", "--no-progress", "--no-cache", "--json"]


# command -> argv without --params (each returns one JSON object on stdout)
COMMANDS = {
    "simulate": lambda tmp: ["simulate", "--speed", "100", "--wavelength", "20", "--depth", "0.02",
                             "--irregularity", "none", "--mode", "vertical", "--json"],
    "thresholds": lambda tmp: ["thresholds", "--speeds", "100", "--wavelengths", "20", "--mode",
                               "fast", "--max-depth", "0.2", "--json", *RUN],
    "surface": lambda tmp: ["surface", "--speeds", "100", "--wavelengths", "20", "--depths",
                            "0.02", "--mode", "vertical", "--json", *RUN],
    "calibrate": _calibrate_argv,
    "sensitivity": lambda tmp: ["sensitivity", "--speeds", "100", "--wavelengths", "20", "--vary",
                                "vehicle.secondary_cz_Ns_m=3e4:8e4", "--method", "morris",
                                "--samples", "2", "--outputs", "comfort", "--json", *RUN],
}


def _run(capsys, tmp_path, command, params):
    argv = COMMANDS[command](tmp_path)
    if params is not None:
        argv = argv + ["--params", params]
    if command == "calibrate":
        out = tmp_path / f"fitted_{len(list(tmp_path.glob('fitted_*')))}.yaml"
        result = _strip(_json(capsys, argv + ["--out", str(out)]))
        result["written"] = yaml.safe_load(out.read_text())  # the values, not the comments
        return result
    return _strip(_json(capsys, argv))


def test_the_shipped_presets_are_listed_with_a_description():
    assert set(PRESETS) == set(PRESET_DESCRIPTIONS) and NAME in PRESETS
    rows = list_presets()
    assert [r[0] for r in rows] == sorted(PRESETS)
    for name, description, path in rows:
        assert description and path.is_file() and path == preset_path(name)


def test_load_params_takes_a_preset_name_or_its_file():
    pre = load_preset(NAME)
    assert load_params(NAME) == pre == load_params(preset_path(NAME))
    assert load_params(str(preset_path(NAME))) == pre
    assert pre != ModelParams()
    with pytest.raises(ValueError) as e:
        load_params("published_calibratd")
    msg = str(e.value)
    assert "'published_calibratd'" in msg and "not a parameter preset" in msg and NAME in msg


@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_preset_name_gives_the_result_of_its_file(command, tmp_path, capsys):
    by_name = _run(capsys, tmp_path, command, NAME)
    by_file = _run(capsys, tmp_path, command, str(preset_path(NAME)))
    assert by_name == by_file
    defaults = _run(capsys, tmp_path, command, None)
    assert defaults != by_name, "the preset changed nothing: was it applied?"


def test_params_show_and_write_a_preset(tmp_path, capsys):
    assert main(["params", "--show", "--params", NAME]) == 0
    out, _ = capsys.readouterr()
    assert out.startswith(f"# tunnelgym parameters ({NAME})")
    shown = yaml.safe_load(out)
    assert shown == params_to_dict(load_preset(NAME))
    assert main(["params", "--show", "--params", str(preset_path(NAME))]) == 0
    assert yaml.safe_load(capsys.readouterr().out) == shown
    f = tmp_path / "p.yaml"
    assert main(["params", "--write", str(f), "--params", NAME]) == 0
    assert load_params(f) == load_preset(NAME)


def test_params_list_presets(capsys):
    assert main(["params", "--list-presets"]) == 0
    out, _ = capsys.readouterr()
    for name, _description, path in list_presets():
        assert f"\n{name}\n" in out and f"file: {path}" in out
    assert "secondary vertical suspension" in out
    assert main(["params", "--list-presets", "--params", NAME]) == 2
    assert "--list-presets takes no --params" in capsys.readouterr().err


@pytest.mark.parametrize("command", list(COMMANDS) + ["params"])
def test_an_unknown_name_fails_with_exit_2_naming_the_presets(command, tmp_path, capsys):
    argv = ["params", "--show"] if command == "params" else COMMANDS[command](tmp_path)
    if command == "calibrate":
        argv = argv + ["--out", str(tmp_path / "f.yaml")]
    code = main(argv + ["--params", "no_such_preset"])
    out, err = capsys.readouterr()
    assert code == 2
    assert err.startswith("tunnelgym: error: --params 'no_such_preset'"), err
    assert "no such file, and not a parameter preset" in err
    for name in PRESETS:
        assert name in err
    assert "Traceback" not in err and out == ""
    assert not (tmp_path / "f.yaml").exists()


def test_a_file_wins_over_a_preset_of_the_same_name(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / NAME).write_text(yaml.safe_dump({"vehicle": {"car_body_mass_kg": 40000.0}}))
    p = load_params(NAME)
    assert p.vehicle.car_body_mass_kg == 40000.0
    assert p.vehicle.secondary_kz_N_m == ModelParams().vehicle.secondary_kz_N_m
    assert main(["params", "--show", "--params", NAME]) == 0
    shown = yaml.safe_load(capsys.readouterr().out)
    assert shown["vehicle"]["car_body_mass_kg"] == 40000.0
    assert shown != params_to_dict(load_preset(NAME))
    # and through a sweep command: the file's result, not the preset's
    argv = COMMANDS["thresholds"](tmp_path)
    by_local_file = _strip(_json(capsys, argv + ["--params", NAME]))
    by_preset = _strip(_json(capsys, argv + ["--params", str(preset_path(NAME))]))
    assert by_local_file != by_preset
