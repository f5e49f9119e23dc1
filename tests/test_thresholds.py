"""Settlement thresholds (solver.sweeps.thresholds), result cache, surfaces, sweep CLI, figures.

The root-finding logic is checked on an analytic stand-in for the solver (fast, exact roots);
the rest runs the full solver on tiny grids (100/110 km/h over a 20 m trough, max depth 0.1 m,
~0.3 s per simulation once compiled).
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest

from solver.params import ModelParams
from solver.simulate import cosine_trough, simulate
from solver.sweeps import thresholds as th
from solver.sweeps.result_cache import (
    ResultCache,
    atomic_write_json,
    atomic_write_npz,
    hash_payload,
    load_json,
    load_npz,
    solver_fingerprint,
)
from solver.sweeps.thresholds import (
    DepthEvaluator,
    Evaluation,
    Limit,
    ThresholdTable,
    compute_thresholds,
    default_limits,
    derive_seeds,
    find_threshold,
    scan_depths,
)

COMFORT = default_limits()[0]
TOL = 1e-3


@pytest.fixture(autouse=True)
def _cache_dir(tmp_path, monkeypatch):
    d = tmp_path / "cache"
    monkeypatch.setenv("TUNNELGYM_CACHE_DIR", str(d))
    return d


@pytest.fixture(scope="module")
def table():
    """80 and 110 km/h over a 20 m trough, max depth 0.1 m, no cache."""
    return compute_thresholds([80, 110], [20], max_depth_m=0.1, tol_m=TOL, workers=1,
                              use_cache=False)


# ----------------------------------------------------------------------------- analytic stand-in
class FakeEvaluator(DepthEvaluator):
    """index = slope * depth (+ offset); diverges above `diverge_at`; contact lost above `lose_at`."""

    def __init__(self, slope=40.0, offset=0.0, diverge_at=math.inf, lose_at=math.inf):
        super().__init__(100, 20)
        self.slope, self.offset = slope, offset
        self.diverge_at, self.lose_at = diverge_at, lose_at

    def _simulate(self, d):
        self.n_simulations += 1
        if d >= self.diverge_at:
            return Evaluation(d, {}, diverged=True, message="fake divergence")
        return Evaluation(d, {"car_body_acc_front": self.offset + self.slope * d,
                              "wheel_unloading": self.offset / 10 + 2.0 * d,
                              "derailment_coefficient": 0.05},
                          contact_lost=d >= self.lose_at)


def test_scan_and_root_on_analytic_response():
    ev = FakeEvaluator(slope=40.0)
    scan = scan_depths(1.0, 6)
    assert scan[0] == pytest.approx(1 / 32) and scan[-1] == 1.0
    t = find_threshold(ev, COMFORT, scan, TOL)
    assert t.status == "found" and t.cause == "index"
    assert abs(t.depth_m - 1.3 / 40) <= TOL
    assert t.lower_m < 1.3 / 40 <= t.upper_m and t.upper_m - t.lower_m <= 2 * TOL
    n_after_comfort = ev.n_simulations
    u = find_threshold(ev, default_limits()[1], scan, TOL)
    assert abs(u.depth_m - 0.3) <= TOL
    # the scan points below the comfort bracket were not simulated again
    assert ev.n_simulations == len(ev.cache)
    assert ev.n_simulations < n_after_comfort + len(scan) + 12
    q = find_threshold(ev, default_limits()[2], scan, TOL)
    assert q.status == "not_reached" and q.depth_m is None


def test_divergence_and_contact_loss_count_as_exceeding_safety():
    scan = scan_depths(1.0, 6)
    ev = FakeEvaluator(slope=0.5, diverge_at=0.437)
    q = find_threshold(ev, default_limits()[2], scan, TOL)
    assert q.status == "found" and q.cause == "divergence"
    assert abs(q.depth_m - 0.437) <= TOL
    ev = FakeEvaluator(slope=0.5, lose_at=0.21)
    q = find_threshold(ev, default_limits()[2], scan, TOL)
    assert q.cause == "contact_loss" and abs(q.depth_m - 0.21) <= TOL
    c = find_threshold(ev, COMFORT, scan, TOL)  # contact loss does not decide comfort
    assert c.status == "not_reached"


def test_limit_exceeded_without_settlement():
    ev = FakeEvaluator(slope=40.0, offset=2.0)  # e.g. irregularity alone above the limit
    t = find_threshold(ev, COMFORT, scan_depths(1.0, 6), TOL)
    assert t.status == "at_min_depth" and t.depth_m == 0.0


def test_derive_seeds_reproducible():
    a = derive_seeds(7, 4)
    assert a == derive_seeds(7, 4) and len(set(a)) == 4
    assert derive_seeds(7, 2) == a[:2]
    assert derive_seeds(8, 4) != a
    with pytest.raises(ValueError):
        derive_seeds(0, 0)


# ----------------------------------------------------------------------------- full solver
def test_threshold_reproduces_the_limit(table):
    t = table.cell(110, 20).thresholds["comfort"]
    assert t.status == "found" and t.cause == "index"
    at = simulate(110, cosine_trough(20, t.depth_m), irregularity="none").indices
    assert at["car_body_acc_front"] == pytest.approx(COMFORT.value, rel=0.03)
    below = simulate(110, cosine_trough(20, t.lower_m), irregularity="none").indices
    assert below["car_body_acc_front"] < COMFORT.value
    assert t.depth_m - t.lower_m <= TOL + 1e-12
    under = simulate(110, cosine_trough(20, t.depth_m - 2 * TOL), irregularity="none").indices
    assert under["car_body_acc_front"] < COMFORT.value


def test_comfort_threshold_falls_with_speed(table):
    d80 = table.cell(80, 20).depth("comfort")
    d110 = table.cell(110, 20).depth("comfort")
    assert d80 is not None and d110 is not None
    assert d110 <= d80
    # safety is far above comfort: not reached up to 0.1 m (docs/model.md, 'What the published study reports')
    assert table.summary()["safety"] == {"80": {"20": None}, "110": {"20": None}}
    rows = [ln.split() for ln in table.format_text().splitlines() if ln.strip().startswith("20")]
    assert rows[0][-1] != "-" and rows[1][1:] == ["-", "-"]  # comfort found, safety a dash


def test_none_when_max_depth_too_small():
    t = compute_thresholds([100], [20], max_depth_m=0.01, workers=1, use_cache=False,
                           limits=[COMFORT])
    c = t.cell(100, 20)
    assert c.thresholds["comfort"].status == "not_reached"
    assert t.summary(groups=("comfort",)) == {"comfort": {"100": {"20": None}}}
    assert c.n_simulations == len(scan_depths(0.01))


def test_cache_hit_and_changed_parameter_miss(_cache_dir):
    kw = dict(max_depth_m=0.01, limits=[COMFORT], workers=1)
    a = compute_thresholds([100], [20], **kw)
    assert a.n_cached == 0
    files = list((_cache_dir / th.CACHE_NAMESPACE).iterdir())
    assert len(files) == 1 and files[0].suffix == ".json"
    b = compute_thresholds([100], [20], **kw)
    assert b.from_cache and b.same_thresholds(a) and b.key == a.key
    assert b.to_dict()["cells"] == a.to_dict()["cells"]
    heavier = ModelParams().replace(vehicle__car_body_mass_kg=50_000.0)
    c = compute_thresholds([100], [20], params=heavier, **kw)
    assert c.n_cached == 0 and c.key != a.key
    d = compute_thresholds([100], [20], tol_m=5e-4, max_depth_m=0.01, limits=[COMFORT],
                           workers=1)
    assert d.n_cached == 0
    e = compute_thresholds([100], [20], use_cache=False, **kw)
    assert e.n_cached == 0
    assert not [p for p in (_cache_dir / th.CACHE_NAMESPACE).iterdir() if ".tmp" in p.name]


def test_cache_key_covers_inputs_and_source(tmp_path):
    base = {"params": {"vehicle": {"m": 1.0}}, "speeds": [80.0], "tol": 1e-3}
    k = hash_payload(base)
    assert k == hash_payload(dict(reversed(list(base.items()))))
    assert k != hash_payload({**base, "tol": 5e-4})
    assert k != hash_payload({**base, "params": {"vehicle": {"m": 1.0000001}}})
    src = tmp_path / "pkg"
    src.mkdir()
    (src / "a.py").write_text("x = 1\n")
    f1 = solver_fingerprint(src)
    (src / "a.py").write_text("x = 2\n")
    assert solver_fingerprint(src) != f1
    c = ResultCache(tmp_path / "c", "ns")
    assert c.key_for(base) != hash_payload(base)  # fingerprint included
    assert len(solver_fingerprint()) == 64


def test_fingerprint_covers_the_whole_solver_package():
    """The default fingerprint hashes the solver package, not only solver/sweeps/ where the cache
    module lives: an edit of the physics must invalidate every cached result."""
    import pathlib

    import solver
    import solver.sweeps.result_cache as rc

    root = pathlib.Path(solver.__file__).resolve().parent
    assert rc._package_dir() == root
    names = {p.relative_to(root).as_posix() for p in rc._fingerprint_files(root)}
    assert {"simulate.py", "excitation.py", "kernel.py", "fast.py", "sweeps/thresholds.py",
            "sweeps/result_cache.py", "presets/published_calibrated.yaml"} <= names
    assert solver_fingerprint() == solver_fingerprint(root)


def test_atomic_writes_leave_no_temp_files(tmp_path, monkeypatch):
    p = tmp_path / "out" / "r.json"
    atomic_write_json(p, {"a": 1.5, "b": [1, 2]})
    assert load_json(p) == {"a": 1.5, "b": [1, 2]}
    with pytest.raises(TypeError):
        atomic_write_json(p, {"a": object()})
    assert load_json(p) == {"a": 1.5, "b": [1, 2]}
    import solver.sweeps.result_cache as rc

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(rc.os, "replace", boom)
    with pytest.raises(OSError):
        atomic_write_json(p, {"a": 2})
    with pytest.raises(OSError):
        atomic_write_npz(tmp_path / "out" / "x.npz", {"x": np.arange(3)})
    monkeypatch.undo()
    assert sorted(f.name for f in (tmp_path / "out").iterdir()) == ["r.json"]
    assert load_json(p) == {"a": 1.5, "b": [1, 2]}
    atomic_write_npz(tmp_path / "out" / "x.npz", {"x": np.arange(3)})
    assert load_npz(tmp_path / "out" / "x.npz")["x"].tolist() == [0, 1, 2]
    assert sorted(f.name for f in (tmp_path / "out").iterdir()) == ["r.json", "x.npz"]


def test_corrupt_cache_file_is_a_miss(tmp_path):
    c = ResultCache(tmp_path, "ns")
    k = c.key_for({"x": 1})
    c.put_json(k, {"v": 1})
    assert c.get_json(k) == {"v": 1}
    c.path(k, ".json").write_text("{truncated")
    assert c.get_json(k) is None
    assert ResultCache(tmp_path, "ns", enabled=False).get_json(k) is None


def test_thresholds_over_irregularity_seeds():
    t = compute_thresholds([100], [20], max_depth_m=0.1, tol_m=2e-3, limits=[COMFORT],
                           irregularity="german-low", n_seeds=2, base_seed=3, workers=1,
                           use_cache=False)
    assert t.seeds == derive_seeds(3, 2)
    d = t.depths("comfort")[0, 0]
    assert np.all(np.isfinite(d)) and d[0] != d[1]
    st = t.stats("comfort")
    assert st["mean"][0, 0] == pytest.approx(d.mean())
    assert st["std"][0, 0] == pytest.approx(np.std(d, ddof=1))
    assert st["n_reached"][0, 0] == 2
    row = [r for r in t.csv_rows() if r["limit"] == "comfort"][0]
    assert row["n_seeds"] == 2 and len(row["depth_per_seed_m"].split(";")) == 2
    assert "+/-" in t.format_text()
    # JSON round trip of the whole table
    u = ThresholdTable.from_dict(json.loads(json.dumps(t.to_dict())))
    assert u.same_thresholds(t)


def test_bad_inputs_raise_value_error():
    with pytest.raises(ValueError, match="speeds_kmh"):
        compute_thresholds([1000], [20], use_cache=False)
    with pytest.raises(ValueError, match="duplicate"):
        compute_thresholds([80, 80], [20], use_cache=False)
    with pytest.raises(ValueError, match="max_depth_m"):
        compute_thresholds([80], [20], max_depth_m=-1, use_cache=False)
    with pytest.raises(ValueError, match="irregularity"):
        compute_thresholds([80], [20], irregularity="bumpy", use_cache=False)
    with pytest.raises(ValueError, match="comfort_index"):
        default_limits("car_body_roll_acc")
    with pytest.raises(ValueError):
        Limit("x", "wheel_unloading", -1.0, "safety")


# ----------------------------------------------------------------------------- surfaces
def test_surface_roundtrip_and_figure(tmp_path):
    from solver.sweeps.surfaces import ResponseSurface, compute_surface
    from tunnelgym.plot_sweeps import plot_surface

    s = compute_surface([100], [10, 20], [0.01, 0.02], workers=1)
    assert s.shape == (1, 2, 2)
    a = s.index("car_body_acc_front")
    assert np.all(a[0, :, 1] > a[0, :, 0])  # grows with amplitude
    ref = simulate(100, cosine_trough(20, 0.02), irregularity="none").indices
    assert a[0, 1, 1] == pytest.approx(ref["car_body_acc_front"], rel=1e-12)
    for name in ("s.npz", "s.json"):
        s.save(tmp_path / name)
        t = ResponseSurface.load(tmp_path / name)
        np.testing.assert_array_equal(t.index("wheel_unloading"), s.index("wheel_unloading"))
        np.testing.assert_array_equal(t.depths_m, s.depths_m)
    again = compute_surface([100], [10, 20], [0.01, 0.02], workers=1)
    assert again.meta["n_cached_cells"] == 2
    np.testing.assert_array_equal(again.index("car_body_acc_front"), a)
    out = plot_surface(s, tmp_path / "fig" / "surface.png")
    assert out.stat().st_size > 10_000
    with pytest.raises(ValueError):
        s.save(tmp_path / "s.txt")


def test_threshold_figure(table, tmp_path):
    from tunnelgym.plot_sweeps import plot_threshold_table

    out = plot_threshold_table(table, tmp_path / "t.png")
    assert out.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError):
        plot_threshold_table(table, tmp_path / "t.gif")


# ----------------------------------------------------------------------------- CLI
def _sweep_parser():
    from tunnelgym.cli.solver_commands import add_surface_parser, add_thresholds_parser

    p = argparse.ArgumentParser(prog="tunnelgym")
    sub = p.add_subparsers(dest="command", required=True)
    add_thresholds_parser(sub)
    add_surface_parser(sub)
    return p


def _run(argv):
    args = _sweep_parser().parse_args(argv)
    return args._run(args)


def test_cli_thresholds_json_keys_as_written(capsys, tmp_path):
    argv = ["thresholds", "--speeds", "100", "--wavelengths", "20.0", "--max-depth", "0.1",
            "--json"]
    assert _run(argv) == 0
    out, err = capsys.readouterr()
    lines = out.splitlines()
    assert len(lines) == 1
    doc = json.loads(lines[0])
    assert set(doc) == {"comfort", "safety"}
    assert list(doc["comfort"]) == ["100"] and list(doc["comfort"]["100"]) == ["20.0"]
    assert 0.01 < doc["comfort"]["100"]["20.0"] < 0.1
    assert doc["safety"]["100"]["20.0"] is None
    # readable table and CSV (from the cache: same numbers, keys as written again)
    csv_path = tmp_path / "t.csv"
    assert _run(["thresholds", "--speeds", "100", "--wavelengths", "20", "--max-depth", "0.1",
                 "--csv", str(csv_path)]) == 0
    out, _ = capsys.readouterr()
    assert "Comfort threshold" in out and "Safety threshold" in out and "from the cache" in out
    rows = csv_path.read_text().splitlines()
    assert rows[0].startswith("speed_kmh,wavelength_m,limit")
    assert len(rows) == 1 + 4  # comfort, unloading, derailment coefficient, safety


def test_cli_bad_lists_raise_value_error():
    with pytest.raises(ValueError):
        _run(["thresholds", "--speeds", "80,,90", "--wavelengths", "20"])
    with pytest.raises(ValueError, match="duplicate"):
        _run(["thresholds", "--speeds", "80,80", "--wavelengths", "20"])
    with pytest.raises(ValueError):
        _run(["surface", "--speeds", "80", "--wavelengths", "20", "--depths", "x"])
    with pytest.raises(ValueError):
        _run(["surface", "--speeds", "80", "--wavelengths", "20", "--depths", "0.01",
              "--out", "s.txt"])


def test_cli_surface_writes_files(capsys, tmp_path):
    out = tmp_path / "s.npz"
    fig = tmp_path / "s.png"
    assert _run(["surface", "--speeds", "100", "--wavelengths", "20", "--depths", "0.01,0.02",
                 "--out", str(out), "--plot", str(fig)]) == 0
    assert out.is_file() and fig.is_file()
    assert "Response surface" in capsys.readouterr().out


def test_main_cli_registration(capsys):
    """If tunnelgym.cli registers the sweep commands, `main` runs them (else skipped)."""
    from tunnelgym import cli

    try:
        code = cli.main(["thresholds", "--speeds", "100", "--wavelengths", "20",
                         "--max-depth", "0.1", "--json"])
    except SystemExit:  # pragma: no cover
        code = 2
    out, err = capsys.readouterr()
    if code == 2 and "invalid choice" in err:
        pytest.skip("thresholds is not registered in tunnelgym.cli yet")
    assert code == 0, err
    assert set(json.loads(out)) == {"comfort", "safety"}
    assert cli.main(["thresholds", "--speeds", "100,abc", "--wavelengths", "20"]) == 2


def test_fast_mode_reproduces_full_thresholds(tmp_path):
    """mode='fast' (the FFT evaluator judging every depth) gives the full solver's thresholds
    within 3 % or 2 mm, and refuses a comfort index it does not compute."""
    from solver.sweeps.thresholds import compute_thresholds

    kw = dict(max_depth_m=0.4, tol_m=1e-3, workers=1, use_cache=False, progress=False)
    full = compute_thresholds([110], [10, 40], mode="full", **kw).summary()
    fast = compute_thresholds([110], [10, 40], mode="fast", **kw).summary()
    for group in ("comfort", "safety"):
        for wl in ("10", "40"):
            a, b = full[group]["110"][wl], fast[group]["110"][wl]
            assert (a is None) == (b is None)
            if a is not None:
                assert abs(a - b) <= max(0.03 * a, 0.002), (group, wl, a, b)
    with pytest.raises(ValueError, match="comfort_index"):
        compute_thresholds([110], [10], mode="fast", comfort_index="car_body_acc_rear", **kw)
