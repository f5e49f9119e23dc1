"""Evaluation windows judged over a range of front-wheelset positions (the environments' input).

A window is a profile from a section's start minus a lead to its end plus a margin; the peaks
count only while the front wheelset is in [judge_from_m, judge_to_m] past the window's first
sample. The fast evaluator (FFT, output sample j at X_j = j dx n / n_out) and the full solver
on arrays (simulate_arrays, FullEvaluator) must judge the same range and agree within the
tolerance of tests/test_fast.py: 10 % or 0.05 m/s^2 (accelerations) / 0.02 (unloading, Q/P).
"""

from __future__ import annotations

import numpy as np
import pytest

from solver.excitation import chord_referenced
from solver.fast import FastEvaluator, FastResult
from solver.full_evaluator import FullEvaluator
from solver.indices import WHEEL_FORCE_FILTER_HZ, lowpass
from solver.irregularity import sample_german
from solver.params import ModelParams
from solver.simulate import simulate_arrays
from solver.sweeps.parallel import InProcessExecutor, make_executor


def profile_kw(dx_m, u):
    """Keyword arguments of ``evaluate`` for the profiles u = (vertical left, vertical right
    [, lateral left, lateral right]), each (n_sections, n_x)."""
    names = ("vertical_left_m", "vertical_right_m", "lateral_left_m", "lateral_right_m")
    return dict(dx_m=dx_m, **dict(zip(names, u)))

DX = 0.5
WINDOW_M = 145.0
JUDGE = (40.0, 140.0)
KEYS = ("car_body_acc_front", "car_body_acc_centre", "wheel_unloading", "derailment_coefficient")
FLOORS = {"car_body_acc_front": 0.05, "car_body_acc_centre": 0.05, "wheel_unloading": 0.02,
          "derailment_coefficient": 0.02}


def trough(x: np.ndarray, centre_m: float, wavelength_m: float, depth_m: float) -> np.ndarray:
    """Cosine trough z = A/2 (1 + cos(2 pi (x - c)/s)) for |x - c| < s/2 (m, downward)."""
    return np.where(np.abs(x - centre_m) < wavelength_m / 2,
                    0.5 * depth_m * (1 + np.cos(2 * np.pi * (x - centre_m) / wavelength_m)), 0.0)


def window(wavelength_m: float, depth_m: float, seed: int | None, centre_m: float = 90.0,
           dx_m: float = DX, length_m: float = WINDOW_M) -> np.ndarray:
    """(4, n_x) profiles: vertical L/R, lateral L/R; trough + German-low when ``seed``."""
    x = np.arange(0.0, length_m + 1e-9, dx_m)
    z = trough(x, centre_m, wavelength_m, depth_m)
    prof = np.stack([z, z, np.zeros_like(x), np.zeros_like(x)])
    if seed is not None:
        irr = sample_german(length_m, dx_m, "german-low", np.random.default_rng(seed))
        prof = prof + np.stack([irr.left_vertical_m, irr.right_vertical_m,
                                irr.left_lateral_m, irr.right_lateral_m])
    return prof


@pytest.fixture(scope="module")
def fe() -> FastEvaluator:
    return FastEvaluator()


def _assert_agree(fast: FastResult, full: FastResult, label: str) -> None:
    for key in KEYS:
        a, b = getattr(fast, key), getattr(full, key)
        for i in range(a.size):
            assert abs(a[i] - b[i]) <= max(0.1 * b[i], FLOORS[key]), (label, key, i, a[i], b[i])


# ------------------------------------------------------------------------- the mapping
@pytest.mark.parametrize("kmh", [45, 80])
def test_output_samples_map_to_front_wheelset_position(fe, kmh):
    """A 2 m / 2 mm dip at X = 50 m on a 0.05 m grid, where the output grid is 5-9 times
    coarser than the input grid (n / n_out): the fast front-wheel load history at
    X_j = j dx n / n_out follows the full solver's low-passed history at the same front-wheelset
    position (measured: within 9 % / 1.5 % of the peak), the dip's unloading at the same X;
    read at X = j dx (the input grid) every event would sit at 1/5-1/9 of its position."""
    dx, xb = 0.05, 50.0
    x = np.arange(0.0, 80.0 + 1e-9, dx)
    z = trough(x, xb, 2.0, 0.002)
    X, y = fe.histories(kmh, dx_m=dx, vertical_left_m=z[None], vertical_right_m=z[None])
    n = fe.n_fft(x.size, dx, kmh)
    assert X[1] == pytest.approx(dx * n / X.size)
    assert X[1] > 4 * dx  # the output grid is coarser: a wrong mapping cannot pass
    full = simulate_arrays(kmh, dx, z, z)
    P0 = full.static_wheel_load_N[0, 0]
    P_full = lowpass(full.wheel_load_N[:, 0, 0], full.sample_rate_hz, WHEEL_FORCE_FILTER_HZ) - P0
    sel = (X > 30.0) & (X < 75.0)
    ref = np.interp(X[sel], full.position_m, P_full)
    dP = y[0, 2, sel]  # wheel 0 = front wheelset, left
    assert np.max(np.abs(dP - ref)) < 0.15 * np.max(np.abs(ref))
    assert abs(X[sel][np.argmin(dP)] - X[sel][np.argmin(ref)]) <= X[1] + 1e-9
    assert abs(X[sel][np.argmin(dP)] - xb) < 1.5  # unloading where the front wheel meets it
    # judged ranges: before the dip nothing, around it the front wheel's peak
    before = fe.evaluate(kmh, **profile_kw(dx, [z[None], z[None]]), judge_from_m=0.0,
                         judge_to_m=xb - 3.0)
    at = fe.evaluate(kmh, **profile_kw(dx, [z[None], z[None]]), judge_from_m=xb - 3.0,
                     judge_to_m=xb + 1.5)
    assert before.wheel_unloading[0] < 0.05 * at.wheel_unloading[0]
    # the peak of the judged samples, refined by a parabola (the output grid is ~2 f_max)
    assert at.wheel_unloading[0] == pytest.approx(-dP.min() / P0, rel=0.1)


def test_judged_range_covering_everything_equals_unrestricted(fe):
    """Judging [0, L] (or from 0 with the end defaulted) gives the unrestricted peaks when
    they lie inside the profile (trough in the middle); the full solver's [0, L] equals its
    unrestricted run exactly."""
    prof = window(20.0, 0.015, seed=3, centre_m=70.0)
    L = (prof.shape[1] - 1) * DX
    whole = fe.evaluate(80, **profile_kw(DX, prof[:, None]))
    for kw in (dict(judge_from_m=0.0, judge_to_m=L), dict(judge_from_m=0.0), dict(judge_to_m=L)):
        part = fe.evaluate(80, **profile_kw(DX, prof[:, None]), **kw)
        for key in KEYS + ("contact_loss",):
            assert getattr(part, key)[0] == getattr(whole, key)[0], (kw, key)
    a = simulate_arrays(80, DX, *prof)
    b = simulate_arrays(80, DX, *prof, judge_from_m=0.0, judge_to_m=L)
    assert a.indices == b.indices and a.raw_indices == b.raw_indices
    assert b.judged_mask.all() and a.judged_mask.all()


@pytest.mark.parametrize("kmh", [45, 80])
def test_trough_outside_judged_range_does_not_count(fe, kmh):
    """The same 20 m / 15 mm trough centred at 12, 90 and 160 m of a 200 m window judged over
    [40, 140]. After the range (the front wheelset meets it at 150 m) it does not count,
    inside it does, in both evaluators; judged over the whole record it counts wherever it
    is. Before the range (the rear wheelset leaves it at ~37 m) only the motion it leaves in
    the car counts: a body acceleration below its own peak, the same in both evaluators
    (measured, fast / full: 0.057 / 0.055 m/s^2 at 45 km/h, 0.270 / 0.269 at 80 km/h, where
    the trough excites the ~1 Hz body bounce and the unloading it leaves, 0.031 / 0.031,
    is nearly that of the trough inside the range, 0.0325)."""
    rows = [window(20.0, 0.015, None, centre_m=c, length_m=200.0) for c in (12.0, 90.0, 160.0)]
    prof = np.stack(rows, axis=1)  # (4, 3, n_x)
    fast = fe.evaluate(kmh, **profile_kw(DX, prof), judge_from_m=JUDGE[0], judge_to_m=JUDGE[1])
    full = FullEvaluator().evaluate(kmh, **profile_kw(DX, prof), judge_from_m=JUDGE[0],
                                    judge_to_m=JUDGE[1])
    unjudged = fe.evaluate(kmh, **profile_kw(DX, prof))
    before, inside, after = 0, 1, 2
    for res in (fast, full):
        for key in ("car_body_acc_front", "car_body_acc_centre", "wheel_unloading"):
            v = getattr(res, key)
            assert v[after] < 0.05 * v[inside], key
        assert res.car_body_acc_front[before] < 0.6 * unjudged.car_body_acc_front[before]
    for key in ("car_body_acc_front", "wheel_unloading"):
        v = getattr(unjudged, key)
        assert v[after] > 0.7 * v[inside] and v[before] > 0.95 * v[inside], key
    _assert_agree(fast, full, f"{kmh} km/h before/inside/after")


# ------------------------------------------------------------------ fast against full
@pytest.mark.parametrize("kmh", [45, 80])
def test_fast_agrees_with_full_on_judged_windows(fe, kmh):
    """145 m windows judged over [40, 140]: cosine troughs 20 m / 15 mm and 40 m / 40 mm
    centred at 90 m, without and with German-low irregularity (seeded), all rows of one call.
    Measured: accelerations within 1.5 %, unloading and Q/P within 0.006 (up to 8 %, under
    the 0.02 floor; the largest with irregularity)."""
    rows = [window(20.0, 0.015, None), window(20.0, 0.015, 1),
            window(40.0, 0.04, None), window(40.0, 0.04, 2)]
    prof = np.stack(rows, axis=1)
    fast = fe.evaluate(kmh, **profile_kw(DX, prof), judge_from_m=JUDGE[0], judge_to_m=JUDGE[1])
    full = FullEvaluator().evaluate(kmh, **profile_kw(DX, prof), judge_from_m=JUDGE[0],
                                    judge_to_m=JUDGE[1])
    assert full.car_body_acc_front.shape == (len(rows),)
    assert not fast.contact_loss.any() and not full.contact_loss.any()
    _assert_agree(fast, full, f"{kmh} km/h")
    # the FullEvaluator row is simulate_arrays on that row
    one = simulate_arrays(kmh, DX, *prof[:, 1], judge_from_m=JUDGE[0], judge_to_m=JUDGE[1])
    assert one.indices["wheel_unloading"] == full.wheel_unloading[1]


def test_simulate_arrays_refers_to_the_chord_and_judges_positions():
    """A constant grade and offset excite nothing; the judged mask is the front-wheelset
    position range; contact_lost and peaks come from the judged samples."""
    x = np.arange(0.0, 60.0 + 1e-9, DX)
    ramp = 0.01 + 0.002 * x
    r = simulate_arrays(80, DX, ramp, ramp, judge_from_m=20.0, judge_to_m=50.0)
    flat = simulate_arrays(80, DX, 0 * x, 0 * x, judge_from_m=20.0, judge_to_m=50.0)
    np.testing.assert_allclose(r.excitation.vertical_left_m, 0.0, atol=1e-15)
    for key in KEYS:  # what is left is the ring's own ripple under a moving car (~1e-3 m/s^2)
        assert r.indices[key] == pytest.approx(flat.indices[key], abs=1e-9), key
    assert r.indices["car_body_acc_front"] < 5e-3 and r.indices["wheel_unloading"] < 1e-3
    pos = r.position_m[r.judged_mask]
    assert pos.min() >= 20.0 - 1e-9 and pos.max() <= 50.0 + 1e-9
    assert pos.min() < 20.0 + 0.05 and pos.max() > 50.0 - 0.05
    assert r.position_m[0] == 0.0 and r.position_m[-1] <= 60.0
    np.testing.assert_allclose(chord_referenced(np.array([1.0, 5.0, 3.0])), [0.0, 3.0, 0.0])


def test_full_evaluator_contact_loss_definition(monkeypatch):
    """contact_loss is the solver's own flag: the one definition of both evaluators
    (solver.indices.contact_lost); a high unloading alone is no contact loss (issue 8)."""
    import solver.full_evaluator as fmod

    rows = iter([(0.1, 0.1, 0.8, 0.1, False), (0.1, 0.1, 1.0, 0.1, True),
                 (0.1, 0.1, 0.3, 0.1, False)])
    monkeypatch.setattr(fmod, "evaluate_row", lambda task: next(rows))
    prof = np.zeros((3, 60))
    res = FullEvaluator().evaluate(80, **profile_kw(DX, [prof, prof]))
    assert res.contact_loss.tolist() == [False, True, False]


def test_full_evaluator_pool_equals_in_process():
    """An InProcessExecutor and a 2-process pool give identical results (one BLAS thread)."""
    prof = np.stack([window(20.0, 0.015, 5, length_m=80.0, centre_m=55.0),
                     window(40.0, 0.04, 6, length_m=80.0, centre_m=55.0)], axis=1)
    kw = dict(judge_from_m=30.0, judge_to_m=75.0)
    a = FullEvaluator(executor=InProcessExecutor()).evaluate(80, **profile_kw(DX, prof), **kw)
    with make_executor(2, mp_context="auto") as ex:
        b = FullEvaluator(executor=ex).evaluate(80, **profile_kw(DX, prof), **kw)
    c = FullEvaluator().evaluate(80, **profile_kw(DX, prof), **kw)
    for key in KEYS + ("contact_loss",):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
        np.testing.assert_array_equal(getattr(a, key), getattr(c, key), err_msg=key)


# ----------------------------------------------------------------------- bad input
@pytest.mark.parametrize("kw,match", [
    (dict(judge_from_m=-1.0), r"judge_from_m=-1.0 is out of range: must be >= 0 and < 59.5"),
    (dict(judge_from_m=59.5), r"judge_from_m=59.5 is out of range"),
    (dict(judge_to_m=60.0), r"judge_to_m=60.0 is out of range: must be > 0 and <= 59.5"),
    (dict(judge_from_m=30.0, judge_to_m=30.0), r"judge_to_m=30.0 is out of range: must be > 30"),
    (dict(judge_from_m=40.0, judge_to_m=20.0), r"judge_to_m=20.0 is out of range"),
    (dict(judge_from_m=float("nan")), r"judge_from_m=nan is out of range: must be finite"),
    (dict(judge_to_m="far"), r"judge_to_m='far' is out of range"),
])
def test_bad_judged_ranges_raise(fe, kw, match):
    prof = np.zeros((2, 120))  # L = 119 * 0.5 = 59.5 m
    with pytest.raises(ValueError, match=match):
        fe.evaluate(80, **profile_kw(DX, [prof, prof]), **kw)
    with pytest.raises(ValueError, match=match):
        simulate_arrays(80, DX, prof[0], prof[0], **kw)
    with pytest.raises(ValueError, match=match):
        FullEvaluator().evaluate(80, **profile_kw(DX, [prof, prof]), **kw)


def test_simulate_arrays_bad_input():
    z = np.zeros(120)
    with pytest.raises(ValueError, match="speed_kmh=1000"):
        simulate_arrays(1000, DX, z, z)
    with pytest.raises(ValueError, match="dx_m"):
        simulate_arrays(80, -0.5, z, z)
    with pytest.raises(ValueError, match="shapes differ"):
        simulate_arrays(80, DX, z, np.zeros(121))
    with pytest.raises(ValueError, match="1-D"):
        simulate_arrays(80, DX, np.zeros((2, 120)), np.zeros((2, 120)))
    with pytest.raises(ValueError, match="non-finite"):
        simulate_arrays(80, DX, z, np.full(120, np.nan))
    with pytest.raises(ValueError, match="lateral_right_m.*non-finite"):
        simulate_arrays(80, DX, z, z, z, np.full(120, np.inf))
    with pytest.raises(ValueError, match="wheel span"):
        simulate_arrays(80, DX, np.zeros(20), np.zeros(20))
    with pytest.raises(ValueError, match="mode="):
        simulate_arrays(80, DX, z, z, mode="bogus")
    with pytest.raises(ValueError, match="shapes differ"):
        FullEvaluator().evaluate(80, **profile_kw(DX, [np.zeros((2, 120)), np.zeros((3, 120))]))
    with pytest.raises(ValueError, match="wheel span"):
        FullEvaluator().evaluate(80, **profile_kw(DX, [np.zeros((2, 20)), np.zeros((2, 20))]))
    with pytest.raises(ValueError, match="executor="):
        FullEvaluator(executor="pool")
    with pytest.raises(ValueError, match="mode="):
        FullEvaluator(ModelParams(), mode="bogus")
