"""`calibrate` and `sensitivity` keep every evaluation as it returns (solver.sweeps.driver.run_cells).

Each model evaluation of a fit (a fast-model prediction at one parameter point, a full-solver
item) and each chunk of sensitivity samples goes into the per-cell result cache the moment it
returns; a Ctrl-C exits 130 and says how many were kept; the same command run again computes only
what is missing and gives what an uninterrupted run gives, bit for bit. Here: the Python API
interrupted after k evaluations (in-process), the CLI interrupted the same way (exit code, message,
resume, --no-cache), and `sensitivity` on a local pool of 2 workers stopped by SIGINT to its process
group, as a terminal's Ctrl-C does. The models are the cheapest there are: the Ishigami function,
and the fast evaluator on a 1 x 2 comfort table.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import solver.calibration as cal
import solver.sensitivity as sens
from solver import param_space as ps
from solver.params import ModelParams
from solver.sweeps.driver import SweepInterrupted
from solver.target_model import TargetModel
from solver.targets import target_from_dict
from tunnelgym.cli import main

ROOT = Path(__file__).resolve().parents[1]
KZ, CZ = "vehicle.secondary_kz_N_m", "vehicle.secondary_cz_Ns_m"
#: parts of a result that differ between two runs of the same command (times, cache use)
VOLATILE = ("wall_time_s", "executor", "result_cache", "out")


def _strip(obj):
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in VOLATILE}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def _counting(monkeypatch, module, name, interrupt_at=None):
    """Replace ``module.name`` by a wrapper that counts its calls and raises KeyboardInterrupt
    at call ``interrupt_at`` (1-based); returns the list of calls."""
    real = getattr(module, name)
    calls: list[object] = []

    def wrapper(task):
        calls.append(task)
        if interrupt_at is not None and len(calls) == interrupt_at:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(module, name, wrapper)
    return calls


def _main(argv, monkeypatch, cache_dir) -> tuple[int, str, str]:
    monkeypatch.setenv("TUNNELGYM_CACHE_DIR", str(cache_dir))
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


# ----------------------------------------------------------------------------- sensitivity
def test_sensitivity_interrupted_keeps_its_chunks_and_the_rerun_is_bit_identical(tmp_path, monkeypatch):
    f = sens.Ishigami()
    kw = dict(method="sobol", n_samples=64, seed=0, workers=1, keep_samples=True)
    calls = _counting(monkeypatch, sens, "_evaluate_chunk", interrupt_at=4)
    with pytest.raises(SweepInterrupted) as info:
        sens.run_sensitivity(f, f.variables(), cache_dir=tmp_path, **kw)
    root = tmp_path / sens.CACHE_NAMESPACE
    assert len(list(root.glob("*.json"))) == 3, "the chunks finished before the interrupt are kept"
    assert (info.value.n_kept, info.value.n_cells) == (3, 32)
    assert "3 of 32 sample chunks kept in the result cache" in str(info.value)
    assert "run the same command again to resume: it computes only the 29 missing" in str(info.value)

    calls = _counting(monkeypatch, sens, "_evaluate_chunk")
    resumed = sens.run_sensitivity(f, f.variables(), cache_dir=tmp_path, **kw)
    assert len(calls) == 29 and (resumed.cache_hits, resumed.n_chunks) == (3, 32)
    assert "Result cache: 3 of 32 sample chunk(s) read back" in resumed.format_text()
    fresh = sens.run_sensitivity(f, f.variables(), use_cache=False, **kw)
    assert fresh.cache_root is None and fresh.cache_hits == 0
    assert np.array_equal(resumed.values, fresh.values) and np.array_equal(resumed.samples, fresh.samples)
    for k, v in fresh.indices["f"].items():  # bit for bit, the bootstrap half-widths too
        assert np.array_equal(resumed.indices["f"][k], v), k
    assert resumed.output_stats == fresh.output_stats
    # now everything comes from the cache: no evaluation at all, the same indices
    calls = _counting(monkeypatch, sens, "_evaluate_chunk")
    again = sens.run_sensitivity(f, f.variables(), cache_dir=tmp_path, **kw)
    assert calls == [] and again.cache_hits == 32 and again.executor == "cache"
    assert _strip(again.to_dict()) == _strip(fresh.to_dict())
    # another input (here b of the function) is another key: nothing is shared
    other = sens.run_sensitivity(sens.Ishigami(b=0.2), f.variables(), cache_dir=tmp_path, **kw)
    assert other.cache_hits == 0


def test_sensitivity_of_a_model_without_cache_payload_runs_uncached(tmp_path):
    class Plain:
        output_names = ["f"]

        def evaluate(self, X):
            return np.sum(np.asarray(X) ** 2, axis=1)[:, None]

    v = [sens.Variable("a", 0.0, 1.0), sens.Variable("b", 0.0, 2.0)]
    r = sens.run_sensitivity(Plain(), v, "morris", 4, workers=1, cache_dir=tmp_path)
    assert r.cache_root is None and not list(tmp_path.rglob("*.json"))
    assert "Result cache: not used" in r.format_text()


SENS = ["sensitivity", "--speeds", "100", "--wavelengths", "20", "--vary", f"{KZ}=2e5:6e5",
        "--method", "morris", "--samples", "3", "--outputs", "comfort", "--no-progress"]


def test_cli_sensitivity_interrupt_exits_130_and_the_same_command_resumes(tmp_path, monkeypatch):
    argv = SENS + ["--workers", "1", "--json"]
    _counting(monkeypatch, sens, "_evaluate_chunk", interrupt_at=3)
    code, out, err = _main(argv, monkeypatch, tmp_path)
    assert code == 130 and out == ""
    assert "tunnelgym: interrupted: 2 of 6 sample chunks kept in the result cache" in err, err
    assert "run the same command again to resume" in err and "Traceback" not in err
    assert len(list(tmp_path.glob("*/*.json"))) == 2
    calls = _counting(monkeypatch, sens, "_evaluate_chunk")
    code, resumed, err = _main(argv, monkeypatch, tmp_path)
    assert code == 0, err
    assert len(calls) == 4, "the rerun evaluates only the missing chunks"
    assert json.loads(resumed)["result_cache"]["hits"] == 2
    code, text, _ = _main(argv[:-1], monkeypatch, tmp_path)
    assert code == 0 and "Result cache: 6 of 6 sample chunk(s) read back" in text
    # --no-cache: neither read nor written, and an interruption says nothing was kept
    code, fresh, _ = _main(argv + ["--no-cache"], monkeypatch, tmp_path / "unused")
    assert code == 0 and not (tmp_path / "unused").exists()
    assert _strip(json.loads(resumed)) == _strip(json.loads(fresh))
    assert json.loads(fresh)["result_cache"] == {"hits": 0, "tasks": 6, "directory": None}
    _counting(monkeypatch, sens, "_evaluate_chunk", interrupt_at=2)
    code, out, err = _main(argv + ["--no-cache"], monkeypatch, tmp_path / "unused")
    assert code == 130 and "tunnelgym: interrupted: none of 6 sample chunks kept: the result cache is " \
        "disabled" in err, err
    assert not (tmp_path / "unused").exists()


@pytest.mark.skipif(sys.platform != "linux", reason="sends a signal to a process group")
def test_ctrl_c_on_a_local_pool_sensitivity_keeps_the_finished_chunks(tmp_path):
    argv = [sys.executable, "-m", "tunnelgym.cli", "sensitivity", "--speeds", "100", "--wavelengths", "20",
            "--vary", f"{KZ}=2e5:6e5", "--method", "morris", "--samples", "8", "--outputs", "comfort",
            "--no-progress", "--workers", "2"]
    env = dict(os.environ, TUNNELGYM_CACHE_DIR=str(tmp_path))
    proc = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not list(tmp_path.glob("*/*.json")) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C: the parent and its workers
        out, err = proc.communicate(timeout=30)
        stopped_s = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    kept = len(list(tmp_path.glob("*/*.json")))
    assert proc.returncode == 130, (proc.returncode, err)
    assert stopped_s < 10, f"took {stopped_s:.1f} s to stop"
    assert f"tunnelgym: interrupted: {kept} of 16 sample chunks kept in the result cache" in err, err
    assert 1 <= kept < 16 and "run the same command again" in err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert out == ""


# ----------------------------------------------------------------------------- calibrate
def _table() -> dict:
    """A 1 x 2 comfort table made by the fast model with kz x0.6 and cz x2 of the defaults."""
    data = {"comfort": {"100": {"10": 1.0, "40": 1.0}}}
    true = ps.with_values(ModelParams(), {KZ: 0.27e6, CZ: 60.0e3})
    vals = TargetModel(target_from_dict(data, "synthetic"), "fast").predict(true).values
    data["comfort"]["100"] = {"10": float(vals[0]), "40": float(vals[1])}
    return data


def test_calibrate_interrupted_keeps_its_evaluations_and_the_rerun_is_bit_identical(tmp_path, monkeypatch):
    target = target_from_dict(_table(), "synthetic")
    kw = dict(confirm=False, workers=1, max_nfev=12, cache_dir=tmp_path)
    _counting(monkeypatch, cal, "_predict_point", interrupt_at=6)
    with pytest.raises(SweepInterrupted) as info:
        cal.calibrate(target, [KZ, CZ], **kw)
    kept = list((tmp_path / cal.CACHE_NAMESPACE).glob("*.json"))
    assert len(kept) == 5 and (info.value.n_kept, info.value.n_cells) == (5, 6)
    msg = str(info.value)
    assert msg.startswith("5 of the 6 model evaluations requested so far kept in the result cache"), msg
    assert "run the same command again to resume" in msg

    calls = _counting(monkeypatch, cal, "_predict_point")
    resumed = cal.calibrate(target, [KZ, CZ], **kw)
    assert resumed.cache_hits == 5 and resumed.cache_tasks == resumed.n_evaluations
    assert len(calls) == resumed.n_evaluations - 5, "the rerun computes only the missing points"
    assert "Result cache: 5 of " in resumed.format_text()
    fresh = cal.calibrate(target, [KZ, CZ], **dict(kw, use_cache=False))
    assert fresh.cache_root is None and fresh.cache_hits == 0
    assert _strip(resumed.to_dict()) == _strip(fresh.to_dict())  # floats compared with ==
    assert resumed.fitted_params == fresh.fitted_params
    assert [e.value for e in resumed.estimates] == [e.value for e in fresh.estimates]
    # the same target from another file shares the evaluations; another target does not
    again = cal.calibrate(target_from_dict(_table(), "elsewhere.json"), [KZ, CZ], **kw)
    assert again.cache_hits == again.cache_tasks == fresh.n_evaluations
    other = _table()
    other["comfort"]["100"]["40"] *= 1.1
    assert cal.calibrate(target_from_dict(other, "x"), [KZ, CZ], **kw).cache_hits == 0


def _fake_item(task):
    """A stand-in for the full solver (seconds per simulation): a deterministic function of the
    parameters and the fast model's start depth."""
    kz = ps.get_value(task.params, KZ)
    return float(task.start_m) * (kz / 0.45e6) ** 0.1, False, 2, []


def test_full_solver_items_of_a_fit_and_of_its_confirmation_are_kept(tmp_path, monkeypatch):
    target = target_from_dict(_table(), "synthetic")
    kw = dict(workers=1, max_nfev=6, cache_dir=tmp_path)
    # the confirmation: interrupted at its second item, after the fast fit
    monkeypatch.setattr(cal, "run_item", _fake_item)
    calls = _counting(monkeypatch, cal, "run_item", interrupt_at=2)
    with pytest.raises(SweepInterrupted) as info:
        cal.calibrate(target, [KZ], **kw)
    msg = str(info.value)
    assert " model evaluations and 1 of the 2 full-solver confirmation runs requested so far kept" in msg, msg
    monkeypatch.setattr(cal, "run_item", _fake_item)
    calls = _counting(monkeypatch, cal, "run_item")
    points = _counting(monkeypatch, cal, "_predict_point")
    resumed = cal.calibrate(target, [KZ], **kw)
    assert len(points) == 0 and len(calls) == 1, "only the missing confirmation item runs"
    assert resumed.n_confirm_simulations == 4
    fresh = cal.calibrate(target, [KZ], **dict(kw, use_cache=False))
    assert _strip(resumed.to_dict()) == _strip(fresh.to_dict())
    # the full solver in the loop: one task per item and point
    full = dict(kw, mode="full", max_nfev=4, cache_dir=tmp_path / "full")
    monkeypatch.setattr(cal, "run_item", _fake_item)
    calls = _counting(monkeypatch, cal, "run_item", interrupt_at=4)
    with pytest.raises(SweepInterrupted, match="3 of the 4 full-solver item runs requested so far kept"):
        cal.calibrate(target, [KZ], **full)
    monkeypatch.setattr(cal, "run_item", _fake_item)
    calls = _counting(monkeypatch, cal, "run_item")
    resumed = cal.calibrate(target, [KZ], **full)
    assert resumed.cache_hits == 3 and len(calls) == resumed.cache_tasks - 3
    assert _strip(resumed.to_dict()) == _strip(cal.calibrate(target, [KZ], **dict(full, use_cache=False)).to_dict())


def test_cli_calibrate_interrupt_exits_130_and_the_same_command_resumes(tmp_path, monkeypatch):
    tp = tmp_path / "target.json"
    tp.write_text(json.dumps(_table()))
    out_file = tmp_path / "fitted.yaml"
    argv = ["calibrate", "--target", str(tp), "--fit", KZ, "--no-confirm", "--max-evaluations", "8",
            "--workers", "1", "--no-progress", "--out", str(out_file), "--json"]
    cache = tmp_path / "cache"
    _counting(monkeypatch, cal, "_predict_point", interrupt_at=3)
    code, out, err = _main(argv, monkeypatch, cache)
    assert code == 130 and out == ""
    assert "tunnelgym: interrupted: 2 of the 3 model evaluations requested so far kept in the result cache" \
        in err, err
    assert "run the same command again to resume" in err and "Traceback" not in err
    assert not out_file.exists()
    calls = _counting(monkeypatch, cal, "_predict_point")
    code, resumed, err = _main(argv, monkeypatch, cache)
    assert code == 0, err
    rep = json.loads(resumed)
    assert rep["result_cache"]["hits"] == 2 and len(calls) == rep["optimizer"]["evaluations"] - 2
    written = out_file.read_text()
    code, fresh, _ = _main(argv + ["--no-cache"], monkeypatch, tmp_path / "unused")
    assert code == 0 and not (tmp_path / "unused").exists()
    assert _strip(rep) == _strip(json.loads(fresh))
    assert out_file.read_text() == written  # the same fitted file
    code, text, _ = _main(argv[:-1], monkeypatch, cache)
    assert code == 0 and f"Result cache: {rep['result_cache']['tasks']} of {rep['result_cache']['tasks']}" in text
    _counting(monkeypatch, cal, "_predict_point", interrupt_at=2)
    code, _, err = _main(argv + ["--no-cache"], monkeypatch, tmp_path / "unused")
    assert code == 130 and "interrupted: none of 2 model evaluations kept: the result cache is disabled" in err
