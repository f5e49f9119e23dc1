"""One vocabulary of index names for the full solver and the fast evaluator, and one filter
order shared by the time-domain low-pass and the fast evaluator's response (issue 8 item 9)."""

from __future__ import annotations

import dataclasses
import inspect

import numpy as np
import pytest

from solver import cosine_trough, simulate
from solver import indices as ix
from solver.fast import FastEvaluator, FastResult, fast_indices


@pytest.fixture(scope="module")
def pair():
    st = cosine_trough(20, 0.02)
    return simulate(80, st, "none"), fast_indices(80, st, "none")


def test_one_tuple_of_names():
    assert isinstance(ix.INDEX_NAMES, tuple) and len(set(ix.INDEX_NAMES)) == len(ix.INDEX_NAMES)
    assert ix.INDEX_NAMES == ix.PEAK_INDEX_NAMES + ix.SPERLING_INDEX_NAMES
    assert set(ix.FAST_INDEX_NAMES) <= set(ix.INDEX_NAMES)
    assert ix.CONTACT_LOST_NAME == "contact_lost"


def test_simulation_result_uses_the_names(pair):
    full, _ = pair
    assert tuple(full.indices) == ix.INDEX_NAMES
    assert tuple(full.raw_indices) == ix.PEAK_INDEX_NAMES
    s = full.summary()
    assert all(k in s for k in ix.INDEX_NAMES) and ix.CONTACT_LOST_NAME in s


def test_fast_result_uses_the_names(pair):
    full, fast = pair
    names = tuple(f.name for f in dataclasses.fields(FastResult))
    assert names == ix.FAST_INDEX_NAMES + (ix.CONTACT_LOST_NAME,)
    d = fast.indices
    assert tuple(d) == ix.FAST_INDEX_NAMES
    one = fast.section(0)
    assert tuple(one) == ix.FAST_INDEX_NAMES + (ix.CONTACT_LOST_NAME,)
    for k in ix.FAST_INDEX_NAMES:           # same name, same quantity (within the fast tolerance)
        assert one[k] == pytest.approx(full.indices[k], rel=0.15, abs=0.02), k
    assert one["contact_lost"] is False and full.contact_lost is False
    # documented backward-compatible alias of the flag
    assert fast.contact_loss is fast.contact_lost


def test_positional_construction_still_works():
    e = np.zeros(2)
    r = FastResult(e, e, e, e, np.zeros(2, bool))
    assert r.contact_loss.tolist() == [False, False]


def test_consumers_share_the_tuple():
    from solver.sweeps import surfaces, thresholds
    from tunnelgym.cli import solver_commands

    assert thresholds.FAST_INDICES == ix.FAST_INDEX_NAMES
    assert tuple(k for k, *_ in solver_commands._TABLE_ROWS) == ix.INDEX_NAMES
    assert set(surfaces.SURFACE_INDICES) <= set(ix.INDEX_NAMES)


def test_full_evaluator_returns_the_same_fields():
    from solver.full_evaluator import FullEvaluator

    x = np.arange(0.0, 40.0, 0.5)
    z = np.where(abs(x - 25) < 5, 0.002 * (1 + np.cos(2 * np.pi * (x - 25) / 10)), 0.0)[None]
    full = FullEvaluator().evaluate(45, dx_m=0.5, vertical_left_m=z, vertical_right_m=z)
    fast = FastEvaluator().evaluate(45, dx_m=0.5, vertical_left_m=z, vertical_right_m=z)
    assert tuple(full.indices) == tuple(fast.indices) == ix.FAST_INDEX_NAMES
    assert full.section(0).keys() == fast.section(0).keys()


def test_filter_order_is_one_constant(monkeypatch):
    """The zero-phase low-pass of the time histories and the fast evaluator's response filter
    read the same order: |H|^2 = 1 / (1 + (f/fc)^(2 FILTER_ORDER))."""
    assert ix.FILTER_ORDER == 4
    assert inspect.signature(ix.lowpass).parameters["order"].default in (None, ix.FILTER_ORDER)
    f = np.array([0.0, 10.0, 20.0, 25.0])
    np.testing.assert_allclose(ix.lowpass_gain(f, 20.0), 1.0 / (1.0 + (f / 20.0) ** 8))
    assert ix.lowpass_gain(20.0, 20.0) == 0.5

    # the digital filter has that gain (bilinear warping aside, fs >> fc)
    fs = 2000.0
    t = np.arange(0.0, 4.0, 1.0 / fs)
    for fr in (10.0, 20.0, 30.0):
        y = ix.lowpass(np.sin(2 * np.pi * fr * t), fs, 20.0)
        mid = slice(t.size // 4, 3 * t.size // 4)
        assert np.max(np.abs(y[mid])) == pytest.approx(ix.lowpass_gain(fr, 20.0), rel=0.03)

    # both follow the constant
    fe4 = FastEvaluator()
    n = fe4.n_fft(200, 0.5, 80.0)
    H4 = fe4._response(80.0, n, 0.5)
    sig = np.sin(2 * np.pi * 30.0 * t)
    y4 = ix.lowpass(sig, fs, 20.0)
    monkeypatch.setattr(ix, "FILTER_ORDER", 2)
    fe2 = FastEvaluator()
    H2 = fe2._response(80.0, n, 0.5)
    k = np.fft.rfftfreq(n, 0.5)[:H4.shape[2]] * 80.0 / 3.6
    ratio = ix.lowpass_gain(k, 20.0, order=2) / ix.lowpass_gain(k, 20.0, order=4)
    np.testing.assert_allclose(np.abs(H2[0, 0]), np.abs(H4[0, 0]) * ratio, rtol=1e-4,
                               atol=1e-6 * np.abs(H4[0, 0]).max())
    y2 = ix.lowpass(sig, fs, 20.0)
    assert np.max(np.abs(y2[mid])) > 1.5 * np.max(np.abs(y4[mid]))
