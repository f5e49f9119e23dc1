"""FastEvaluator.evaluate_rows (each row at its own speed, one forward FFT) against evaluate."""

from __future__ import annotations

import numpy as np
import pytest

from solver.fast import FastEvaluator
from solver.full_evaluator import FullEvaluator
from solver.irregularity import sample_german


def _rows(n_rows=4, n_x=291, seed=0):
    rng = np.random.default_rng(seed)
    x = 0.5 * np.arange(n_x)
    out = np.zeros((n_rows, 4, n_x))
    for r in range(n_rows):
        irr = sample_german(x[-1], 0.5, "low", rng)
        c, s, d = 60 + 10 * r, 20 + 10 * r, 0.01 + 0.01 * r
        trough = np.where(abs(x - c) < s / 2, d / 2 * (1 + np.cos(2 * np.pi * (x - c) / s)), 0.0)
        out[r] = [trough + irr.left_vertical_m, trough + irr.right_vertical_m,
                  irr.left_lateral_m, irr.right_lateral_m]
    return out


@pytest.fixture(scope="module")
def fe():
    return FastEvaluator()


def test_one_speed_equals_evaluate(fe):
    u = _rows()
    a = fe.evaluate(80.0, dx_m=0.5, vertical_left_m=u[:, 0], vertical_right_m=u[:, 1],
                    lateral_left_m=u[:, 2], lateral_right_m=u[:, 3], judge_from_m=40, judge_to_m=140)
    b = fe.evaluate_rows(np.full(4, 80.0), 0.5, u, judge_from_m=40, judge_to_m=140)
    for k in ("car_body_acc_front", "wheel_unloading", "derailment_coefficient", "contact_loss"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))


def test_mixed_speeds_agree_with_one_call_per_speed(fe):
    u = _rows()
    speeds = np.array([80.0, 25.0, 45.0, 80.0])
    b = fe.evaluate_rows(speeds, 0.5, u, judge_from_m=40, judge_to_m=140)
    for i, v in enumerate(speeds):
        a = fe.evaluate(v, dx_m=0.5, vertical_left_m=u[i:i + 1, 0], vertical_right_m=u[i:i + 1, 1],
                        lateral_left_m=u[i:i + 1, 2], lateral_right_m=u[i:i + 1, 3], judge_from_m=40,
                        judge_to_m=140)
        # the slower rows get more settle padding (a finer bin spacing), nothing else:
        # equal where the FFT length is the same, within 3 % elsewhere (measured: <= 1.6 %,
        # Q/P at 25 km/h)
        same = v == speeds.max()
        for key in ("car_body_acc_front", "wheel_unloading", "derailment_coefficient"):
            got, ref = getattr(b, key)[i], getattr(a, key)[0]
            if same:
                assert got == ref
            else:
                assert got == pytest.approx(ref, rel=0.03, abs=1e-3)


def test_full_evaluate_rows_runs_each_row_at_its_speed():
    u = _rows(n_rows=2, seed=3)
    full = FullEvaluator()
    b = full.evaluate_rows([45.0, 80.0], 0.5, u, judge_from_m=40, judge_to_m=140)
    a = full.evaluate(45.0, dx_m=0.5, vertical_left_m=u[:1, 0], vertical_right_m=u[:1, 1],
                      lateral_left_m=u[:1, 2], lateral_right_m=u[:1, 3], judge_from_m=40, judge_to_m=140)
    assert b.car_body_acc_front[0] == a.car_body_acc_front[0]


@pytest.mark.parametrize("args,match", [
    (([80.0] * 3, 0.5, np.zeros((4, 4, 291))), "speeds_kmh has 3 entries"),
    (([80.0] * 4, 0.5, np.zeros((4, 291))), r"profiles_m has shape \(4, 291\)"),
    (([80.0, 2.0, 80.0, 80.0], 0.5, np.zeros((4, 4, 291))), "speed_kmh=2.0 is out of range"),
])
def test_bad_rows_raise(fe, args, match):
    with pytest.raises(ValueError, match=match):
        fe.evaluate_rows(*args)
    with pytest.raises(ValueError, match=match):
        FullEvaluator().evaluate_rows(*args)
