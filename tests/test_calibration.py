"""Calibration (solver.calibration, `tunnelgym calibrate`): known parameters are recovered from
synthetic targets of both forms, a parameter the target cannot constrain is reported, the
fitted file reloads and reproduces the reported fit, bad fits fail before any simulation.

Synthetic targets are made with the fast evaluator and known parameters (secondary vertical
stiffness x0.6, damping x2 of the defaults); fits start from the defaults, in-process.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import yaml

from solver import param_space as ps
from solver.calibration import calibrate, fit_quality, prepare_fit, write_fitted
from solver.params import ModelParams, load_params
from solver.target_model import TargetModel
from solver.targets import load_target, target_from_dict
from tunnelgym.cli import main

KZ, CZ = "vehicle.secondary_kz_N_m", "vehicle.secondary_cz_Ns_m"
TRUE = {KZ: 0.27e6, CZ: 60.0e3}


@pytest.fixture(autouse=True)
def _own_result_cache(tmp_path, monkeypatch):
    """Each test's evaluations go to a result cache of its own (not ~/.cache/tunnelgym, and no
    test reads another's results)."""
    monkeypatch.setenv("TUNNELGYM_CACHE_DIR", str(tmp_path / "result-cache"))


def true_params():
    return ps.with_values(ModelParams(), TRUE)


def synthetic_table(speeds=(80, 100), waves=(10, 20, 40, 80), null_above=None):
    """A comfort threshold table made with TRUE (cells above ``null_above`` written as null)."""
    data = {"comfort": {str(v): {str(w): 1.0 for w in waves} for v in speeds}}
    t = target_from_dict(data, "synthetic")
    pred = TargetModel(t, "fast").predict(true_params()).values
    k = 0
    for v in speeds:
        for w in waves:
            d = float(pred[k])
            data["comfort"][str(v)][str(w)] = None if null_above and d > null_above else d
            k += 1
    if null_above:
        data["max_depth_m"] = null_above
    return data


def test_recovers_parameters_from_threshold_table(tmp_path):
    data = synthetic_table(waves=(10, 40, 80), null_above=0.6)
    t = target_from_dict(data, "synthetic")
    assert any(c.depth_m is None for c in t.cells)  # a null cell takes part too
    r = calibrate(t, [KZ, CZ], confirm=False, workers=1)
    got = {e.name: e.value for e in r.estimates}
    for n, v in TRUE.items():
        assert got[n] == pytest.approx(v, rel=0.05), (n, got[n])
    assert r.after.rms_log < 1e-3 < r.before.rms_log
    assert all(e.status == "ok" for e in r.estimates)
    # a file of only the fitted values loads (on the defaults) to the same fitted set
    write_fitted(r, tmp_path / "only.yaml", only_fitted=True)
    assert set(yaml.safe_load((tmp_path / "only.yaml").read_text())) == {"vehicle"}
    assert load_params(tmp_path / "only.yaml") == r.fitted_params


def test_recovers_parameters_from_observations(tmp_path):
    obs = []
    for name, v, d, ind, irr in (("a", 100, 0.03, "car_body_acc_front", "none"),
                                 ("b", 100, 0.05, "car_body_acc_centre", "none"),
                                 ("c", 80, 0.04, "car_body_acc_front", "none"),
                                 ("d", 80, 0.05, "wheel_unloading",
                                  {"level": "german-low", "seed": 3})):
        obs.append({"name": name, "speed_kmh": v, "index": ind, "value": 1.0,
                    "settlement": {"wavelength_m": 30, "depth_m": d}, "irregularity": irr})
    t = target_from_dict({"observations": obs}, "synthetic")
    truth = TargetModel(t, "fast").predict(true_params()).values
    for o, val in zip(obs, truth):
        o["value"] = float(val)
    path = tmp_path / "obs.yaml"
    path.write_text(yaml.safe_dump({"observations": obs}))
    r = calibrate(load_target(path), [KZ, CZ], confirm=False, workers=1)
    got = {e.name: e.value for e in r.estimates}
    for n, v in TRUE.items():
        assert got[n] == pytest.approx(v, rel=0.05), (n, got[n])
    assert r.after.rms_log < 1e-3


def test_unconstrained_parameter_is_reported():
    # the lateral secondary stiffness does not act on the vertical response to a symmetric
    # settlement: a comfort table cannot constrain it
    t = target_from_dict(synthetic_table(speeds=(100,), waves=(10, 40)), "synthetic")
    r = calibrate(t, [KZ, "vehicle.secondary_ky_N_m"], confirm=False, workers=1, max_nfev=12)
    st = {e.name: e.status for e in r.estimates}
    assert st["vehicle.secondary_ky_N_m"] == "unconstrained"
    assert st[KZ] == "ok"
    assert any("secondary_ky_N_m is not constrained by the target" in w for w in r.warnings)
    assert "unconstrained" in r.format_text()


def test_parameters_the_target_cannot_tell_apart_are_reported():
    # one cell, two parameters: only a combination is determined
    t = target_from_dict(synthetic_table(speeds=(100,), waves=(40,)), "synthetic")
    r = calibrate(t, [KZ, CZ], confirm=False, workers=1, max_nfev=8)
    assert {e.status for e in r.estimates} == {"unidentifiable"}
    assert any("cannot tell" in w and KZ in w and CZ in w for w in r.warnings)
    assert any("no residual degrees of freedom" in w for w in r.warnings)


def test_fitted_file_reloads_and_reproduces_the_fit(tmp_path, capsys):
    """The CLI fit (fast loop + full-solver confirmation, in-process) on a 2-cell table."""
    data = synthetic_table(speeds=(100,), waves=(20, 30))
    tp = tmp_path / "target.json"
    tp.write_text(json.dumps(data))
    out, plot = tmp_path / "fitted.yaml", tmp_path / "fit.png"
    code = main(["calibrate", "--target", str(tp), "--fit", KZ, "--bounds", f"{KZ}=1e5:1e6",
                 "--out", str(out), "--plot", str(plot), "--workers", "1", "--no-progress",
                 "--json"])
    o, err = capsys.readouterr()
    assert code == 0, err
    rep = json.loads(o)
    assert plot.stat().st_size > 1000
    assert rep["parameters"][0]["value"] == pytest.approx(TRUE[KZ], rel=0.05)
    # the file reloads as a parameter set and reproduces the reported fit
    p = load_params(out)
    assert ps.get_value(p, KZ) == rep["parameters"][0]["value"]
    t = load_target(tp)
    vals = TargetModel(t, "fast").predict(p).values
    q = fit_quality(t, vals, 1.0)
    assert q.rms_log == pytest.approx(rep["fit"]["after"]["rms_log_ratio"], rel=1e-9, abs=1e-12)
    np.testing.assert_allclose(vals, [it["after"] for it in rep["items"]], rtol=1e-12)
    # the full solver confirmed it, close to the fast model (no irregularity)
    full = np.array([it["full"] for it in rep["items"]])
    np.testing.assert_allclose(full, vals, rtol=0.03)
    assert rep["confirm_simulations"] >= 4
    # the header comments record the fit; --params accepts the file
    text = out.read_text()
    assert re.search(r"# fitted vehicle\.secondary_kz_N_m = ", text)
    assert main(["params", "--show", "--params", str(out)]) == 0


def test_published_preset_reproduces_its_recorded_fit():
    from solver.params import load_preset
    from solver.presets import preset_path
    from tunnelgym.scenario import load_scenario

    path = preset_path("published_calibrated")
    text = path.read_text()
    m = re.search(r"# fitted \(fast\): rms log ratio ([0-9.]+) .*worst ratio ([0-9.]+)", text)
    rms, worst = float(m.group(1)), float(m.group(2))
    target = re.search(r"# command: .*--target (\S+)", text).group(1)
    data = {"comfort": {"80": {"10": 0.034, "20": 0.057, "30": 0.101, "40": 0.183, "50": 0.240,
                               "60": 0.334, "70": None, "80": None},
                        "100": {"10": 0.029, "20": 0.044, "30": 0.071, "40": 0.107, "50": 0.144,
                                "60": 0.196, "70": 0.280, "80": None}}}
    assert target.endswith("published_comfort_thresholds.json")
    t = target_from_dict(data, "published")
    p = load_preset("published_calibrated")
    q = fit_quality(t, TargetModel(t, "fast").predict(p).values, 1.0)
    assert q.rms_log == pytest.approx(rms, abs=2e-4)
    assert q.worst_ratio == pytest.approx(worst, abs=2e-3)
    assert not q.null_violations
    # the defaults are unchanged; the published scenario uses the preset
    assert p != ModelParams() and p.vehicle.secondary_kz_N_m < ModelParams().vehicle.secondary_kz_N_m
    assert load_scenario("published").model_params() == p


BAD_FITS = [
    (["vehicle.secondary_kz"], {}, "'vehicle.secondary_kz' does not exist; did you mean "
                                   "vehicle.secondary_kz_N_m"),
    (["car.mass"], {}, "'car.mass' does not exist"),
    (["simulation.dt_s"], {}, "is a numerical setting"),
    (["vehicle.n_cars"], {}, "an integer setting"),
    ([KZ, KZ], {}, "is given twice"),
    (["vehicle.primary_cx_Ns_m"], {}, "its start value is 0: must be > 0"),
    ([KZ], {CZ: (1e4, 1e5)}, "--bounds given for ['vehicle.secondary_cz_Ns_m'], which are not fitted"),
    (["contact.friction"], {"contact.friction": (0.1, 2.0)},
     "HI=2 is outside the parameter's valid range (ContactParams.friction=2.0 is out of range"),
    (["vehicle.half_wheelbase_m"], {"vehicle.half_wheelbase_m": (0.5, 7.0)},
     "HI=7 is outside the parameter's valid range"),
    ([KZ], {KZ: (0.0, 1e6)}, "LO=0 is out of range: must be > 0"),
    ([KZ], {KZ: (5e5, 1e6)}, "the start value 450000 is outside the bounds"),
]


@pytest.mark.parametrize("fit, bounds, message", BAD_FITS)
def test_bad_fit_fails_before_any_simulation(fit, bounds, message):
    with pytest.raises(ValueError) as e:
        prepare_fit(ModelParams(), fit, bounds)
    assert message in str(e.value)


@pytest.mark.parametrize("extra, message", [
    (["--fit", "vehicle.nope"], "'vehicle.nope' does not exist"),
    (["--fit", KZ, "--bounds", f"{KZ}=1e5"], "is not NAME=LO:HI"),
    (["--fit", KZ, "--bounds", f"{KZ}=a:1e6"], "LO='a' is not a number"),
    (["--fit", KZ, "--bounds", f"{KZ}=1e6:1e5"], "LO=1e+06 is out of range: must be < HI"),
    (["--fit", KZ, "--bounds", "contact.friction=0.1:0.5"], "which are not fitted"),
    (["--fit", KZ, "--params", "no_such_preset"], "no such file, and not a parameter preset"),
    (["--fit", KZ, "--mode", "fast", "--target", "OBS_SPERLING"], "use --mode full"),
    (["--fit", KZ, "--target", "MISSING"], "does not exist"),
])
def test_cli_errors_exit_2_before_any_simulation(tmp_path, capsys, monkeypatch, extra, message):
    import solver.calibration as cal
    import solver.target_model as tm

    def boom(*a, **k):
        raise AssertionError("a model evaluation ran before the input was checked")

    monkeypatch.setattr(tm.TargetModel, "predict_fast", boom)
    monkeypatch.setattr(tm, "run_item", boom)
    monkeypatch.setattr(cal, "run_item", boom)
    tp = tmp_path / "t.json"
    tp.write_text(json.dumps({"comfort": {"100": {"20": 0.03}}}))
    sp = tmp_path / "o.yaml"
    sp.write_text(yaml.safe_dump({"observations": [
        {"speed_kmh": 80, "settlement": {"wavelength_m": 30, "depth_m": 0.04},
         "index": "sperling_vertical", "value": 1.5}]}))
    argv = ["calibrate", "--target", str(tp), "--out", str(tmp_path / "f.yaml"), "--workers", "1"]
    extra = [str(sp) if x == "OBS_SPERLING" else str(tmp_path / "none.json") if x == "MISSING"
             else x for x in extra]
    if "--target" in extra:
        i = argv.index("--target")
        del argv[i:i + 2]
    code = main(argv + extra)
    _, err = capsys.readouterr()
    assert code == 2
    assert message in err
    assert not (tmp_path / "f.yaml").exists()


@pytest.mark.slow
def test_published_fit_from_the_defaults_with_full_confirmation(tmp_path):
    """The preset's fit, redone: 2 parameters, the published 8 x 2 table, full confirmation."""
    from importlib import resources

    table = resources.files("solver") / "data" / "published_comfort_thresholds.json"  # shipped copy
    with resources.as_file(table) as path:
        target = load_target(path)
    r = calibrate(target, [KZ, CZ], {KZ: (1e5, 1e6), CZ: (5e3, 1.5e5)}, workers=2)
    assert r.after.rms_log < 0.5 * r.before.rms_log
    assert r.confirmed.rms_log == pytest.approx(r.after.rms_log, abs=0.01)
    from solver.params import load_preset

    pre = load_preset("published_calibrated")
    for e in r.estimates:
        assert e.value == pytest.approx(ps.get_value(pre, e.name), rel=0.01)


def test_scenario_model_can_start_from_a_parameter_preset():
    from solver.params import load_preset
    from tunnelgym.cli.calibration import load_params_or_preset
    from tunnelgym.scenario import ScenarioError, load_scenario

    sc = load_scenario({"model": {"preset": "published_calibrated",
                                  "vehicle": {"car_body_mass_kg": 50000.0}}})
    p = sc.model_params()
    assert p.vehicle.car_body_mass_kg == 50000.0
    assert p.vehicle.secondary_kz_N_m == load_preset("published_calibrated").vehicle.secondary_kz_N_m
    with pytest.raises(ScenarioError, match="parameter preset 'nope' does not exist"):
        load_scenario({"model": {"preset": "nope"}})
    assert load_params_or_preset("published_calibrated") == load_preset("published_calibrated")
