"""Tests for solver.indices (docs/model.md, 'Indices and limits')."""
from __future__ import annotations

import numpy as np
import pytest

from solver import indices as ind
from solver.indices import (
    derailment_coefficient,
    lowpass,
    peak_abs,
    sperling_index,
    sperling_single,
    sperling_weight,
    wheel_unloading_rate,
)


def test_limits_and_filter_constants():
    assert ind.CAR_BODY_ACC_LIMIT_M_S2 == 1.3
    assert ind.WHEEL_UNLOADING_LIMIT == 0.6
    assert ind.DERAILMENT_COEFFICIENT_LIMIT == 0.8
    assert ind.CAR_BODY_FILTER_HZ == 20.0 and ind.WHEEL_FORCE_FILTER_HZ == 20.0


# --- Sperling -----------------------------------------------------------------------------
def test_sperling_single_reference_values():
    # docs/model.md, 'Indices and limits' checks
    assert round(float(sperling_single(1.0, 1.0, "vertical")), 3) == 3.188
    assert round(float(sperling_single(1.0, 1.0, "lateral")), 3) == 3.488
    assert round(float(sperling_single(0.5, 5.0, "vertical")), 3) == 3.041
    assert sperling_single(-1.0, 1.0) == sperling_single(1.0, 1.0)
    np.testing.assert_allclose(sperling_single([1.0, 0.5], [1.0, 5.0]), [3.1878, 3.0415], atol=1e-4)


@pytest.mark.parametrize("fs, n", [(200.0, 2000), (100.0, 500), (250.0, 1250), (500.0, 4000)])
def test_sperling_index_on_sampled_sines(fs, n):
    # record length n/fs is a whole number of seconds: integer periods at 1 Hz and 5 Hz
    t = np.arange(n) / fs
    s1 = 1.0 * np.sin(2 * np.pi * 1.0 * t + 0.3) + 0.7  # offset is removed
    assert round(float(sperling_index(s1, fs, "vertical")), 3) == 3.188
    assert round(float(sperling_index(s1, fs, "lateral")), 3) == 3.488
    s5 = 0.5 * np.cos(2 * np.pi * 5.0 * t)
    assert round(float(sperling_index(s5, fs, "vertical")), 3) == 3.041


def test_sperling_index_combination_and_batch():
    fs, n = 200.0, 4000
    t = np.arange(n) / fs
    a = np.sin(2 * np.pi * 1.0 * t) + 0.5 * np.sin(2 * np.pi * 5.0 * t)
    w1, w5 = sperling_single(1.0, 1.0), sperling_single(0.5, 5.0)
    assert sperling_index(a, fs) == pytest.approx((w1**10 + w5**10) ** 0.1, rel=1e-9)
    batch = np.vstack([np.sin(2 * np.pi * t), 0.5 * np.sin(2 * np.pi * 5 * t), np.zeros(n)])
    out = sperling_index(batch, fs)
    assert out.shape == (3,)
    np.testing.assert_allclose(out[:2], [w1, w5], rtol=1e-9)
    assert out[2] == 0.0
    # Nyquist bin amplitude (even N): alternating +-A has amplitude A at fs/2
    alt = 0.2 * (-1.0) ** np.arange(n)
    assert sperling_index(alt, fs) == pytest.approx(sperling_single(0.2, fs / 2), rel=1e-9)


def test_sperling_weight_branches():
    fz = np.array([0.0, 0.2, 1.0, 5.9, 6.0, 20.0, 25.0])
    np.testing.assert_allclose(
        sperling_weight(fz, "vertical"), [0.0, 0.325 * 0.04, 0.325, 0.325 * 5.9**2, 400 / 36, 1.0, 1.0]
    )
    fy = np.array([1.0, 5.4, 6.0, 26.0, 30.0])
    np.testing.assert_allclose(sperling_weight(fy, "lateral"), [0.8, 0.8 * 5.4**2, 650 / 36, 650 / 26**2, 1.0])


def test_sperling_bad_input():
    with pytest.raises(ValueError, match="direction='roll'"):
        sperling_weight(1.0, "roll")
    with pytest.raises(ValueError, match="f="):
        sperling_weight(-1.0)
    with pytest.raises(ValueError, match="f_hz=0"):
        sperling_single(1.0, 0.0)
    with pytest.raises(ValueError, match="a_m_s2"):
        sperling_single(np.nan, 1.0)
    with pytest.raises(ValueError, match="fs_hz=-1"):
        sperling_index(np.ones(10), -1.0)
    with pytest.raises(ValueError, match="acc_m_s2 has 1 sample"):
        sperling_index([1.0], 100.0)
    with pytest.raises(ValueError, match="acc_m_s2 has shape"):
        sperling_index(1.0, 100.0)
    with pytest.raises(ValueError, match="acc_m_s2 contains NaN"):
        sperling_index([0.0, np.nan, 1.0], 100.0)


# --- lowpass ------------------------------------------------------------------------------
def test_lowpass_removes_100hz_keeps_2hz():
    fs = 1000.0
    t = np.arange(5000) / fs
    slow = np.sin(2 * np.pi * 2.0 * t)
    x = slow + 0.8 * np.sin(2 * np.pi * 100.0 * t)
    y = lowpass(x, fs, 20.0)
    core = slice(500, -500)
    assert np.max(np.abs(y[core] - slow[core])) < 0.01
    # zero phase: no lag of the 2 Hz component
    assert np.argmax(y[core][:500]) == np.argmax(slow[core][:500])
    # along the last axis of a 2D array
    y2 = lowpass(np.vstack([x, 2 * x]), fs, 20.0)
    np.testing.assert_allclose(y2[1], 2 * y, atol=1e-12)


def test_lowpass_passthrough_and_short_signals():
    x = np.array([1.0, 2.0, 3.0, 2.0])
    y = lowpass(x, 100.0, 45.0)  # cutoff >= 0.45 fs: copy unchanged
    np.testing.assert_array_equal(y, x)
    assert y is not x
    for n in (1, 2, 5, 20):
        out = lowpass(np.ones(n), 100.0, 10.0)
        assert out.shape == (n,) and np.all(np.isfinite(out))
        np.testing.assert_allclose(out, 1.0, atol=1e-9)  # DC passes


@pytest.mark.parametrize(
    "args, match",
    [
        ((np.ones(10), 0.0, 1.0), "fs_hz=0.0"),
        ((np.ones(10), 100.0, -1.0), "cutoff_hz=-1.0"),
        ((np.ones(10), 100.0, 10.0, 0), "order=0"),
        ((np.ones(10), 100.0, 10.0, 2.5), "order=2.5"),
        ((np.array([1.0, np.inf]), 100.0, 10.0), "signal contains NaN or inf"),
        ((np.ones(0), 100.0, 10.0), "signal has 0 samples"),
        ((3.0, 100.0, 10.0), "signal has shape"),
    ],
)
def test_lowpass_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        lowpass(*args)


# --- safety indices -----------------------------------------------------------------------
def test_wheel_unloading_rate():
    P = np.array([70e3, 35e3, 0.0, 100e3])
    np.testing.assert_allclose(wheel_unloading_rate(P, 70e3), [0.0, 0.5, 1.0, -30 / 70])
    np.testing.assert_allclose(wheel_unloading_rate([[10.0, 5.0]], [[10.0], [20.0]]), [[0.0, 0.5], [0.5, 0.75]])
    with pytest.raises(ValueError, match="P_static_N=0"):
        wheel_unloading_rate(P, 0.0)
    with pytest.raises(ValueError, match="P_N contains NaN"):
        wheel_unloading_rate([np.nan], 1.0)


def test_derailment_coefficient():
    Q = np.array([10e3, -20e3, 5e3, 3e3, 0.0])
    P = np.array([50e3, 40e3, 500.0, -100.0, 0.0])
    qp, lost = derailment_coefficient(Q, P, min_load_N=1e3)
    np.testing.assert_allclose(qp, [0.2, 0.5, 5.0, 3.0, 0.0])
    np.testing.assert_array_equal(lost, [False, False, True, True, True])
    assert np.all(np.isfinite(qp))
    res = derailment_coefficient(2.0, 4.0, 1.0)
    assert res.ratio == 0.5 and not res.contact_lost
    # default floor
    assert derailment_coefficient([1.0], [0.0]).ratio[0] == pytest.approx(1.0 / ind.DEFAULT_MIN_LOAD_N)
    with pytest.raises(ValueError, match="min_load_N=0"):
        derailment_coefficient(Q, P, 0.0)
    with pytest.raises(ValueError, match="Q_N contains NaN"):
        derailment_coefficient([np.nan], [1.0], 1.0)
    with pytest.raises(ValueError, match="do not broadcast"):
        derailment_coefficient([1.0, 2.0], [1.0, 2.0, 3.0], 1.0)


def test_peak_abs():
    x = np.array([[1.0, -3.0, 2.0], [-0.5, 0.2, 0.1]])
    np.testing.assert_array_equal(peak_abs(x), [3.0, 0.5])
    np.testing.assert_array_equal(peak_abs(x, axis=0), [1.0, 3.0, 2.0])
    assert peak_abs([-4.0, 1.0]) == 4.0
    with pytest.raises(ValueError, match="axis=2"):
        peak_abs(x, axis=2)
    with pytest.raises(ValueError, match="0 samples"):
        peak_abs(np.ones((2, 0)))
    with pytest.raises(ValueError, match="x contains NaN"):
        peak_abs([np.nan])
