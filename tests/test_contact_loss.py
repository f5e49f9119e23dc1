"""Contact loss (issue 8 item 3): one definition for the full solver and the fast evaluator,
no impossible index where a wheel leaves the rail, and the loss reported with its time and
place in the result, the CLI table and the JSON."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from solver import cosine_trough, simulate
from solver import indices as ix
from solver.fast import FastEvaluator, fast_indices
from solver.sweeps.thresholds import DepthEvaluator, Evaluation, default_limits, exceedance
from tunnelgym.cli import main

# 110 km/h over a 10 m trough (no irregularity): 0.22 m unloads a wheel to ~0.875 (contact
# kept), 0.25 m and 0.3 m lift it off the rail.
KEPT_M, LOST_M, DEEP_M = 0.22, 0.25, 0.30


@pytest.fixture(scope="module")
def runs():
    return {A: simulate(110, cosine_trough(10, A), "none") for A in (KEPT_M, LOST_M, DEEP_M)}


def _filtered_loads(r):
    P = ix.lowpass(np.moveaxis(r.wheel_load_N, 0, -1), r.sample_rate_hz, ix.WHEEL_FORCE_FILTER_HZ)
    return np.moveaxis(P, -1, 0)  # (n, n_ws, 2)


def test_one_named_threshold_with_its_justification():
    assert ix.CONTACT_LOSS_LOAD_N == 1.0e3
    doc = ix.contact_lost.__doc__ + ix.contact_loss_unloading.__doc__
    assert "CONTACT_LOSS_LOAD_N" in doc
    P0 = 75.71e3
    assert ix.contact_loss_unloading(P0) == pytest.approx(1.0 - 1.0e3 / P0)
    np.testing.assert_array_equal(ix.contact_lost([0.0, 999.0, 1000.0, 5e4]),
                                  [True, True, False, False])
    import solver.fast as fast
    assert not hasattr(fast, "CONTACT_LOSS_UNLOADING")   # no second definition


def test_full_solver_flag_is_the_shared_definition(runs):
    for A, r in runs.items():
        P = _filtered_loads(r)
        assert r.contact_lost == bool(ix.contact_lost(P).any()), A
    assert not runs[KEPT_M].contact_lost
    assert runs[LOST_M].contact_lost and runs[DEEP_M].contact_lost


def test_fast_evaluator_uses_the_same_definition(runs):
    """Fast and full agree on where contact is lost: not at 0.22 m (unloading ~0.875, which
    the old fast-only rule 'unloading >= 0.8' flagged), yes at 0.25 m and 0.3 m."""
    fe = FastEvaluator()
    P0 = fe.model.static_wheel_load_N
    for A, r in runs.items():
        f = fast_indices(110, cosine_trough(10, A), "none")
        assert bool(f.contact_lost[0]) == r.contact_lost, A
        u = float(f.wheel_unloading[0])
        assert bool(f.contact_lost[0]) == (u > float(np.min(ix.contact_loss_unloading(P0)))), A
    assert 0.8 < float(fast_indices(110, cosine_trough(10, KEPT_M), "none").wheel_unloading[0]) < 0.95


def test_indices_are_possible_where_contact_is_lost(runs):
    for A in (LOST_M, DEEP_M):
        r = runs[A]
        for d in (r.indices, r.raw_indices):
            assert d["wheel_unloading"] == 1.0, A          # at most 1: the wheel carries nothing
            assert math.isnan(d["derailment_coefficient"]), A   # undefined, not |Q| / 1 kN
            assert d["wheel_load_min"] == 0.0, A
    kept = runs[KEPT_M]
    assert 0.8 < kept.indices["wheel_unloading"] < 0.95
    assert math.isfinite(kept.indices["derailment_coefficient"])


def test_very_deep_trough_has_no_impossible_index():
    """``--wavelength 20 --depth 5`` reported unloading 6.07 and Q/P 19.6."""
    r = simulate(110, cosine_trough(20, 5.0), "german-low", seed=0)
    assert r.contact_lost
    assert r.indices["wheel_unloading"] == 1.0 and math.isnan(r.indices["derailment_coefficient"])
    assert r.indices["wheel_load_min"] >= 0.0


def test_first_loss_time_and_place(runs):
    r = runs[DEEP_M]
    ev = r.first_contact_loss
    assert ev is not None
    P = _filtered_loads(r)
    i = int(np.argmax(ix.contact_lost(P).reshape(P.shape[0], -1).any(axis=1)))
    assert ev.time_s == r.time_s[i] and ev.front_position_m == r.position_m[i]
    assert ix.contact_lost(P[i, ev.wheelset, 0 if ev.side == "left" else 1])
    assert not ix.contact_lost(P[:i]).any()
    # the wheel's own place on the line: front-wheelset position + its offset
    assert ev.position_m == pytest.approx(r.position_m[i] + r.wheelset_x_m[ev.wheelset])
    assert -5.0 <= ev.position_m <= 5.0          # on the trough (centre 0, 10 m long)
    assert runs[KEPT_M].first_contact_loss is None


def test_summary_reports_loss_and_undefined_qp(runs):
    s = runs[DEEP_M].summary()
    assert s["contact_lost"] is True
    assert s["derailment_coefficient"] is None and s["raw"]["derailment_coefficient"] is None
    assert s["wheel_unloading"] == 1.0
    assert s["contact_lost_time_s"] == runs[DEEP_M].first_contact_loss.time_s
    assert s["contact_lost_position_m"] == runs[DEEP_M].first_contact_loss.position_m
    assert s["contact_lost_wheelset"] in (0, 1, 2, 3) and s["contact_lost_side"] in ("left", "right")
    json.dumps(s, allow_nan=False)
    k = runs[KEPT_M].summary()
    assert k["contact_lost"] is False and k["contact_lost_time_s"] is None
    assert k["contact_lost_position_m"] is None and isinstance(k["derailment_coefficient"], float)


ARGV = ["simulate", "--speed", "110", "--wavelength", "10", "--depth", "0.3",
        "--irregularity", "none"]


def test_cli_json_says_contact_lost(capsys):
    assert main(ARGV + ["--json"]) == 0
    out, err = capsys.readouterr()
    s = json.loads(out)
    assert s["contact_lost"] is True and s["derailment_coefficient"] is None
    assert s["wheel_unloading"] == 1.0
    assert isinstance(s["contact_lost_time_s"], float) and isinstance(s["contact_lost_position_m"], float)
    assert "contact" in err and "t = " in err


def test_cli_table_says_contact_lost(capsys):
    assert main(ARGV) == 0
    out, _ = capsys.readouterr()
    row = next(line for line in out.splitlines() if line.startswith("Derailment coefficient Q/P"))
    assert "undefined (contact lost)" in row and "EXCEEDED" in row
    unl = next(line for line in out.splitlines() if line.startswith("Wheel unloading rate"))
    assert unl.split()[4] == "1"
    assert "1.15" not in out and "-11.7" not in out
    lost = [line for line in out.splitlines() if "contact" in line.lower() and "t = " in line]
    assert lost and " s" in lost[0] and "x = " in lost[0] and " m" in lost[0]


def test_threshold_cells_count_contact_loss_as_safety_exceedance(runs):
    """A contact-lost depth is a safety exceedance, not a divergence; its undefined Q/P
    survives the threshold cache's JSON."""
    ev = DepthEvaluator(110, 10, "none")(DEEP_M)
    assert ev.contact_lost and not ev.diverged
    assert math.isnan(ev.indices["derailment_coefficient"])
    for lim in default_limits():
        if lim.group == "safety":
            assert exceedance(ev, lim) >= 0.0
    from solver.sweeps.result_cache import canonical_json
    back = Evaluation.from_dict(json.loads(canonical_json(ev.to_dict())))
    assert back.contact_lost and math.isnan(back.indices["derailment_coefficient"])
    fast = DepthEvaluator(110, 10, "none", mode="fast")(DEEP_M)
    assert fast.contact_lost and not fast.diverged


def test_env_counts_contact_loss_as_unsafe():
    from tunnelgym.env import _exceedances

    limits = np.array([1.3, 0.6, 0.8])
    unsafe = np.zeros(2, np.bool_)
    _exceedances(np.array([0.1, 0.1]), np.array([0.1, 0.1]), np.array([0.1, 0.1]),
                 np.array([True, False]), limits, unsafe)
    assert unsafe.tolist() == [True, False]
    # and a lost contact always exceeds the unloading limit by itself
    assert float(ix.contact_loss_unloading(75.71e3)) > ix.WHEEL_UNLOADING_LIMIT


def test_fast_result_indices_view_reports_defined_values():
    f = fast_indices(110, cosine_trough(10, DEEP_M), "none")
    assert f.contact_lost[0] and f.wheel_unloading[0] > 1.0   # the linear model's extrapolation
    d = f.indices
    assert d["wheel_unloading"][0] == 1.0 and math.isnan(d["derailment_coefficient"][0])
    one = f.section(0)
    assert one["contact_lost"] is True and one["wheel_unloading"] == 1.0
    assert math.isnan(one["derailment_coefficient"])
