"""Global sensitivity (solver.sensitivity, `tunnelgym sensitivity`): Sobol' indices of the
Ishigami function through the same code path (sampling, chunks on a process pool, SALib
analysis) match the closed form; a parameter the thresholds do not depend on gets ~0; the
command checks its input before any run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from solver.sensitivity import Ishigami, ThresholdModel, Variable, run_sensitivity
from tunnelgym.cli import main

KZ, CZ, KY = "vehicle.secondary_kz_N_m", "vehicle.secondary_cz_Ns_m", "vehicle.secondary_ky_N_m"


@pytest.fixture(autouse=True)
def _own_result_cache(tmp_path, monkeypatch):
    """Each test's evaluations go to a result cache of its own (not ~/.cache/tunnelgym, and no
    test reads another's results)."""
    monkeypatch.setenv("TUNNELGYM_CACHE_DIR", str(tmp_path / "result-cache"))


def test_sobol_of_ishigami_matches_closed_form_on_a_process_pool():
    f = Ishigami()
    r = run_sensitivity(f, f.variables(), "sobol", 1024, seed=3, workers=2)
    assert r.executor == "processes" and r.n_evaluations == 1024 * 5
    exact = f.closed_form()
    ind = r.indices["f"]
    np.testing.assert_allclose(ind["S1"], exact["S1"], atol=0.04)
    np.testing.assert_allclose(ind["ST"], exact["ST"], atol=0.04)
    # the bootstrap half-widths are of the size of the sampling error
    assert np.all(ind["S1_conf"] > 0) and np.all(ind["S1_conf"] < 0.1)
    assert np.all(np.abs(ind["S1"] - exact["S1"]) < 3 * ind["S1_conf"] + 0.01)


def test_morris_ranks_ishigami_inputs():
    f = Ishigami()
    r = run_sensitivity(f, f.variables(), "morris", 40, seed=1, workers=1)
    mu = r.indices["f"]["mu_star"]
    assert np.all(mu > 0.5) and r.n_evaluations == 40 * 4
    assert np.all(r.indices["f"]["mu_star_conf"] > 0)


def test_threshold_sensitivity_ignores_a_parameter_it_does_not_depend_on():
    names = [KZ, KY]
    m = ThresholdModel([100], [20, 40], names, ("comfort",))
    r = run_sensitivity(m, [Variable(KZ, 2e5, 6e5), Variable(KY, 1e5, 4e5)], "sobol", 8,
                        workers=1)
    ind = r.indices["comfort"]
    assert ind["ST"][0] > 0.5
    assert abs(ind["ST"][1]) < 1e-6 and abs(ind["S1"][1]) < 1e-6
    assert "Output comfort" in r.format_text()


def test_cli_sensitivity_json_and_plot(tmp_path, capsys):
    plot = tmp_path / "s.png"
    code = main(["sensitivity", "--speeds", "100", "--wavelengths", "20", "--vary",
                 f"{KZ}=2e5:6e5", f"{CZ}=2e4:8e4", "--method", "morris", "--samples", "3",
                 "--outputs", "comfort,car_body_acc_front", "--depth", "0.02", "--workers", "1",
                 "--plot", str(plot), "--json", "--no-progress"])
    out, err = capsys.readouterr()
    assert code == 0, err
    d = json.loads(out)
    assert d["n_evaluations"] == 9 and set(d["outputs"]) == {"comfort", "car_body_acc_front"}
    assert len(d["outputs"]["comfort"]["indices"]["mu_star"]) == 2
    assert plot.stat().st_size > 1000


@pytest.mark.parametrize("extra, message", [
    (["--samples", "12"], "needs a power of 2 (e.g. 8 or 16)"),
    (["--outputs", "comfort,sperling_vertical"], "use --mode full"),
    (["--outputs", "comfort,height"], "unknown output(s) ['height']"),
    (["--outputs", "car_body_acc_front"], "need the trough depth --depth"),
    (["--depth", "0.02"], "--depth applies to index outputs only"),
    (["--vary", "vehicle.nope=1:2"], "'vehicle.nope' does not exist"),
    (["--vary", f"{KZ}=2e5"], "is not NAME=LO:HI"),
    (["--vary", "contact.friction=0.1:3"], "HI=3 is outside the parameter's valid range"),
    (["--vary", f"{KZ}=2e5:6e5"], "is given twice"),
    (["--speeds", "100,100"], "has duplicate values"),
    (["--method", "morris", "--levels", "3"], "--levels=3 is out of range: must be even"),
])
def test_cli_sensitivity_errors(capsys, monkeypatch, extra, message):
    import solver.sensitivity as sens

    def boom(*a, **k):
        raise AssertionError("a model evaluation ran before the input was checked")

    monkeypatch.setattr(sens, "_evaluate_chunk", boom)
    argv = ["sensitivity", "--speeds", "100", "--wavelengths", "20", "--vary", f"{KZ}=2e5:6e5",
            "--workers", "1"]
    if extra[0] == "--speeds":
        argv[2] = extra[1]
        extra = []
    code = main(argv + extra)
    _, err = capsys.readouterr()
    assert code == 2
    assert message in err
