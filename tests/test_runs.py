"""Runs of sections: adjacent sections at one speed judged in ONE window, one range each.

``evaluate_runs(speeds_kmh, dx_m, profiles_m, judge_ranges_m)`` of both evaluators: run r is a
profile (4, n_x_r) crossed in one pass at speeds_kmh[r], judged over the rows [from, to] of
judge_ranges_m[r] (front-wheelset distance past the run's first sample). A run with one range
is exactly a row of ``evaluate_rows`` / ``evaluate``; a run of several sections against the
separate 145 m windows (40 m lead + 100 m + 5 m) is the physical check of the 40 m lead.
"""

from __future__ import annotations

import numpy as np
import pytest

from solver.fast import FastEvaluator, FastResult
from solver.full_evaluator import FullEvaluator
from solver.irregularity import sample_german
from solver.simulate import simulate_arrays, simulate_arrays_ranges
from solver.sweeps.parallel import make_executor


def profile_kw(dx_m, u):
    """Keyword arguments of ``evaluate`` for the profiles u = (vertical left, vertical right
    [, lateral left, lateral right]), each (n_sections, n_x)."""
    names = ("vertical_left_m", "vertical_right_m", "lateral_left_m", "lateral_right_m")
    return dict(dx_m=dx_m, **dict(zip(names, u)))

DX = 0.5
LEAD, SECTION, TRAIL = 40.0, 100.0, 5.0
KEYS = ("car_body_acc_front", "car_body_acc_centre", "wheel_unloading", "derailment_coefficient")
ALL = KEYS + ("contact_loss",)
ACC = ("car_body_acc_front", "car_body_acc_centre")
#: fast vs full (tests/test_fast.py): 10 % or 0.05 m/s^2 / 0.02
FULL_FLOORS = {"car_body_acc_front": 0.05, "car_body_acc_centre": 0.05, "wheel_unloading": 0.02,
               "derailment_coefficient": 0.02}
#: one run vs separate windows: 2 % or 0.01 m/s^2 / 0.005
RUN_FLOORS = {"car_body_acc_front": 0.01, "car_body_acc_centre": 0.01, "wheel_unloading": 0.005,
              "derailment_coefficient": 0.005}


def trough(x: np.ndarray, centre_m: float, wavelength_m: float, depth_m: float) -> np.ndarray:
    """Cosine trough z = A/2 (1 + cos(2 pi (x - c)/s)) for |x - c| < s/2 (m, downward)."""
    return np.where(np.abs(x - centre_m) < wavelength_m / 2,
                    0.5 * depth_m * (1 + np.cos(2 * np.pi * (x - centre_m) / wavelength_m)), 0.0)


def run_profile(n_sections: int, seed: int | None, troughs=()) -> np.ndarray:
    """(4, n_x) profile of a run of ``n_sections`` (LEAD + n 100 m + TRAIL): troughs
    (centre, wavelength, depth) on both rails + German-low irregularity when ``seed``."""
    length = LEAD + SECTION * n_sections + TRAIL
    x = np.arange(0.0, length + 1e-9, DX)
    z = np.zeros_like(x)
    for c, s, a in troughs:
        z = z + trough(x, c, s, a)
    prof = np.stack([z, z, np.zeros_like(x), np.zeros_like(x)])
    if seed is not None:
        irr = sample_german(length, DX, "german-low", np.random.default_rng(seed))
        prof = prof + np.stack([irr.left_vertical_m, irr.right_vertical_m,
                                irr.left_lateral_m, irr.right_lateral_m])
    return prof


def section_ranges(n_sections: int) -> np.ndarray:
    return np.array([[LEAD + SECTION * i, LEAD + SECTION * (i + 1)] for i in range(n_sections)])


def windows(prof: np.ndarray, n_sections: int) -> np.ndarray:
    """(n, 4, 291): section i's own 145 m window [start - LEAD, end + TRAIL] cut from a run."""
    step, n_win = int(SECTION / DX), int((LEAD + SECTION + TRAIL) / DX) + 1
    return np.stack([prof[:, i * step: i * step + n_win] for i in range(n_sections)])


@pytest.fixture(scope="module")
def fe() -> FastEvaluator:
    return FastEvaluator()


def _assert_equal(a: FastResult, b: FastResult, label) -> None:
    for key in ALL:
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=f"{label} {key}")


def _concat(results: list[FastResult]) -> FastResult:
    return FastResult(*(np.concatenate([getattr(r, k) for r in results]) for k in ALL))


# ------------------------------------------------------- one range = one row, bit for bit
def test_single_range_runs_equal_evaluate_rows(fe):
    """Twelve 145 m windows of a line (troughs + German-low), each a run with the window's
    judged range [40, 140]: at one speed exactly evaluate_rows (same FFT length); at mixed
    speeds exactly evaluate() row by row (each run has evaluate's FFT length) and so exactly
    evaluate_rows for the rows at the call's highest speed; the slower rows differ from
    evaluate_rows only by its longer settle padding."""
    line = run_profile(12, 11, [(90, 20, 0.015), (390, 40, 0.04), (720, 10, 0.01)])
    wins = windows(line, 12)
    rng = [np.array([[LEAD, LEAD + SECTION]])] * 12
    for kmh in (25, 80):
        rows = fe.evaluate_rows([kmh] * 12, DX, wins, judge_from_m=LEAD, judge_to_m=LEAD + SECTION)
        runs = fe.evaluate_runs([kmh] * 12, DX, list(wins), rng)
        assert len(runs) == 12 and all(r.car_body_acc_front.shape == (1,) for r in runs)
        _assert_equal(_concat(runs), rows, f"{kmh} km/h")
        assert rows.wheel_unloading.max() > 0.05  # the troughs are judged, not just noise
    speeds = np.array([80, 45, 80, 25, 60, 80, 45, 45, 25, 80, 60, 80], float)
    runs = _concat(fe.evaluate_runs(speeds, DX, wins, rng))
    rows = fe.evaluate_rows(speeds, DX, wins, judge_from_m=LEAD, judge_to_m=LEAD + SECTION)
    for i in range(12):
        one = fe.evaluate(speeds[i], **profile_kw(DX, wins[i][:, None]), judge_from_m=LEAD,
                          judge_to_m=LEAD + SECTION)
        for key in ALL:
            assert getattr(runs, key)[i] == getattr(one, key)[0], (i, key)
    top = speeds == speeds.max()
    for key in KEYS:
        a, b = getattr(runs, key), getattr(rows, key)
        np.testing.assert_array_equal(a[top], b[top], err_msg=key)
        np.testing.assert_allclose(a, b, rtol=0.02, atol=2e-3, err_msg=key)


def test_each_range_of_a_run_equals_that_range_alone(fe):
    """Several runs per (speed, n_x) batch and several ranges per run, overlapping and in any
    order: entry i of run r is exactly evaluate() of run r's profile over range i."""
    profs = [run_profile(2, 3, [(100, 20, 0.02)]), run_profile(3, 4, [(200, 40, 0.04)]),
             run_profile(2, 5, [(150, 30, 0.03)]), run_profile(2, 6)]
    speeds = [80, 80, 80, 45]
    ranges = [np.array([[40, 140], [140, 240], [0, 245]]), section_ranges(3),
              np.array([[140, 240], [40, 140]]), np.array([[10.25, 10.75], [40, 240]])]
    res = fe.evaluate_runs(speeds, DX, profs, ranges)
    for r, (kmh, prof, jr) in enumerate(zip(speeds, profs, ranges)):
        assert res[r].wheel_unloading.shape == (len(jr),)
        for i, (lo, hi) in enumerate(jr):
            one = fe.evaluate(kmh, **profile_kw(DX, prof[:, None]), judge_from_m=lo, judge_to_m=hi)
            for key in ALL:
                assert getattr(res[r], key)[i] == getattr(one, key)[0], (r, i, key)
    assert res[0].wheel_unloading[2] == res[0].wheel_unloading[:2].max()
    assert fe.evaluate_runs([], DX, [], []) == []


# --------------------------------------------- a run of sections against separate windows
def _run_vs_windows(ev, kmh: float):
    """(run, windows, profile): the 3-section run judged per section, its three 145 m
    windows."""
    prof = run_profile(3, 7, [(90, 20, 0.015), (190, 40, 0.04)])
    run = ev.evaluate_runs([kmh], DX, [prof], [section_ranges(3)])[0]
    win = ev.evaluate_rows([kmh] * 3, DX, windows(prof, 3), judge_from_m=LEAD,
                           judge_to_m=LEAD + SECTION)
    return run, win, prof


def _within(a: float, b: float, key: str) -> bool:
    return abs(a - b) <= max(0.02 * abs(b), RUN_FLOORS[key])


@pytest.mark.parametrize("kmh", [25, 45, 80])
def test_three_section_run_matches_separate_windows_fast(fe, kmh):
    """A run of 40 + 300 + 5 m, a 20 m / 15 mm trough in section 0 and a 40 m / 40 mm trough
    in section 1 (centres 90 and 190 m), German-low everywhere, judged per section, against
    the three 145 m windows: within 2 % or 0.01 m/s^2 / 0.005 except the car body behind the
    deep trough at 80 km/h. Measured, |run - windows| over the sections: 25 km/h: acc <= 3e-4,
    unloading <= 6e-4 (1.0 %), Q/P <= 4e-4; 45 km/h: acc <= 2e-3 (1.8 %), unloading <= 1.1e-3
    (1.6 %); 80 km/h, sections 0-1: acc <= 3.9e-3 (0.7 %), unloading <= 2.2e-3 (2.5 %), Q/P
    <= 3e-4.

    At 80 km/h the body bounce the 40 m trough excites (it ends 30 m before section 2)
    outlasts a 40 m lead: section 2's own window starts the car at rest on the trough's tail
    and misses it (centre acceleration 0.077 against the run's 0.101 m/s^2, front 0.198 /
    0.188); with an 80 m lead the window agrees with the run (0.1007 / 0.188): the run, where
    the car arrives with the motion it carries, is the faithful one."""
    run, win, prof = _run_vs_windows(fe, kmh)
    carried = kmh == 80
    for key in KEYS:
        for i in range(3):
            if carried and i == 2 and key in ACC:
                continue
            assert _within(getattr(run, key)[i], getattr(win, key)[i], key), (key, i)
    if carried:
        assert run.car_body_acc_centre[2] - win.car_body_acc_centre[2] > 0.015
        # section 2 in a window with an 80 m lead: X in [160, 345] of the run
        longer = fe.evaluate(kmh, **profile_kw(DX, prof[:, int(160 / DX):, None].transpose(0, 2, 1)),
                             judge_from_m=80.0, judge_to_m=180.0)
        for key in KEYS:
            assert _within(getattr(run, key)[2], getattr(longer, key)[0], key), key


def test_three_section_run_matches_separate_windows_full():
    """The same at 80 km/h on the full solver (one integration over the 345 m run against
    three over 145 m windows). Measured: sections 0-1 acc <= 4.6e-3 (0.9 %), unloading
    <= 2.6e-3 (3.2 %, under the 0.005 floor), Q/P <= 2.2e-4; section 2 centre acceleration
    0.075 (40 m lead) against the run's 0.100 m/s^2."""
    run, win, _ = _run_vs_windows(FullEvaluator(), 80)
    for key in KEYS:
        for i in range(3):
            if i == 2 and key in ACC:
                continue
            assert _within(getattr(run, key)[i], getattr(win, key)[i], key), (key, i)
    assert run.car_body_acc_centre[2] - win.car_body_acc_centre[2] > 0.015


# ------------------------------------------------------------------ fast against full
@pytest.mark.parametrize("kmh", [45, 80])
def test_fast_agrees_with_full_on_a_two_section_run(fe, kmh):
    """A 40 + 200 + 5 m run (20 m / 15 mm trough in section 0, 40 m / 40 mm in section 1,
    German-low), judged [40, 140] and [140, 240]: fast and full within the tolerance of
    tests/test_fast.py (10 % or 0.05 m/s^2 / 0.02). The full run's range 0 is exactly the
    FullEvaluator row judged over [40, 140] (the same integration)."""
    prof = run_profile(2, 8, [(90, 20, 0.015), (190, 40, 0.04)])
    jr = section_ranges(2)
    fast = fe.evaluate_runs([kmh], DX, [prof], [jr])[0]
    full = FullEvaluator().evaluate_runs([kmh], DX, [prof], [jr])[0]
    assert full.wheel_unloading.shape == (2,)
    assert not fast.contact_loss.any() and not full.contact_loss.any()
    for key in KEYS:
        a, b = getattr(fast, key), getattr(full, key)
        for i in range(2):
            assert abs(a[i] - b[i]) <= max(0.1 * b[i], FULL_FLOORS[key]), (key, i, a[i], b[i])
    assert full.car_body_acc_front.min() > 0.1 and full.wheel_unloading.min() > 0.05
    row = FullEvaluator().evaluate_rows([kmh], DX, prof[None], judge_from_m=40.0, judge_to_m=140.0)
    for key in ALL:
        assert getattr(full, key)[0] == getattr(row, key)[0], key


def test_simulate_arrays_ranges_equals_simulate_arrays_per_range():
    """One integration judged over several ranges = simulate_arrays judged over each (indices,
    raw indices, contact_lost, mask); the result's own indices are the whole run's."""
    prof = run_profile(1, 9, [(25, 10, 0.01)])[:, :121]  # 60 m
    ranges = [[0.0, 20.0], [15.0, 45.0], [30.25, 30.3], [0.0, 60.0]]
    res, judged = simulate_arrays_ranges(80, DX, *prof, judge_ranges_m=ranges)
    assert len(judged) == len(ranges)
    for (lo, hi), j in zip(ranges, judged):
        one = simulate_arrays(80, DX, *prof, judge_from_m=lo, judge_to_m=hi)
        assert (j.x_from_m, j.x_to_m) == (lo, hi)
        np.testing.assert_array_equal(j.mask, one.judged_mask)
        assert j.raw_indices == one.raw_indices and j.contact_lost == one.contact_lost
        for key, v in one.indices.items():
            assert j.indices[key] == v or (np.isnan(v) and np.isnan(j.indices[key])), (lo, key)
    whole = simulate_arrays(80, DX, *prof)
    assert res.indices == whole.indices and res.raw_indices == whole.raw_indices
    assert judged[0].indices["wheel_unloading"] < judged[1].indices["wheel_unloading"]


def test_full_runs_on_a_pool_equal_in_process():
    """Tasks on a 2-process pool (picklable RunTask, module-level evaluate_run) give what the
    in-process loop gives."""
    profs = [run_profile(1, 1, [(40, 20, 0.02)])[:, :161], run_profile(1, 2)[:, :141]]
    jr = [np.array([[20.0, 50.0], [50.0, 80.0]]), np.array([[30.0, 70.0]])]
    a = FullEvaluator().evaluate_runs([80, 60], DX, profs, jr)
    with make_executor(2, mp_context="auto") as ex:
        b = FullEvaluator(executor=ex).evaluate_runs([80, 60], DX, profs, jr)
    for r in range(2):
        _assert_equal(a[r], b[r], r)
    assert a[0].wheel_unloading.shape == (2,) and a[1].wheel_unloading.shape == (1,)


# ----------------------------------------------------------------------- bad input
Z = np.zeros((4, 121))  # L = 60 m


R = [[0, 10]]  # one range


@pytest.mark.parametrize("args,match", [
    (([80, 60], DX, [Z], [R]),
     r"speeds_kmh has 2 entries: must have one per run of profiles_m \(1\)"),
    (([80], DX, [Z], [R, R]), r"judge_ranges_m has 2 entries: must have one per run"),
    (([80, 1000], DX, [Z, Z], [R, R]),
     r"speeds_kmh\[1\]=1000.0 is out of range: must be >= 5 and <= 400"),
    (([float("nan")], DX, [Z], [R]), r"speeds_kmh\[0\]=nan is out of range: must be finite"),
    ((["fast"], DX, [Z], [R]), r"speeds_kmh=\['fast'\] is out of range"),
    (([80], -0.5, [Z], [R]), r"dx_m=-0.5 is out of range"),
    (([80], DX, [np.zeros((2, 121))], [R]),
     r"profiles_m\[0\] has shape \(2, 121\): must be \(4, n_x\)"),
    (([80], DX, np.zeros((4, 121)), [R]), r"profiles_m has shape \(4, 121\): must be a sequence"),
    (([80, 80], DX, [Z, Z + np.nan], [R, R]), r"profiles_m\[1\] contains non-finite values"),
    (([80], DX, [Z], [[0, 10]]), r"judge_ranges_m\[0\] has shape \(2,\): must be \(k, 2\)"),
    (([80], DX, [Z], [np.zeros((0, 2))]), r"judge_ranges_m\[0\] has shape \(0, 2\)"),
    (([80], DX, [Z], [[["a", "b"]]]), r"judge_ranges_m\[0\]=.* could not be converted"),
    (([80, 80], DX, [Z, Z], [R, [[0, 10], [20, 61]]]),
     r"judge_ranges_m\[1\]\[1\] = \[20.0, 61.0\] \(profile length 60 m\): "
     r"judge_to_m=61.0 is out of range: must be > 20 and <= 60"),
    (([80], DX, [Z], [[[30, 30]]]),
     r"judge_ranges_m\[0\]\[0\] .*judge_to_m=30.0 is out of range: must be > 30"),
    (([80], DX, [Z], [[[-1, 10]]]),
     r"judge_ranges_m\[0\]\[0\] .*judge_from_m=-1.0 is out of range: must be >= 0 and < 60"),
    (([80], DX, [Z], [[[np.nan, 10]]]), r"judge_from_m=nan is out of range: must be finite"),
])
def test_bad_input_raises(fe, monkeypatch, args, match):
    """Both evaluators check every input before any work (the full evaluator submits no
    task: here a task would fail the test)."""
    import solver.full_evaluator as fmod

    def no_task(task):
        raise AssertionError("a task ran before the input was checked")

    monkeypatch.setattr(fmod, "evaluate_run", no_task)
    with pytest.raises(ValueError, match=match):
        fe.evaluate_runs(*args)
    with pytest.raises(ValueError, match=match):
        FullEvaluator().evaluate_runs(*args)


def test_bad_input_raises_full_only(monkeypatch):
    """Each run must be at least the wheel span long (the full solver and, since issue 8, the
    fast evaluator too); simulate_arrays_ranges names its ranges."""
    import solver.full_evaluator as fmod

    monkeypatch.setattr(fmod, "evaluate_run", lambda task: (_ for _ in ()).throw(AssertionError))
    short = np.zeros((4, 20))  # 9.5 m
    with pytest.raises(ValueError, match=r"profiles_m\[1\] has profile length .* 9.5 m .*span"):
        FullEvaluator().evaluate_runs([80, 80], DX, [Z, short], [[[0, 10]], [[0, 5]]])
    with pytest.raises(ValueError, match=r"profiles_m\[0\] has profile length .* 9.5 m .*span"):
        FastEvaluator().evaluate_runs([80], DX, [short], [[[0, 5]]])
    with pytest.raises(ValueError, match=r"judge_ranges_m\[1\] = \[50.0, 70.0\] .*judge_to_m=70.0"):
        simulate_arrays_ranges(80, DX, *Z, judge_ranges_m=[[0, 10], [50, 70]])
    with pytest.raises(ValueError, match=r"judge_ranges_m has shape \(3,\)"):
        simulate_arrays_ranges(80, DX, *Z, judge_ranges_m=[0, 10, 20])
