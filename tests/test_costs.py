"""Delay, comfort and works costs against the spec's formulas and figures."""

from __future__ import annotations

import numpy as np
import pytest

from tunnelgym.costs import cells_touched, comfort_cost_cny, delay_cost_cny, restriction_delay_s, restriction_zones
from tunnelgym.scenario import load_scenario


@pytest.mark.parametrize("v,expected", [(60, 5.3), (45, 14.0), (25, 37.0)])
def test_spec_delays(v, expected):
    """Spec section 5: from 80 km/h over 100 m, 5.3 s at 60, 14 s at 45, 37 s at 25 km/h."""
    dt = restriction_delay_s(100.0, v, 80.0, 140.0, 0.8, 0.8)
    assert dt == pytest.approx(expected, rel=0.03)


def test_delay_formula_by_hand():
    v0, vr = 80 / 3.6, 60 / 3.6
    by_hand = 240.0 * (1 / vr - 1 / v0) + (v0 - vr) ** 2 / (2 * v0) * 2.5
    assert restriction_delay_s(100.0, 60, 80, 140, 0.8, 0.8) == pytest.approx(by_hand, rel=1e-12)
    assert restriction_delay_s(100.0, 80, 80, 140, 0.8, 0.8) == 0.0


def test_zones_merge_adjacent_equal_speeds():
    s = np.array([80, 60, 60, 45, 80, 60])
    assert restriction_zones(s, 80) == [(1, 3, 60.0), (3, 4, 45.0), (5, 6, 60.0)]
    c = load_scenario().costs
    dt, _ = delay_cost_cny(np.array([60, 60, 80]), 80.0, 100.0, c)
    assert dt == pytest.approx(restriction_delay_s(200.0, 60, 80, 140, 0.8, 0.8))


def test_delay_cost_in_money():
    c = load_scenario().costs
    dt, cost = delay_cost_cny(np.array([60.0, 80.0]), 80.0, 100.0, c)
    per_s = 300 * 30.4375 * (600 * 30 + 2000) / 3600
    assert cost == pytest.approx(dt * per_s, rel=1e-12)


def test_comfort_cost_counts_passages():
    c = load_scenario().costs
    assert comfort_cost_cny(np.array([True, False, True]), c) == pytest.approx(2 * 300 * 30.4375 * 600 * 0.5)


def test_cells_touched():
    ch = np.zeros(200)
    ch[5] = 0.001
    ch[45:65] = 0.002
    assert cells_touched(ch, 20, 0.0005) == 3
    assert cells_touched(np.zeros(200), 20, 0.0005) == 0
