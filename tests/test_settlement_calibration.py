"""The settlement process against the calibration of docs/environment.md, 'Settlement growth and
monitoring' (300 lines per preset, 10 years, 1.2 km, do-nothing): trough depths and the deepest point of each line."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tunnelgym.scenario import load_scenario
from tunnelgym.settlement_process import power_law
from tunnelgym.settlement_stats import TARGETS, check_targets, line_grid_m, main, settlement_stats

SEEDS = 300


@pytest.fixture(scope="module")
def stats() -> dict:
    return {name: settlement_stats(name, n_seeds=SEEDS) for name in ("default", "soft_clay", "stable")}


def test_counted_as_the_environment_lays_out_its_line(stats: dict):
    from tunnelgym.env import RAIL_MAP_PAD_M, TunnelMaintenanceEnv
    from tunnelgym.settlement_stats import GRID_PAD_M

    assert GRID_PAD_M == RAIL_MAP_PAD_M
    for name in ("default", "soft_clay"):
        env = TunnelMaintenanceEnv(n_sections=12, scenario=name)
        np.testing.assert_array_equal(line_grid_m(env.scenario, 12), env.x_m)
        assert stats[name]["line_length_m"] == env.line_length_m == 1200.0
    s = stats["default"]
    assert s["n_seeds"] == SEEDS and s["years"] == 10.0
    assert s["n_troughs"] > 12 * SEEDS  # ~12 regular troughs per line, hotspots and events on top


def test_default_trough_depths(stats: dict):
    """Mean 10-year local depth ~40 mm (range 10-300 mm), hotspots and events' troughs included."""
    s = stats["default"]
    assert 0.030 <= s["trough_mean_m"] <= 0.050
    assert s["trough_p99_m"] <= 0.300


def test_default_deepest_point(stats: dict):
    """The deepest point of the default line after 10 years: around 60-150 mm, seldom beyond 300 mm."""
    s = stats["default"]
    assert 0.060 <= s["deepest_median_m"] <= 0.150
    assert s["deepest_p99_m"] <= 0.300


def test_soft_clay_deepest_point(stats: dict):
    assert 0.150 <= stats["soft_clay"]["deepest_median_m"] <= 0.300


def test_stable_deepest_point(stats: dict):
    assert stats["stable"]["deepest_p99_m"] <= 0.030


def test_presets_ordered(stats: dict):
    d = {k: v["deepest_median_m"] for k, v in stats.items()}
    assert d["soft_clay"] > d["default"] > d["stable"]


def test_module_targets_are_the_ones_asserted(stats: dict):
    assert TARGETS["default"] == {"trough_mean_m": (0.030, 0.050), "trough_p99_m": (None, 0.300),
                                  "deepest_median_m": (0.060, 0.150), "deepest_p99_m": (None, 0.300)}
    assert TARGETS["soft_clay"] == {"deepest_median_m": (0.150, 0.300)}
    assert TARGETS["stable"] == {"deepest_p99_m": (None, 0.030)}
    for name, s in stats.items():
        assert check_targets(s, TARGETS[name]) == []
    miss = check_targets({**stats["stable"], "deepest_p99_m": 0.031}, TARGETS["stable"])
    assert miss == ["stable: deepest_p99_m=31.0 mm, target <= 30 mm"]


def test_half_in_year_one_at_b_03():
    """b = 0.3, t0 = 0: half of the 10-year depth in year 1, of the mean curve over all the troughs a
    line starts with (hotspots included; no events)."""
    assert float(power_law(1.0, 0.3, 0.0) / power_law(10.0, 0.3, 0.0)) == pytest.approx(0.501, abs=1e-3)
    sc = load_scenario(None, overrides={"troughs": {"exponent_b": 0.3, "age_t0_years": 0.0},
                                        "events": {"rate_per_km_year": 0.0}})
    s = settlement_stats(sc, n_seeds=150)
    assert s["first_year_share"] == pytest.approx(0.501, abs=0.03)


def test_first_year_share_of_the_default_follows_its_power_law(stats: dict):
    tr = load_scenario().troughs
    g = float(power_law(1.0, tr.exponent_b, tr.age_t0_years) / power_law(10.0, tr.exponent_b, tr.age_t0_years))
    assert stats["default"]["first_year_share"] == pytest.approx(g, abs=0.03)


@pytest.mark.parametrize("kw, name", [({"n_seeds": 0}, "n_seeds=0"), ({"n_seeds": 2.5}, "n_seeds=2.5"),
                                      ({"years": 0.3}, "years=0.3"), ({"years": math.inf}, "years=inf"),
                                      ({"n_sections": 0}, "n_sections=0"), ({"seed": -1}, "seed=-1")])
def test_bad_arguments_name_the_parameter(kw: dict, name: str):
    with pytest.raises(ValueError, match=name):
        settlement_stats("default", **kw)


def test_page_is_written(tmp_path, capsys):
    out = tmp_path / "cal.md"
    assert main(["--out", str(out), "--seeds", "3"]) == 0
    text = out.read_text()
    assert text.startswith("# Settlement calibration")
    assert f"--out {out} --seeds 3" in text and "3 lines per preset" in text
    for row in ("| default | trough depth, mean | 30-50 mm |",
                "| default | trough depth, 99th percentile | <= 300 mm |",
                "| default | deepest point, median | 60-150 mm |",
                "| default | deepest point, 99th percentile | <= 300 mm |",
                "| soft_clay | deepest point, median | 150-300 mm |",
                "| stable | deepest point, 99th percentile | <= 30 mm |"):
        assert row in text
    for name in ("default", "soft_clay", "stable", "published"):
        assert sum(line.startswith(f"| {name} | ") for line in text.splitlines()) == 1 + len(TARGETS.get(name, {}))
    assert "troughs: mean" in capsys.readouterr().out
