"""Command-line interface (tunnelgym.cli) and figures (tunnelgym.plotting).

Most tests call ``main([...])`` in-process (numba compiles once per session); one runs the
installed console script. Runs are short: 100 km/h over a 20 m trough, no irregularity unless
the test is about irregularity (~0.3 s each once compiled).
"""

from __future__ import annotations

import importlib
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from tunnelgym.cli import main

SHORT = ["simulate", "--speed", "100", "--wavelength", "20", "--depth", "0.02",
         "--irregularity", "none"]
REQUIRED_KEYS = ("car_body_acc_front", "car_body_acc_centre", "car_body_roll_acc",
                 "car_body_lateral_acc", "wheel_unloading", "derailment_coefficient",
                 "sperling_vertical", "simulated_time_s", "wall_time_s")


def run_json(capsys, argv):
    code = main(argv + ["--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    lines = out.splitlines()
    assert len(lines) == 1, f"stdout must hold exactly one JSON object, got {out!r}"
    return json.loads(lines[0]), err


def comparable(summary):
    """A summary without the run's wall time and the echo of the inputs."""
    return {k: v for k, v in summary.items() if k not in ("wall_time_s", "inputs")}


def write_csv(path: Path, x, lv, rv, ll, lr, unit="m"):
    lines = [f"distance_m,left_vertical_{unit},right_vertical_{unit},left_lateral_{unit},"
             f"right_lateral_{unit}"]
    lines += [",".join(repr(float(v)) for v in row) for row in zip(x, lv, rv, ll, lr)]
    path.write_text("\n".join(lines) + "\n")


# ----------------------------------------------------------------------------- simulate
def test_simulate_json_keys_finite(capsys):
    s, _ = run_json(capsys, SHORT)
    for key in REQUIRED_KEYS:
        assert key in s, key
        assert isinstance(s[key], (int, float)) and math.isfinite(s[key]), (key, s[key])
    assert s["car_body_acc_front"] > 0.0
    assert s["simulated_time_s"] > 1.0
    assert s["speed_kmh"] == 100.0 and s["mode"] == "full"
    assert set(s["raw"]) >= {"car_body_acc_front", "wheel_unloading"}
    assert s["inputs"]["wavelength_m"] == 20.0 and s["inputs"]["depth_m"] == 0.02


def test_simulate_json_is_deterministic_with_seed_and_depth_zero(capsys):
    argv = ["simulate", "--speed", "100", "--wavelength", "20", "--depth", "0",
            "--irregularity", "german-low", "--seed", "7", "--mode", "vertical"]
    a, _ = run_json(capsys, argv)
    b, _ = run_json(capsys, argv)
    assert comparable(a) == comparable(b)
    assert a["mode"] == "vertical" and a["inputs"]["seed"] == 7
    assert all(math.isfinite(a[k]) for k in REQUIRED_KEYS)


def test_simulate_table(capsys):
    code = main(SHORT + ["--centre", "5"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "Car-body vertical acc. above front bogie" in out
    assert "Car-body vertical acc. at centre" in out
    assert "Derailment coefficient Q/P" in out and "Wheel unloading rate" in out
    assert "m/s^2" in out and "rad/s^2" in out
    for limit in ("1.3", "0.6", "0.8"):
        assert limit in out
    assert "20 Hz" in out
    assert "centre 5 m" in out
    # the columns line up: every index row has its unit at the same offset
    rows = [ln for ln in out.splitlines() if "m/s^2" in ln and "acc." in ln]
    assert len({ln.index("m/s^2") for ln in rows}) == 1


def test_simulate_table_flags_exceedance(capsys):
    code = main(["simulate", "--speed", "100", "--wavelength", "20", "--depth", "0.15",
                 "--irregularity", "none"])
    out, err = capsys.readouterr()
    assert code == 0, err
    row = next(ln for ln in out.splitlines() if ln.startswith("Car-body vertical acc. above front"))
    assert "EXCEEDED" in row
    assert "limit(s) EXCEEDED" in out


def test_simulate_plot_png(tmp_path, capsys):
    target = tmp_path / "new" / "dir" / "run.png"
    s, _ = run_json(capsys, SHORT + ["--plot", str(target)])
    assert target.is_file() and target.stat().st_size > 20_000
    assert target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(os.listdir(target.parent)) == ["run.png"]  # no temporary file left
    assert s["inputs"]["plot"] == str(target)


def test_plot_simulation_svg_and_bad_suffix(tmp_path):
    from solver.simulate import cosine_trough, simulate
    from tunnelgym.plotting import plot_simulation

    trough = cosine_trough(20, 0.02, 10.0)
    res = simulate(100, trough, mode="vertical")
    out = plot_simulation(res, tmp_path / "fig.svg", trough=trough)
    assert out.read_text().lstrip().startswith(("<?xml", "<svg"))
    plot_simulation(res, tmp_path / "fig2.png")  # zoom from the result's own settlement
    assert (tmp_path / "fig2.png").stat().st_size > 20_000
    with pytest.raises(ValueError, match=r"\.png"):
        plot_simulation(res, tmp_path / "fig.jpg")


def test_plot_bad_suffix_fails_before_simulating(tmp_path, capsys, monkeypatch):
    sim_module = importlib.import_module("solver.simulate")

    def boom(*a, **k):  # pragma: no cover - must not be reached
        raise AssertionError("simulated before checking the plot path")

    monkeypatch.setattr(sim_module, "simulate", boom)
    code = main(SHORT + ["--plot", str(tmp_path / "fig.jpg")])
    _, err = capsys.readouterr()
    assert code == 2
    assert err.startswith("tunnelgym: error:") and "fig.jpg" in err


def test_params_file_equals_defaults(tmp_path, capsys):
    pfile = tmp_path / "p.yaml"
    assert main(["params", "--write", str(pfile)]) == 0
    capsys.readouterr()
    argv = ["simulate", "--speed", "100", "--wavelength", "20", "--depth", "0.05",
            "--irregularity", "german-low", "--seed", "3"]
    a, _ = run_json(capsys, argv)
    b, _ = run_json(capsys, argv + ["--params", str(pfile)])
    assert comparable(a) == comparable(b)


def test_params_unknown_key(tmp_path, capsys):
    pfile = tmp_path / "p.yaml"
    pfile.write_text(yaml.safe_dump({"vehicle": {"car_body_mass_kg": 40000.0,
                                                 "bogus_stiffness_N_m": 1.0}}))
    code = main(SHORT + ["--params", str(pfile)])
    out, err = capsys.readouterr()
    assert code == 2
    assert "bogus_stiffness_N_m" in err and err.startswith("tunnelgym: error:")
    assert "Traceback" not in err and out == ""


@pytest.mark.parametrize("bad", [
    "not yaml: [", "- a list\n", "vehicle:\n  car_body_mass_kg: -5\n", "nonsense_section: {}\n",
])
def test_params_bad_files(tmp_path, capsys, bad):
    pfile = tmp_path / "p.yaml"
    pfile.write_text(bad)
    code = main(SHORT + ["--params", str(pfile)])
    _, err = capsys.readouterr()
    assert code == 2 and err.startswith("tunnelgym: error:") and "Traceback" not in err


def test_params_missing_file(tmp_path, capsys):
    code = main(SHORT + ["--params", str(tmp_path / "nope.yaml")])
    _, err = capsys.readouterr()
    assert code == 2 and "nope.yaml" in err


@pytest.mark.parametrize("speed", ["1000", "2", "abc", "nan"])
def test_bad_speed(capsys, speed):
    code = main(["simulate", "--speed", speed, "--wavelength", "20", "--depth", "0.02"])
    out, err = capsys.readouterr()
    assert code == 2
    assert "speed" in err and "tunnelgym: error:" in err
    assert "Traceback" not in err and out == ""


def test_bad_trough_and_mode(capsys):
    assert main(["simulate", "--speed", "100", "--wavelength", "-20", "--depth", "0.02"]) == 2
    assert "wavelength" in capsys.readouterr().err
    assert main(["simulate", "--speed", "100", "--wavelength", "20", "--depth", "-1"]) == 2
    assert "depth" in capsys.readouterr().err
    assert main(SHORT + ["--mode", "wobbly"]) == 2
    assert "mode" in capsys.readouterr().err


def test_irregularity_csv(tmp_path, capsys):
    x = np.arange(-60.0, 120.0, 0.25)
    ramp = 0.5 * (1 - np.cos(np.pi * np.clip((x + 30.0) / 10.0, 0.0, 1.0)))  # zero at run start
    csv = tmp_path / "irr.csv"
    write_csv(csv, x, 1.0 * np.sin(x / 3) * ramp, 1.0 * np.cos(x / 3) * ramp,
              0.5 * np.sin(x / 5) * ramp, 0.5 * np.sin(x / 5) * ramp, unit="mm")
    argv = ["simulate", "--speed", "100", "--wavelength", "20", "--depth", "0.02",
            "--irregularity-csv", str(csv)]
    s, err = run_json(capsys, argv)
    assert all(math.isfinite(s[k]) for k in REQUIRED_KEYS)
    assert s["inputs"]["irregularity"] == "csv"
    assert "warning" not in err
    smooth, _ = run_json(capsys, SHORT)
    assert s["car_body_lateral_acc"] > 10 * smooth["car_body_lateral_acc"]
    assert s["wheel_unloading"] < 0.6


def test_irregularity_csv_short_warns(tmp_path, capsys):
    csv = tmp_path / "short.csv"
    write_csv(csv, [0.0, 1.0, 2.0], [0.0, 1e-4, 0.0], [0.0] * 3, [0.0] * 3, [0.0] * 3)
    s, err = run_json(capsys, SHORT[:-2] + ["--irregularity-csv", str(csv)])
    assert "covers x = 0 .. 2 m" in err
    assert math.isfinite(s["car_body_acc_front"])


def test_irregularity_csv_untapered_start_warns(tmp_path, capsys):
    """A measured profile is tapered in over simulation.taper_m; only with taper_m = 0 does the
    run start on the profile's own value, and then the CLI warns of the start-up transient."""
    from solver.params import ModelParams, save_params

    x = np.arange(-60.0, 120.0, 0.25)
    csv = tmp_path / "offset.csv"
    write_csv(csv, x, np.full(x.size, 0.5), np.full(x.size, 0.5), 0 * x, 0 * x, unit="mm")
    argv = SHORT[:-2] + ["--irregularity-csv", str(csv)]
    _, err = run_json(capsys, argv)
    assert "without a taper" not in err
    pfile = tmp_path / "untapered.yaml"
    save_params(ModelParams().replace(simulation__taper_m=0.0), pfile)
    _, err = run_json(capsys, argv + ["--params", str(pfile)])
    assert "0.5 mm at the start of the run" in err and "simulation.taper_m = 0" in err


@pytest.mark.parametrize("content", [
    "distance_m,left_vertical_m\n0,0\n1,0\n",                       # missing columns
    "distance_m,left_vertical_m,right_vertical_m,left_lateral_m,right_lateral_m\n"
    "0,0,0,0,0\n1,abc,0,0,0\n2,0,0,0,0\n",                            # not a number
    "distance_m,left_vertical_m,right_vertical_m,left_lateral_m,right_lateral_m\n"
    "0,0,0,0,0\n0,0,0,0,0\n1,0,0,0,0\n",                              # not increasing
    "",                                                               # empty
])
def test_irregularity_csv_malformed(tmp_path, capsys, content):
    csv = tmp_path / "bad.csv"
    csv.write_text(content)
    code = main(SHORT[:-2] + ["--irregularity-csv", str(csv)])
    out, err = capsys.readouterr()
    assert code == 2 and "bad.csv" in err and err.startswith("tunnelgym: error:")
    assert out == ""


def test_irregularity_csv_missing_and_exclusive(tmp_path, capsys):
    assert main(SHORT[:-2] + ["--irregularity-csv", str(tmp_path / "none.csv")]) == 2
    assert "none.csv" in capsys.readouterr().err
    assert main(SHORT + ["--irregularity-csv", str(tmp_path / "none.csv")]) == 2
    assert "not allowed" in capsys.readouterr().err


def test_divergence_and_interrupt_exit_codes(capsys, monkeypatch):
    sim_module = importlib.import_module("solver.simulate")
    from solver.exceptions import SolverDivergenceError

    def diverge(*a, **k):
        raise SolverDivergenceError("integration diverged at t=0.1 s")

    monkeypatch.setattr(sim_module, "simulate", diverge)
    assert main(SHORT) == 3
    err = capsys.readouterr().err
    assert "tunnelgym: error: integration diverged" in err and "Traceback" not in err

    def interrupt(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(sim_module, "simulate", interrupt)
    assert main(SHORT) == 130
    assert "interrupted" in capsys.readouterr().err


def test_usage_errors(capsys):
    assert main([]) == 2
    assert main(["simulate", "--speed", "100"]) == 2  # --wavelength/--depth required
    assert "required" in capsys.readouterr().err
    assert main(["params"]) == 2
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "simulate" in out and "params" in out


# ----------------------------------------------------------------------------- params
def test_params_write_then_show(tmp_path, capsys):
    from solver.params import ModelParams, load_params, params_to_dict

    pfile = tmp_path / "sub" / "params.yaml"
    assert main(["params", "--write", str(pfile)]) == 0
    out, err = capsys.readouterr()
    assert out == "" and str(pfile) in err
    assert load_params(pfile) == ModelParams()

    assert main(["params", "--show"]) == 0
    shown_default = yaml.safe_load(capsys.readouterr().out)
    assert shown_default == params_to_dict(ModelParams())

    text = pfile.read_text().replace("car_body_mass_kg: 48800.0", "car_body_mass_kg: 45000.0")
    pfile.write_text(text)
    assert main(["params", "--show", "--params", str(pfile)]) == 0
    shown = yaml.safe_load(capsys.readouterr().out)
    assert shown["vehicle"]["car_body_mass_kg"] == 45000.0
    assert shown["track"] == shown_default["track"]


def test_params_write_errors(tmp_path, capsys):
    assert main(["params", "--write", str(tmp_path)]) == 2
    assert "directory" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["params", "--write", str(blocker / "p.yaml")]) == 2
    assert "tunnelgym: error:" in capsys.readouterr().err


# ----------------------------------------------------------------------------- console script
def test_console_script_json_subprocess():
    exe = Path(sys.executable).with_name("tunnelgym")
    cmd = [str(exe)] if exe.exists() else (
        [shutil.which("tunnelgym")] if shutil.which("tunnelgym") else
        [sys.executable, "-c", "import sys; from tunnelgym.cli import main; sys.exit(main())"])
    proc = subprocess.run(cmd + SHORT + ["--json"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    assert all(math.isfinite(s[k]) for k in REQUIRED_KEYS)
    bad = subprocess.run(cmd + ["simulate", "--speed", "900", "--wavelength", "20", "--depth",
                                "0.02", "--json"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and bad.stdout == ""
    assert "speed" in bad.stderr and "Traceback" not in bad.stderr


def test_python_dash_m_runs_the_cli():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "tunnelgym", "--version"], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("tunnelgym ")
