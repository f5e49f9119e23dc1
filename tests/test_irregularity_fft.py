"""sample_german_fft: the trigonometric series evaluated exactly by an inverse FFT."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.fft as sfft

from solver.irregularity import COMPONENTS, german_spectrum, rms_german, sample_german_fft


def test_equals_the_direct_series():
    length, dx, x0 = 60.0, 0.5, -13.0
    prof = sample_german_fft(length, dx, "low", np.random.default_rng(4), x0_m=x0)
    n_pts = prof.x_m.size
    M = sfft.next_fast_len(2 * n_pts, real=True)
    dW = 2 * math.pi / (M * dx)
    k = np.arange(max(1, math.ceil(2 * math.pi / 80 / dW - 1e-9)),
                  min((M - 1) // 2, math.floor(2 * math.pi / 1.0 / dW + 1e-9)) + 1)
    W = k * dW
    phases = np.random.default_rng(4).uniform(0, 2 * math.pi, size=(4, k.size))
    spec = german_spectrum("low")
    amp = np.sqrt(2 * dW * np.vstack([spec.psd(c, W) for c in COMPONENTS]))
    x = x0 + dx * np.arange(n_pts)
    eta = (amp[:, :, None] * np.cos(W[None, :, None] * x[None, None, :] + phases[:, :, None])).sum(axis=1)
    z_v, th, y_a, g = eta
    np.testing.assert_allclose(prof.left_vertical_m, z_v - spec.b * th, atol=1e-15)
    np.testing.assert_allclose(prof.right_lateral_m, y_a + 0.5 * g, atol=1e-15)
    np.testing.assert_array_equal(prof.x_m, x)


def test_rms_matches_the_spectrum():
    v, a = [], []
    for s in range(60):
        p = sample_german_fft(1300.0, 0.5, "low", np.random.default_rng(s))
        v.append(np.mean((0.5 * (p.left_vertical_m + p.right_vertical_m)) ** 2))
        a.append(np.mean((0.5 * (p.left_lateral_m + p.right_lateral_m)) ** 2))
    assert math.sqrt(np.mean(v)) == pytest.approx(rms_german("vertical", "low"), rel=0.03)
    assert math.sqrt(np.mean(a)) == pytest.approx(rms_german("alignment", "low"), rel=0.03)


def test_seeded_and_checked():
    a = sample_german_fft(100.0, 0.5, "high", np.random.default_rng(1))
    b = sample_german_fft(100.0, 0.5, "high", np.random.default_rng(1))
    np.testing.assert_array_equal(a.left_vertical_m, b.left_vertical_m)
    with pytest.raises(ValueError, match="wavelength_min_m=0.5 is out of range"):
        sample_german_fft(100.0, 0.5, "low", np.random.default_rng(1), wavelength_min_m=0.5)
    with pytest.raises(ValueError, match="rng="):
        sample_german_fft(100.0, 0.5, "low", 3)
