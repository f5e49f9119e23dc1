"""Ride-comfort and running-safety indices, filtering before peaks.

Model: docs/model.md, 'Indices and limits'.

- Car-body acceleration (m/s^2), low-passed at CAR_BODY_FILTER_HZ before peaks.
- Derailment coefficient (Nadal) Q/P = |lateral| / vertical wheel-rail force.
- Wheel unloading rate dP/P_s = (P_s - P)/P_s.
- Contact loss: a low-passed wheel load below CONTACT_LOSS_LOAD_N (:func:`contact_lost`).
- Sperling index W = 0.896 (a^3 F(f)/f)^0.1 per harmonic (a in cm/s^2), W = (sum W_i^10)^0.1.
Report raw peaks alongside filtered ones (callers use `peak_abs` on both).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from scipy import signal as _sig

from .validation import check_positive as _positive

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = [
    "CAR_BODY_ACC_LIMIT_M_S2",
    "WHEEL_UNLOADING_LIMIT",
    "DERAILMENT_COEFFICIENT_LIMIT",
    "CAR_BODY_FILTER_HZ",
    "WHEEL_FORCE_FILTER_HZ",
    "FILTER_ORDER",
    "CONTACT_LOSS_LOAD_N",
    "DEFAULT_MIN_LOAD_N",
    "PEAK_INDEX_NAMES",
    "SPERLING_INDEX_NAMES",
    "INDEX_NAMES",
    "FAST_INDEX_NAMES",
    "CONTACT_LOST_NAME",
    "UNDEFINED_WHEN_CONTACT_LOST",
    "contact_lost",
    "contact_loss_unloading",
    "lowpass",
    "lowpass_gain",
    "sperling_weight",
    "sperling_single",
    "sperling_index",
    "wheel_unloading_rate",
    "DerailmentCoefficient",
    "derailment_coefficient",
    "peak_abs",
]

# Published limits (docs/model.md, 'Indices and limits'): car-body vertical acceleration
# 1.3 m/s^2 (comfort), wheel unloading rate 0.6 and derailment coefficient Q/P 0.8 (safety).
CAR_BODY_ACC_LIMIT_M_S2 = 1.3
WHEEL_UNLOADING_LIMIT = 0.6
DERAILMENT_COEFFICIENT_LIMIT = 0.8

# Filtering before peaks (docs/model.md, 'Indices and limits'): car body low-passed at 20 Hz,
# wheel forces at 20-25 Hz.
CAR_BODY_FILTER_HZ = 20.0
WHEEL_FORCE_FILTER_HZ = 20.0
#: Order of the Butterworth low-pass before peaks, shared by the time-domain filter
#: (:func:`lowpass`, run forward and backward) and the fast evaluator's response filter
#: (:func:`lowpass_gain`): |H(f)|^2 = 1 / (1 + (f / f_c)^(2 FILTER_ORDER)).
FILTER_ORDER = 4

#: Contact loss, ONE definition for the full solver and the fast evaluator: a wheel has lost
#: contact where its wheel-rail normal force P, low-passed like every index
#: (:data:`WHEEL_FORCE_FILTER_HZ`), falls below this load (N); see :func:`contact_lost`.
CONTACT_LOSS_LOAD_N = 1.0e3

#: floor of the vertical wheel force in the Q/P ratio (N): the contact-loss load (the ratio
#: is undefined below it); kept under its old name
DEFAULT_MIN_LOAD_N = CONTACT_LOSS_LOAD_N

# --- the vocabulary of indices ------------------------------------------------------------
#: Peak indices of a run, as named in ``SimulationResult.indices`` (filtered peaks) and
#: ``raw_indices`` (unfiltered), in this order (the CLI table's): car-body vertical
#: acceleration above the front bogie, at the centre, above the rear bogie (m/s^2), roll
#: (rad/s^2) and lateral (m/s^2) acceleration, wheel unloading rate dP/P0 (-), derailment
#: coefficient Q/P (-), wheelset lateral force (N), largest and smallest wheel load (N).
PEAK_INDEX_NAMES = (
    "car_body_acc_front", "car_body_acc_centre", "car_body_acc_rear", "car_body_roll_acc",
    "car_body_lateral_acc", "wheel_unloading", "derailment_coefficient",
    "wheelset_lateral_force", "wheel_load_max", "wheel_load_min",
)
#: Sperling indices of a run (``SimulationResult.indices`` only), vertical at the centre
#: and lateral
SPERLING_INDEX_NAMES = ("sperling_vertical", "sperling_lateral")
#: Every index of a run: the keys of ``SimulationResult.indices``, in order
INDEX_NAMES = PEAK_INDEX_NAMES + SPERLING_INDEX_NAMES
#: The indices the fast evaluator computes: the fields of :class:`solver.fast.FastResult`
#: (one array per index, one entry per section), with the same names and meaning
FAST_INDEX_NAMES = ("car_body_acc_front", "car_body_acc_centre", "wheel_unloading",
                    "derailment_coefficient")
#: Name of the contact-loss flag in both results (``SimulationResult.contact_lost``,
#: ``FastResult.contact_lost``, the ``contact_lost`` key of the JSON summary)
CONTACT_LOST_NAME = "contact_lost"
#: Indices that are undefined (NaN; null in JSON) where contact is lost: Q/P divides by the
#: wheel load, which is zero there
UNDEFINED_WHEN_CONTACT_LOST = ("derailment_coefficient",)

_SPERLING_C = 0.896
_M_S2_TO_CM_S2 = 100.0


def _finite_array(name: str, x: ArrayLike, min_ndim: int = 0) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} could not be converted to a float array") from None
    if a.ndim < min_ndim:
        raise ValueError(f"{name} has shape {a.shape}: must have at least {min_ndim} dimension(s)")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or inf: must be finite")
    return a


def _direction(direction: str) -> str:
    d = direction.strip().lower() if isinstance(direction, str) else None
    aliases = {"vertical": "vertical", "z": "vertical", "lateral": "lateral", "y": "lateral"}
    if d not in aliases:
        raise ValueError(f"direction={direction!r} is out of range: must be 'vertical' or 'lateral'")
    return aliases[d]


def _out(a: np.ndarray):
    return a[()] if a.ndim == 0 else a


# --- filtering ----------------------------------------------------------------------------
def lowpass_gain(f_hz: ArrayLike, cutoff_hz: float, order: int | None = None) -> np.ndarray | np.generic:
    """Magnitude response of :func:`lowpass`: |H(f)|^2 = 1 / (1 + (f / f_c)^(2 n)), the
    Butterworth prototype of order n (default :data:`FILTER_ORDER`) applied forward and
    backward (zero phase), f in Hz (vectorised). 0.5 at the cut-off. The digital filter
    follows it for f well below the sampling rate (bilinear warping aside); the fast
    evaluator applies it to its frequency response.
    """
    n = FILTER_ORDER if order is None else order
    fc = _positive("cutoff_hz", cutoff_hz)
    f = np.asarray(f_hz, dtype=float)
    return _out(np.asarray(1.0 / (1.0 + (f / fc) ** (2 * n)), dtype=float))


def lowpass(signal: ArrayLike, fs_hz: float, cutoff_hz: float, order: int | None = None) -> np.ndarray:
    """Zero-phase Butterworth low-pass along the last axis (butter(output='sos') + sosfiltfilt),
    of order ``order`` (default :data:`FILTER_ORDER`).

    The effective magnitude response is |H(f)|^2 (forward-backward pass, :func:`lowpass_gain`). If
    cutoff_hz >= 0.45 fs_hz the filter would do nothing useful (or be ill-defined near Nyquist):
    a copy of the signal is returned unchanged. For signals shorter than sosfiltfilt's default
    edge padding (3 (2 n_sections + 1) samples) the padding is reduced to len - 1 samples, so
    very short signals still filter (with larger edge transients). Returns a new float array.
    """
    x = _finite_array("signal", signal, min_ndim=1)
    fs = _positive("fs_hz", fs_hz)
    fc = _positive("cutoff_hz", cutoff_hz)
    if order is None:
        order = FILTER_ORDER
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or not 1 <= order <= 20:
        raise ValueError(f"order={order!r} is out of range: must be an integer in [1, 20]")
    n = x.shape[-1]
    if n == 0:
        raise ValueError("signal has 0 samples along the last axis: must have at least 1")
    if fc >= 0.45 * fs:
        return x.copy()
    sos = _sig.butter(int(order), fc, btype="low", output="sos", fs=fs)
    default_pad = 3 * (
        2 * len(sos) + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    )
    padlen = min(default_pad, n - 1)
    return _sig.sosfiltfilt(sos, x, axis=-1, padlen=padlen)


# --- Sperling -----------------------------------------------------------------------------
def sperling_weight(f: ArrayLike, direction: str = "vertical") -> np.ndarray | np.generic:
    """Sperling frequency weighting F(f), f in Hz (>= 0), vectorised.

    vertical: 0.325 f^2 (f <= 5.9), 400/f^2 (5.9 < f <= 20), 1 (f > 20);
    lateral:  0.8 f^2 (f <= 5.4),   650/f^2 (5.4 < f <= 26), 1 (f > 26).
    Sperling's weighting states the low branch for 0.5-5.9 (5.4) Hz (docs/model.md, 'Indices and
    limits'); it is applied below 0.5 Hz too (F -> 0 as f -> 0, so very slow motions carry
    little weight).
    """
    d = _direction(direction)
    fa = _finite_array("f", f)
    if np.any(fa < 0.0):
        raise ValueError(f"f={f!r} is out of range: must be >= 0 Hz")
    if d == "vertical":
        c_low, f1, c_mid, f2 = 0.325, 5.9, 400.0, 20.0
    else:
        c_low, f1, c_mid, f2 = 0.8, 5.4, 650.0, 26.0
    with np.errstate(divide="ignore"):
        mid = c_mid / np.where(fa > 0.0, fa, 1.0) ** 2
    F = np.where(fa <= f1, c_low * fa**2, np.where(fa <= f2, mid, 1.0))
    return _out(np.asarray(F, dtype=float))


def sperling_single(a_m_s2: ArrayLike, f_hz: ArrayLike, direction: str = "vertical") -> np.ndarray | np.generic:
    """Sperling index of one harmonic: W = 0.896 (a^3 F(f)/f)^0.1, a = amplitude in cm/s^2.

    a_m_s2: acceleration amplitude (m/s^2, sign ignored); f_hz > 0. Vectorised (broadcast).
    """
    a = np.abs(_finite_array("a_m_s2", a_m_s2)) * _M_S2_TO_CM_S2
    f = _finite_array("f_hz", f_hz)
    if np.any(f <= 0.0):
        raise ValueError(f"f_hz={f_hz!r} is out of range: must be > 0 Hz")
    F = np.asarray(sperling_weight(f, direction))
    return _out(np.asarray(_SPERLING_C * (a**3 * F / f) ** 0.1, dtype=float))


def sperling_index(acc_m_s2: ArrayLike, fs_hz: float, direction: str = "vertical") -> np.ndarray | np.generic:
    """Sperling index of an acceleration record (m/s^2) sampled at fs_hz, along the last axis.

    De-mean, real FFT X_i (N samples); amplitudes A_i = 2|X_i|/N at f_i = i fs/N > 0 (|X_i|/N for
    the Nyquist bin of even N); W_i = 0.896 (a_i^3 F(f_i)/f_i)^0.1 with a_i = 100 A_i (cm/s^2);
    W = (sum_i W_i^10)^0.1 = 0.896 (sum_i a_i^3 F_i/f_i)^0.1.
    A sine with an integer number of periods in the record reproduces `sperling_single`. For
    broadband signals the result depends on the record length (frequency resolution), as with
    any per-harmonic Sperling evaluation: compare records of equal length.
    Returns a float (1D input) or an array of the leading shape.
    """
    x = _finite_array("acc_m_s2", acc_m_s2, min_ndim=1)
    fs = _positive("fs_hz", fs_hz)
    d = _direction(direction)
    n = x.shape[-1]
    if n < 2:
        raise ValueError(f"acc_m_s2 has {n} sample(s) along the last axis: must have at least 2")
    x = x - x.mean(axis=-1, keepdims=True)
    X = np.fft.rfft(x, axis=-1)
    amp = 2.0 * np.abs(X) / n
    if n % 2 == 0:
        amp[..., -1] *= 0.5
    f = np.fft.rfftfreq(n, d=1.0 / fs)[1:]
    a = amp[..., 1:] * _M_S2_TO_CM_S2
    F = np.asarray(sperling_weight(f, d))
    s = np.sum(a**3 * (F / f), axis=-1)
    return _out(np.asarray(_SPERLING_C * s**0.1, dtype=float))


# --- safety indices -----------------------------------------------------------------------
def contact_lost(P_N: ArrayLike) -> np.ndarray | np.generic:
    """True where a wheel has lost contact: P < :data:`CONTACT_LOSS_LOAD_N` (elementwise).

    The one definition of contact loss, for the full solver (its wheel loads low-passed at
    :data:`WHEEL_FORCE_FILTER_HZ`) and the fast evaluator (P0 + dP of its linear model, band
    limited and low-passed the same way: :func:`contact_loss_unloading`).

    Why a load and why 1 kN: in the Hertz law (docs/model.md, 'Contact') P = (dz / G)^(3/2) for
    dz > 0 and P = 0 otherwise, so the raw load of a wheel off the rail is exactly 0. The
    indices are judged on low-passed loads (docs/model.md, 'Indices and limits'), in which a loss
    shows as a dip that reaches zero or undershoots it (filter ringing) and the fast evaluator's linear
    model extrapolates to negative loads; neither is ever exactly 0. CONTACT_LOSS_LOAD_N =
    1 kN, 1.3 % of the static wheel load P0 = 75.71 kN (docs/model.md, 'Vehicle'), separates "a wheel
    carrying nothing" from "a strongly unloaded wheel": it is far above the float32 rounding
    of the fast evaluator's histories (~1e-7 P0) and far below any load at which a wheel
    still guides (the unloading limit 0.6 leaves 30 kN). In unloading terms contact is lost
    above 1 - 1 kN / P0 = 0.987: a lost contact always exceeds the unloading limit
    (:data:`WHEEL_UNLOADING_LIMIT`), i.e. it is a running-safety exceedance. The same load
    is the floor of the Q/P ratio (:data:`DEFAULT_MIN_LOAD_N`); Q/P is undefined below it.
    """
    P = _finite_array("P_N", P_N)
    return _out(np.asarray(P < CONTACT_LOSS_LOAD_N))


def contact_loss_unloading(P_static_N: ArrayLike) -> np.ndarray | np.generic:
    """The wheel unloading rate above which contact is lost (:func:`contact_lost`):
    1 - CONTACT_LOSS_LOAD_N / P_s, elementwise, P_static_N > 0 (N).

    P = P_s (1 - dP/P_s) < CONTACT_LOSS_LOAD_N  <=>  dP/P_s > 1 - CONTACT_LOSS_LOAD_N / P_s
    (0.987 for the static load of 75.71 kN). The fast evaluator flags contact loss where its
    peak unloading exceeds this (:class:`solver.fast.FastEvaluator`).
    """
    Ps = _finite_array("P_static_N", P_static_N)
    if np.any(Ps <= 0.0):
        raise ValueError(f"P_static_N={P_static_N!r} is out of range: must be > 0 N")
    return _out(np.asarray(1.0 - CONTACT_LOSS_LOAD_N / Ps, dtype=float))


def wheel_unloading_rate(P_N: ArrayLike, P_static_N: ArrayLike) -> np.ndarray | np.generic:
    """Wheel unloading rate dP/P_s = (P_s - P)/P_s, elementwise (broadcast).

    Positive = unloaded; 1 = contact lost (P = 0). P_static_N must be > 0. Not clipped: a
    low-passed load below zero gives more than 1 (the run's reported peak is clipped, see
    :func:`solver.simulate.compute_indices`).
    """
    P = _finite_array("P_N", P_N)
    Ps = _finite_array("P_static_N", P_static_N)
    if np.any(Ps <= 0.0):
        raise ValueError(f"P_static_N={P_static_N!r} is out of range: must be > 0 N")
    return _out(np.asarray((Ps - P) / Ps, dtype=float))


class DerailmentCoefficient(NamedTuple):
    """Result of `derailment_coefficient`: ratio |Q|/max(P, min_load) and the contact-loss mask."""

    ratio: np.ndarray
    contact_lost: np.ndarray


def derailment_coefficient(Q_N: ArrayLike, P_N: ArrayLike,
                           min_load_N: float = DEFAULT_MIN_LOAD_N) -> DerailmentCoefficient:
    """Nadal derailment coefficient Q/P, never NaN or inf.

    ratio = |Q| / max(P, min_load_N) elementwise (broadcast); contact_lost = P < min_load_N
    (with the default floor, :func:`contact_lost`). Where contact_lost is True the ratio is
    only a bounded placeholder (|Q|/min_load_N): Q/P is undefined there (the run's reported
    peak is NaN, :func:`solver.simulate.compute_indices`); judge those samples by
    `contact_lost`, not by the ratio. Unpack as `qp, lost = ...`.
    """
    Q = _finite_array("Q_N", Q_N)
    P = _finite_array("P_N", P_N)
    pmin = _positive("min_load_N", min_load_N)
    try:
        Q, P = np.broadcast_arrays(Q, P)
    except ValueError:
        raise ValueError(f"Q_N shape {Q.shape} and P_N shape {P.shape} do not broadcast") from None
    lost = P < pmin
    ratio = np.abs(Q) / np.maximum(P, pmin)
    return DerailmentCoefficient(_out(np.asarray(ratio, dtype=float)), _out(np.asarray(lost)))


def peak_abs(x: ArrayLike, axis: int = -1) -> np.ndarray | np.generic:
    """max |x| along `axis` (x finite, non-empty along axis)."""
    a = _finite_array("x", x, min_ndim=1)
    try:
        n = a.shape[axis]
    except IndexError:
        raise ValueError(f"axis={axis!r} is out of range for x with {a.ndim} dimension(s)") from None
    if n == 0:
        raise ValueError(f"x has 0 samples along axis={axis}: must have at least 1")
    return _out(np.asarray(np.max(np.abs(a), axis=axis)))
