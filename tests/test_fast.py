"""Fast evaluator against the full solver on the validation grid of the issue.

Cosine troughs 10–80 m, depths up to the safety thresholds, speeds 25–110 km/h, with
irregularity: peaks of car-body acceleration within 2 %, unloading within 4 %, Q/P within 8 %
(:data:`REL_TOL`, just above the worst errors measured). Contact loss is flagged, not guessed.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import resample_poly

from solver.excitation import build_excitation, run_geometry
from solver.fast import FastEvaluator, frequency_response
from solver.model import build_model
from solver.params import ModelParams
from solver.simulate import cosine_trough, run


def profile_kw(dx_m, u):
    """Keyword arguments of ``evaluate`` for the profiles u = (vertical left, vertical right
    [, lateral left, lateral right]), each (n_sections, n_x)."""
    names = ("vertical_left_m", "vertical_right_m", "lateral_left_m", "lateral_right_m")
    return dict(dx_m=dx_m, **dict(zip(names, u)))

GRID = [
    # (km/h, wavelength m, depth m, irregularity)
    (25, 10, 0.08, "german-low"),
    (25, 40, 0.3, "german-high"),
    (60, 10, 0.05, "german-high"),
    (60, 20, 0.1, "german-low"),
    (60, 80, 0.6, "german-low"),
    (110, 10, 0.03, "german-low"),
    (110, 20, 0.06, "german-high"),
    (110, 40, 0.15, "german-low"),
    (110, 80, 0.3, "german-high"),
    (80, 10, 0.06, "none"),
    (90, 30, 0.12, "german-low"),
]


# Relative tolerances of the fast evaluator against the full solver, set just above the worst
# errors measured over the cases of each test (no absolute floor: every reference peak of the
# grids is >= 0.05 in its unit, the smallest acceleration 0.09 m/s^2).
# GRID (both grid steps) and test_grid_reaches_the_safety_range, measured: acceleration above
# the front bogie 0.93 %, at the centre 1.43 % (25 km/h, 40 m, 0.5 m grid), unloading 3.54 %
# (60 km/h, 80 m, on the 0.5 m grid, which resolves only v / (2 dx) = 17 Hz of the kept 25 Hz;
# 2.6 % where the grid resolves the band), Q/P 6.9 % (60 km/h, 10 m, 0.05 m grid).
REL_TOL = {"car_body_acc_front": 0.02, "car_body_acc_centre": 0.02, "wheel_unloading": 0.04,
           "derailment_coefficient": 0.08}
# DENSE (seed 11, ``make test-slow``), measured: acceleration 0.69 % (front) and 0.96 %
# (centre), unloading 3.73 % (110 km/h, 80 m, 0.5 m), Q/P 13.4 % (110 km/h, 40 m, 0.2 m).
REL_TOL_DENSE = dict(REL_TOL, derailment_coefficient=0.15)


@pytest.fixture(scope="module")
def model():
    return build_model(ModelParams())


def _full_and_profile(model, kmh, s, A, irr, seed=4):
    st = cosine_trough(s, A)
    x0, dist = run_geometry(model, st, None, None, None)
    exc = build_excitation(model, st, irr, seed, x0, dist)
    full = run(model, exc, kmh / 3.6, x0, dist, "full")
    prof = np.stack([exc.vertical_left_m, exc.vertical_right_m, exc.lateral_left_m,
                     exc.lateral_right_m])
    return full, exc, prof


@pytest.mark.parametrize("kmh,s,A,irr", GRID)
@pytest.mark.parametrize("grid_dx", [0.05, 0.5])
def test_agrees_with_full_solver(model, kmh, s, A, irr, grid_dx):
    full, exc, prof = _full_and_profile(model, kmh, s, A, irr)
    if grid_dx != exc.dx_m:
        factor = int(round(grid_dx / exc.dx_m))
        prof = resample_poly(prof, 1, factor, axis=1)  # anti-aliased decimation
    fe = FastEvaluator(model.params)
    fast = fe.evaluate(kmh, **profile_kw(grid_dx, prof[:, None, :]))
    assert not fast.contact_loss[0]
    for key, tol in REL_TOL.items():
        ref = full.indices[key]
        assert abs(getattr(fast, key)[0] - ref) <= tol * ref, (key, getattr(fast, key)[0], ref)


def test_grid_reaches_the_safety_range(model):
    """The validation grid must include unloading near the 0.6 limit, not only small ones."""
    full, exc, prof = _full_and_profile(model, 110, 10, 0.13, "german-low")
    fast = FastEvaluator(model.params).evaluate(110, **profile_kw(exc.dx_m, prof[:, None, :]))
    u = full.indices["wheel_unloading"]
    assert 0.45 < u < 0.75
    assert abs(fast.wheel_unloading[0] - u) <= REL_TOL["wheel_unloading"] * u  # measured 0.87 %


def test_contact_loss_is_flagged(model):
    _, exc, prof = _full_and_profile(model, 110, 10, 0.3, "none")
    fast = FastEvaluator(model.params).evaluate(110, **profile_kw(exc.dx_m, prof[:, None, :]))
    assert fast.contact_loss[0]
    assert fast.wheel_unloading[0] >= 0.8


def test_batch_equals_single_and_shift_invariance(model):
    fe = FastEvaluator(model.params)
    rng = np.random.default_rng(0)
    prof = rng.normal(scale=1e-3, size=(4, 3, 400))
    batch = fe.evaluate(80, **profile_kw(0.25, prof))
    for i in range(3):
        one = fe.evaluate(80, **profile_kw(0.25, prof[:, i:i + 1]))
        assert one.car_body_acc_front[0] == pytest.approx(batch.car_body_acc_front[i], rel=1e-5)
        assert one.wheel_unloading[0] == pytest.approx(batch.wheel_unloading[i], rel=1e-5)
    # a constant offset and a constant grade excite nothing (float32 round-off only)
    x = np.arange(400) * 0.25
    flat = fe.evaluate(80, **profile_kw(0.25, [(0.01 + 0.002 * x)[None]] * 2))
    assert flat.car_body_acc_front[0] < 1e-4
    assert flat.wheel_unloading[0] < 1e-5


def test_frequency_response_static_limit(model):
    """At low frequency the wheel load follows the vertical profile's second derivative
    through the vehicle inertia; at omega -> 0 a uniform vertical input moves the car rigidly
    (no force, no acceleration)."""
    w = np.array([1e-3])
    H = frequency_response(model, 20.0, w)
    n_w = 2 * model.vehicle.wheelset_dof.shape[0]
    uniform = H[0, :, :n_w].sum(axis=1)
    assert np.abs(uniform[2:2 + n_w]).max() < 1.0  # N per m of uniform lift: ~0
    assert abs(uniform[0]) < 1e-4


def test_bad_input():
    fe = FastEvaluator()
    with pytest.raises(ValueError, match="speed_kmh"):
        fe.evaluate(1000, **profile_kw(0.25, [np.zeros((1, 10)), np.zeros((1, 10))]))
    with pytest.raises(ValueError, match="shapes"):
        fe.evaluate(80, **profile_kw(0.25, [np.zeros((1, 10)), np.zeros((1, 11))]))
    with pytest.raises(ValueError, match="non-finite"):
        fe.evaluate(80, **profile_kw(0.25, [np.full((1, 10), np.nan), np.zeros((1, 10))]))
    with pytest.raises(ValueError, match="dx_m"):
        fe.evaluate(80, **profile_kw(-1.0, [np.zeros((1, 10)), np.zeros((1, 10))]))
    with pytest.raises(ValueError, match="f_max_hz"):
        FastEvaluator(f_max_hz=1.0)


DENSE = [(kmh, s, A, irr)
         for kmh in (25, 50, 80, 110)
         for s, A in ((10, 0.04), (20, 0.08), (40, 0.2), (80, 0.5))
         for irr in ("german-low", "german-high")]


@pytest.mark.slow
@pytest.mark.parametrize("kmh,s,A,irr", DENSE)
def test_agrees_with_full_solver_dense_grid(model, kmh, s, A, irr):
    """The full cross product of the validation grid (run with ``make test-slow``)."""
    full, exc, prof = _full_and_profile(model, kmh, s, A, irr, seed=11)
    fast = FastEvaluator(model.params).evaluate(kmh, **profile_kw(exc.dx_m, prof[:, None, :]))
    if fast.contact_loss[0]:
        assert full.indices["wheel_unloading"] > 0.6
        return
    for key, tol in REL_TOL_DENSE.items():
        ref = full.indices[key]
        assert abs(getattr(fast, key)[0] - ref) <= tol * ref, (key, getattr(fast, key)[0], ref)
