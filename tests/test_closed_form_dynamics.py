"""Closed-form verification of the integrator (docs/model.md, 'Closed-form checks', checks 2, 3, 4, 6).

The test-only kernels here (tests/reference/kernels.py) run the solver's own Zhai update
(:func:`solver.kernel.zhai_step`) and mode shapes; the production ``simulate_kernel`` itself is
checked against the Winkler / Hetenyi closed forms in tests/test_kernel_closed_form.py.

* Zhai's method on a single DOF (``zhai_linear_kernel``): period error, amplitude drift,
  second-order accuracy, damped decay;
* a two-mass quarter car on a moving harmonic base against its complex transfer function;
* a constant load moving on an undamped Winkler beam (periodic ring, ``moving_loads_kernel``)
  against the infinite-beam steady state, its static (Hetenyi) limit and the convergence in the
  number of harmonics;
* a simply supported beam under a moving force (sine basis) against Fryba's modal series.

Conventions of the kernels: z positive downward, SI units, per-unit-length modal matrices
(kz[a] = EI kappa_a^4 + k, cz[a] = c, mz_inv = 1/m), loads enter as (2/L) P phi_a(x).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver.track import BASIS_PERIODIC, BASIS_SINE, mode_wavenumbers

# tests/ is on sys.path (pytest prepends the test modules' directory)
from analytical.fryba import (
    dynamic_factor,
    first_natural_frequency,
    moving_force_deflection,
    natural_circular_frequency,
    static_midspan_deflection,
)
from analytical.oscillators import (
    quarter_car_natural_frequencies,
    quarter_car_transfer,
    sdof_free_response,
)
from analytical.winkler import (
    critical_speed,
    hetenyi_deflection,
    moving_load_peak_deflection,
)
from analytical.winkler_ring import ring_moving_load_deflection, ring_quasi_static_state
from reference.kernels import moving_loads_kernel, zhai_linear_kernel

# CHN60 rail on a continuous Winkler bed equivalent to 60 MN/m fasteners every 0.6 m
EI_RAIL = 2.059e11 * 3.217e-5
M_RAIL = 60.64
K_BED = 60e6 / 0.6
P0 = 75.71e3


# =========================================================================== helpers
def _run_linear(minv, k, c, force, dt, x0, v0):
    """Zhai integration of M x'' + C x' + K x = f_n; returns (x_n, a_n), shape (n_steps, n)."""
    n_steps = force.shape[0]
    n = len(minv)
    out_x = np.zeros((n_steps, n))
    out_a = np.zeros((n_steps, n))
    zhai_linear_kernel(np.ascontiguousarray(minv, dtype=np.float64),
                       np.ascontiguousarray(k, dtype=np.float64),
                       np.ascontiguousarray(c, dtype=np.float64),
                       np.ascontiguousarray(force, dtype=np.float64), float(dt), int(n_steps),
                       np.array(x0, dtype=np.float64), np.array(v0, dtype=np.float64),
                       out_x, out_a)
    return out_x, out_a


def _sdof(omega, dt, n_steps, x0=1e-3, v0=0.0, zeta=0.0, mass=2.0):
    m = mass
    x, _ = _run_linear([1.0 / m], [[m * omega**2]], [[2.0 * zeta * m * omega]],
                       np.zeros((n_steps, 1)), dt, [x0], [v0])
    return np.arange(n_steps) * dt, x[:, 0]


def _zero_crossings(t, x):
    """Times where x changes sign, linearly interpolated between samples."""
    i = np.flatnonzero(np.sign(x[:-1]) * np.sign(x[1:]) < 0)
    return t[i] - x[i] * (t[i + 1] - t[i]) / (x[i + 1] - x[i])


def _measured_period(t, x):
    """Period from a least-squares line through all zero-crossing times (half a period apart)."""
    tc = _zero_crossings(t, x)
    slope = np.polyfit(np.arange(tc.size), tc, 1)[0]
    return 2.0 * slope, tc.size


def _peaks(t, x):
    """Positive peaks of x: (time, value) by a parabola through the three samples at each
    discrete local maximum."""
    i = np.flatnonzero((x[1:-1] > x[:-2]) & (x[1:-1] >= x[2:]) & (x[1:-1] > 0)) + 1
    y0, y1, y2 = x[i - 1], x[i], x[i + 1]
    den = y0 - 2.0 * y1 + y2
    d = 0.5 * (y0 - y2) / den
    return t[i] + d * (t[1] - t[0]), y1 - 0.25 * (y0 - y2) * d


# =========================================================================== 1. integrator (9.6)
OMEGA_SDOF = 2.0 * math.pi * 1.3  # rad/s; any value: the method depends on omega dt only


def test_sdof_period_error_and_no_amplitude_drift_at_omega_dt_01():
    """Undamped SDOF, x(0) = 1 mm, x'(0) = 0, omega dt = 0.1, 102 periods (6 400+ steps).

    Period: least-squares slope of all zero-crossing times (linear interpolation between samples,
    accurate because x'' = 0 at a crossing). Amplitude: the positive peaks (parabola through the
    three samples at each discrete maximum); the peak of period 100 must be within 0.5 % of x(0),
    and the spread of all 102 peaks as well (an energy-growing or -losing scheme drifts steadily).
    """
    omega, dt = OMEGA_SDOF, 0.1 / OMEGA_SDOF
    T = 2.0 * math.pi / omega
    n = int(round(102 * T / dt))
    x0 = 1e-3
    t, x = _sdof(omega, dt, n, x0=x0)
    assert np.all(np.isfinite(x))
    period, n_cross = _measured_period(t, x)
    assert n_cross >= 200
    err = period / T - 1.0
    assert abs(err) < 5e-4, f"period error {err:.3e} at omega dt = 0.1"
    tp, ap = _peaks(t, x)
    assert ap.size >= 100
    k100 = int(np.argmin(np.abs(tp - 100 * T)))
    drift_100 = ap[k100] / x0 - 1.0
    spread = (ap.max() - ap.min()) / x0
    assert abs(drift_100) < 5e-3, f"amplitude after 100 periods off by {drift_100:.3e}"
    assert spread < 5e-3, f"peak amplitudes spread {spread:.3e} over 100 periods"
    # the peaks are also where the closed form puts them (phase): within the period error
    assert abs(tp[k100] - 100 * period) < 0.01 * T


def test_zhai_is_second_order():
    """Halving dt cuts the period error and the global error of x(t) over 10 periods ~4x."""
    omega = OMEGA_SDOF
    T = 2.0 * math.pi / omega
    x0 = 1e-3
    errs_period, errs_global = [], []
    for dt in (0.1 / omega, 0.05 / omega):
        n = int(round(20 * T / dt))
        t, x = _sdof(omega, dt, n, x0=x0)
        period, _ = _measured_period(t, x)
        errs_period.append(abs(period / T - 1.0))
        win = t <= 10 * T
        exact = sdof_free_response(t[win], x0, 0.0, omega)
        errs_global.append(np.max(np.abs(x[win] - exact)) / x0)
    r_period = errs_period[0] / errs_period[1]
    r_global = errs_global[0] / errs_global[1]
    assert 3.6 < r_period < 4.4, f"period-error ratio {r_period:.3f} (errors {errs_period})"
    assert 3.6 < r_global < 4.4, f"global-error ratio {r_global:.3f} (errors {errs_global})"
    # absolute level at omega dt = 0.1: a pure phase error, 10 periods x 2 pi x period error
    assert errs_global[0] == pytest.approx(20.0 * math.pi * errs_period[0], rel=0.1)


def test_sdof_damped_free_decay_matches_closed_form():
    """5 % damping, omega dt = 0.05: x(t) within 0.5 % of x(0) of the closed form over 10 periods."""
    omega, zeta = OMEGA_SDOF, 0.05
    dt = 0.05 / omega
    T = 2.0 * math.pi / omega
    n = int(round(10 * T / dt))
    t, x = _sdof(omega, dt, n, x0=1e-3, v0=0.02, zeta=zeta)
    exact = sdof_free_response(t, 1e-3, 0.02, omega, zeta)
    scale = np.max(np.abs(exact))
    assert np.max(np.abs(x - exact)) < 5e-3 * scale
    # the decay itself: ten periods shrink the envelope by exp(-zeta omega 10 T)
    tp, ap = _peaks(t, x)
    ratio = ap[-1] / ap[0]
    expect = math.exp(-zeta * omega * (tp[-1] - tp[0]))
    assert ratio == pytest.approx(expect, rel=5e-3)


# =========================================================================== 2. quarter car (9.4)
# Metro quarter car: body share per wheel m_c/8, unsprung m_t/4 + m_w/2 (docs/model.md, 'Vehicle'),
# suspension 0.25 MN/m and 20 kN s/m (body bounce ~1 Hz, ~26 % damping), contact spring the
# linearised Hertz stiffness 1.5 P0^(1/3) / G at R = 0.42 m (~1.2 GN/m).
QC_MS = 48_800.0 / 8.0
QC_MU = 2_310.0 / 4.0 + 2_080.0 / 2.0
QC_KS = 0.25e6
QC_CS = 20.0e3
QC_G = 4.57 * 0.42**-0.149 * 1e-8
QC_KT = 1.5 * P0 ** (1.0 / 3.0) / QC_G
QC_CT = 0.0
QC_WAVELENGTH = 20.0  # m, harmonic profile r(x) = r0 sin(2 pi x / lambda)
QC_R0 = 1e-3
QC_F_BODY = quarter_car_natural_frequencies(QC_MS, QC_MU, QC_KS, QC_KT)[0]


def _quarter_car_response(f_hz, dt=1e-4, periods=25):
    """Zhai run from rest; base motion enters as the tyre force k_t r + c_t r' on the wheel."""
    speed = f_hz * QC_WAVELENGTH
    om = 2.0 * math.pi * speed / QC_WAVELENGTH
    n = int(math.ceil(periods / f_hz / dt))
    t = np.arange(n) * dt
    r = QC_R0 * np.sin(om * t)
    rd = QC_R0 * om * np.cos(om * t)
    M = np.array([QC_MS, QC_MU])
    K = np.array([[QC_KS, -QC_KS], [-QC_KS, QC_KS + QC_KT]])
    C = np.array([[QC_CS, -QC_CS], [-QC_CS, QC_CS + QC_CT]])
    force = np.zeros((n, 2))
    force[:, 1] = QC_KT * r + QC_CT * rd
    x, _ = _run_linear(1.0 / M, K, C, force, dt, [0.0, 0.0], [0.0, 0.0])
    return t, x, om


def _harmonic_fit(t, y, om):
    """Complex amplitude Y with y ~ Im(Y e^{i om t}) + const (least squares)."""
    A = np.column_stack([np.sin(om * t), np.cos(om * t), np.ones_like(t)])
    a, b, _ = np.linalg.lstsq(A, y, rcond=None)[0]
    return a + 1j * b  # a sin + b cos = Im((a + i b) e^{i om t})


@pytest.mark.parametrize("f_hz", [0.5, QC_F_BODY, 3.0], ids=["0.5Hz", "body-resonance", "3Hz"])
def test_quarter_car_steady_amplitude_matches_transfer_function(f_hz):
    """Sprung (and unsprung) steady amplitude and phase, fitted over periods 20-25, against the
    complex transfer function H_s(omega) r0 (1 %); the base moves as r = r0 sin(omega t)."""
    assert 0.8 < QC_F_BODY < 1.2  # docs/model.md, 'Vehicle' body bounce band
    t, x, om = _quarter_car_response(f_hz)
    T = 2.0 * math.pi / om
    win = t >= 20.0 * T
    hs, hu = quarter_car_transfer(om, QC_MS, QC_MU, QC_KS, QC_CS, QC_KT, QC_CT)
    zs = _harmonic_fit(t[win], x[win, 0], om) / QC_R0
    zu = _harmonic_fit(t[win], x[win, 1], om) / QC_R0
    err_s = abs(zs) / abs(hs) - 1.0
    err_u = abs(zu) / abs(hu) - 1.0
    assert abs(err_s) < 0.01, f"sprung amplitude error {err_s:.2e} at {f_hz:.3f} Hz"
    assert abs(err_u) < 0.01, f"unsprung amplitude error {err_u:.2e} at {f_hz:.3f} Hz"
    assert abs(np.angle(zs / hs)) < 0.01
    # the raw peak of the last periods tells the same (no residual transient)
    peak = np.max(np.abs(x[win, 0])) / QC_R0
    assert peak == pytest.approx(abs(hs), rel=0.01)
    if f_hz == QC_F_BODY:
        assert abs(hs) > 1.5  # resonant amplification actually exercised


# =========================================================================== 3/4/6. Winkler ring
RING_L = 120.0
RING_N = 300
RING_ZETA = 0.02  # of the foundation frequency sqrt(k/m)
RING_C = 2.0 * RING_ZETA * math.sqrt(K_BED * M_RAIL)  # N s/m per m
C_CR = critical_speed(K_BED, EI_RAIL, M_RAIL)


def _ring_matrices(n_harm, c=RING_C):
    kap = mode_wavenumbers(BASIS_PERIODIC, RING_L, n_harm)
    nm = kap.size
    kz = np.ascontiguousarray((EI_RAIL * kap**4 + K_BED).reshape(nm, 1, 1))
    cz = np.full((nm, 1, 1), float(c))
    return kap, kz, cz


def _ring_run(speed, n_harm, t_end, x_load0=0.0, probe_x=0.0, dt_max=1e-5, c=RING_C):
    """Load P0 moving round the ring from its quasi-static state; returns t, out_w, dt."""
    kap, kz, cz = _ring_matrices(n_harm, c)
    w_max = math.sqrt(float(kz[:, 0, 0].max()) / M_RAIL)
    dt = min(dt_max, 1.0 / w_max)  # omega_max dt <= 1 (limit 2)
    n = int(math.ceil(t_end / dt))
    q, qd = ring_quasi_static_state(P0, K_BED, EI_RAIL, RING_L, n_harm, x_load0, speed)
    qz = np.ascontiguousarray(q.reshape(-1, 1))
    vqz = np.ascontiguousarray(qd.reshape(-1, 1))
    out = np.zeros((n, 2))
    moving_loads_kernel(BASIS_PERIODIC, float(RING_L), int(n_harm), kz, cz,
                        np.array([1.0 / M_RAIL]), 0, np.array([P0]), np.array([float(x_load0)]),
                        float(speed), float(dt), int(n), qz, vqz, float(probe_x), out)
    return np.arange(n) * dt, out, dt


def _steady_under_load(alpha, n_harm=RING_N, t_end=0.4):
    """Mean and relative spread of the deflection under the load over the last 0.05 s; the
    probe sits where the load passes 0.02 s before the end."""
    v = alpha * C_CR
    probe = (v * (t_end - 0.02)) % RING_L
    t, out, _ = _ring_run(v, n_harm, t_end, probe_x=probe)
    assert np.all(np.isfinite(out))
    tail = out[t >= t_end - 0.05, 1]
    mean = float(tail.mean())
    return mean, float((tail.max() - tail.min()) / mean), t, out, probe


@pytest.mark.parametrize("alpha", [0.3, 0.6])
def test_moving_load_on_winkler_beam_steady_state(alpha):
    """Deflection under a constant load moving at alpha c_cr on the 120 m ring (N = 300).

    The closed form is the undamped infinite beam. The ring carries a small viscous bed damping
    (2 % of critical at sqrt(k/m)): every mode then decays at c/(2m) = 26 1/s, so the transient
    launched from the quasi-static initial state (a (1/sqrt(1-alpha^2) - 1) mismatch) has died to
    ~1e-4 after 0.4 s (a lossless ring would carry it round for ever), while the steady value
    moves by < 0.1 % (ring series with and without c). The ring is long enough: the steady
    response decays as exp(-beta sqrt(1-alpha^2) |s|), ~e^-67 at half the ring for alpha = 0.6.
    """
    v = alpha * C_CR
    w_cf = moving_load_peak_deflection(P0, K_BED, EI_RAIL, M_RAIL, v)
    w_under, spread, t, out, probe = _steady_under_load(alpha)
    assert spread < 2e-3, f"not steady: spread {spread:.2e}"
    err = w_under / w_cf - 1.0
    assert abs(err) < 0.02, f"alpha={alpha}: {w_under:.4e} vs {w_cf:.4e} ({err:+.2%})"
    # the same ring's modal steady state (damped, N harmonics): the kernel adds no error of its
    # own (this also catches a mis-normalised constant mode, worth ~1 % here)
    w_ring = ring_moving_load_deflection(0.0, P0, K_BED, EI_RAIL, M_RAIL, v, RING_L, RING_N, RING_C)[0]
    assert w_under == pytest.approx(w_ring, rel=5e-4)
    # the damping does not matter at this level
    w_ring0 = ring_moving_load_deflection(0.0, P0, K_BED, EI_RAIL, M_RAIL, v, RING_L, RING_N, 0.0)[0]
    assert abs(w_ring / w_ring0 - 1.0) < 1e-3
    # the dynamic amplification is really there (not just the static value)
    assert w_under / moving_load_peak_deflection(P0, K_BED, EI_RAIL, M_RAIL, 0.0) > 1.0 / math.sqrt(1 - alpha**2) - 0.01
    # the fixed probe sees the deflection bowl pass in the last 0.05 s (the load is over it at
    # t_end - 0.02 s): its peak is the peak deflection of the beam (undamped: under the load)
    last = t >= t[-1] - 0.05
    assert np.argmax(out[last, 0]) not in (0, np.count_nonzero(last) - 1)
    assert np.max(out[last, 0]) == pytest.approx(w_cf, rel=0.02)
    # ... and the whole bowl seen by the probe is the ring's damped steady shape w(s), s = x - x_P
    s = probe - v * t[last]
    s = (s + 0.5 * RING_L) % RING_L - 0.5 * RING_L
    w_shape = ring_moving_load_deflection(s, P0, K_BED, EI_RAIL, M_RAIL, v, RING_L, RING_N, RING_C)
    assert np.max(np.abs(out[last, 0] - w_shape)) < 1e-3 * w_shape.max()
    assert s[np.argmax(w_shape)] < 0.0  # damping: the peak trails the load (z down, load to +x)


def test_moving_load_static_limit_is_hetenyi():
    """At 5 m/s (alpha = 0.005) the deflection under the load is Hetenyi's w0 (1 %), and the
    deflection seen at a fixed probe while the load passes it, plotted against the distance to
    the load, is Hetenyi's w(x) (within 1 % of w0)."""
    v = 5.0
    x0, probe = 57.0, 60.0
    t, out, _ = _ring_run(v, RING_N, 1.2, x_load0=x0, probe_x=probe)
    w0 = float(hetenyi_deflection(0.0, P0, K_BED, EI_RAIL))
    assert w0 == pytest.approx(0.528e-3, rel=2e-3)  # spec 9.1
    under = out[:, 1]
    assert np.max(np.abs(under / w0 - 1.0)) < 0.01
    dist = probe - (x0 + v * t)  # probe position relative to the load
    w_shape = hetenyi_deflection(dist, P0, K_BED, EI_RAIL)
    assert np.max(np.abs(out[:, 0] - w_shape)) < 0.01 * w0
    assert np.min(out[:, 0]) < -0.02 * w0  # the uplift ahead/behind the load is reproduced


def test_winkler_moving_load_converges_with_harmonics():
    """alpha = 0.3: the deflection under the load approaches the closed form as N grows
    (25 ... 400 harmonics on the 120 m ring; the missing modes are stiff, so the truncation error
    falls ~N^-3); at every N the kernel equals the ring's modal series of the same N."""
    alpha = 0.3
    v = alpha * C_CR
    w_cf = moving_load_peak_deflection(P0, K_BED, EI_RAIL, M_RAIL, v)
    ns = [25, 50, 100, 200, 400]
    errs = []
    for n in ns:
        w, spread, *_ = _steady_under_load(alpha, n_harm=n, t_end=0.3)
        assert spread < 5e-3
        w_ring = ring_moving_load_deflection(0.0, P0, K_BED, EI_RAIL, M_RAIL, v, RING_L, n, RING_C)[0]
        assert w == pytest.approx(w_ring, rel=2e-3), f"N={n}"
        errs.append(abs(w / w_cf - 1.0))
    errs = np.array(errs)
    assert errs[0] > 0.1  # a coarse basis is visibly wrong (the check can fail)
    assert np.all(np.diff(errs) < 0), f"not monotone: {errs}"
    assert errs[-1] < 0.005
    # rate: each doubling gains at least 4x while far above the damping/ring floor
    assert np.all(errs[1:4] / errs[2:5] > 4.0), f"slow convergence: {errs}"


# =========================================================================== 5. Fryba (9.3)
FR_L = 20.0  # m, span
FR_EI = 1.0e10  # N m^2
FR_M = 1.0e4  # kg/m
FR_P = 1.0e5  # N
FR_N = 20  # sine modes


def _fryba_run(alpha, free_periods=2.0):
    f1 = first_natural_frequency(FR_L, FR_EI, FR_M)
    v = alpha * 2.0 * f1 * FR_L
    kap = mode_wavenumbers(BASIS_SINE, FR_L, FR_N)
    kz = np.ascontiguousarray((FR_EI * kap**4).reshape(-1, 1, 1))
    cz = np.zeros_like(kz)
    dt = 0.25 / natural_circular_frequency(FR_N, FR_L, FR_EI, FR_M)
    t_end = FR_L / v + free_periods / f1
    n = int(math.ceil(t_end / dt))
    qz = np.zeros((FR_N, 1))
    vqz = np.zeros((FR_N, 1))
    out = np.zeros((n, 2))
    moving_loads_kernel(BASIS_SINE, float(FR_L), int(FR_N), kz, cz, np.array([1.0 / FR_M]), 0,
                        np.array([FR_P]), np.array([0.0]), float(v), float(dt), int(n), qz, vqz,
                        0.5 * FR_L, out)
    return np.arange(n) * dt, out, v


def test_fryba_dynamic_factor_at_alpha_0618():
    """Peak mid-span deflection / (P L^3 / 48 EI) = 1.732 at alpha = v / (2 f1 L) = 0.618."""
    assert dynamic_factor(0.618) == pytest.approx(1.732, rel=1e-3)  # the closed form itself
    t, out, v = _fryba_run(0.618)
    w_st = static_midspan_deflection(FR_P, FR_L, FR_EI)
    factor = np.max(out[:, 0]) / w_st
    assert factor == pytest.approx(1.732, rel=0.015), f"dynamic factor {factor:.4f}"
    # the peak happens while the force is still on the span
    assert t[np.argmax(out[:, 0])] < FR_L / v


@pytest.mark.parametrize("alpha", [0.2, 0.618, 1.0])
def test_fryba_midspan_history_matches_modal_series(alpha):
    """Whole mid-span history (crossing + two periods of free vibration) against the modal
    series (200 terms), within 1 % of its peak; column 1 (under the load) is zero once it left."""
    t, out, v = _fryba_run(alpha)
    w_cf = moving_force_deflection(0.5 * FR_L, t, FR_P, FR_L, FR_EI, FR_M, v)
    peak = np.max(np.abs(w_cf))
    assert np.max(np.abs(out[:, 0] - w_cf)) < 0.01 * peak
    # static sanity of the series: at the crossing's start nothing has moved
    assert abs(w_cf[0]) < 1e-12 * peak
    assert np.all(out[t > FR_L / v + 1e-9, 1] == 0.0)
