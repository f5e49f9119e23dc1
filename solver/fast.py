"""Fast evaluator: the linearised vehicle–track model applied by FFT to a rail profile.

Derived from the same parameters and matrices as the full solver (:mod:`solver.model`):

* vehicle: the 35-DOF M, C, K of :func:`solver.vehicle.assemble_vehicle`;
* vertical contact: Hertz linearised at the static wheel load, k_H = 3/2 P0^(1/3) / G, in
  series with the track: dP = (I + k_H alpha(w))^-1 k_H (T x - eta), where alpha(w) is the
  (8 x 8) receptance of the modal ring track between the wheel positions (wheels at rest on
  the ring: the Doppler shift is negligible far below the track's critical speed);
* lateral: Kalker linear creep at the static load (equivalent conicity, rails rigid
  laterally), Q = F_y - s P tan(lambda) as in the kernel.

With X the front-wheelset position, the input of wheel w is eta(X + x_w); in the wavenumber
domain that is a phase factor exp(i k x_w), folded into the frequency response once per speed:
Y(k) = H_eff(k) U(k), H_eff(k) = sum_w H_w(w = v k) exp(i k x_w), U the four rail channels
(vertical left/right, lateral left/right). Outputs are low-passed like the full solver's
(zero-phase 4th-order Butterworth at 20 Hz: |H_b|^2 = 1/(1 + (f/fc)^8)) and reduced to peaks.

A section's profile is taken relative to the chord between its end values (a uniform
settlement or a constant grade excites nothing) and zero-padded so the response dies out before
the FFT wraps. Where a wheel loses contact the linear model cannot hold; the result says so
in ``contact_lost``, by the full solver's definition (:func:`solver.indices.contact_lost`: the
low-passed wheel load P0 + dP below :data:`solver.indices.CONTACT_LOSS_LOAD_N`, i.e. a peak
unloading above :func:`solver.indices.contact_loss_unloading` of the static load).

Input (:meth:`FastEvaluator.evaluate` and the other entry points): sections at least the car's
wheel span long, on a grid that carries the kept band (:func:`check_grid_band`).

Judged range: the output histories are the irfft of the kept band on a coarser grid, n_out
samples over the FFT period of n input samples, so output sample j has the front wheelset at
X_j = j dx n / n_out past the first profile sample. ``evaluate(..., judge_from_m, judge_to_m)``
takes the peaks over the samples with X_j in that range only (an evaluation window: a lead-in
that brings the car into its dynamic state, then the section judged);
:func:`solver.simulate.simulate_arrays` judges the full solver's run the same way.

Runs (:meth:`FastEvaluator.evaluate_runs`): adjacent sections at one speed in ONE window (the
car crosses the stretch in one pass), judged over one range per section. Runs with equal
(speed, n_x) share one rfft / irfft; each run has :meth:`FastEvaluator.evaluate`'s FFT length
for its own n_x and speed, and :func:`_reduce_peaks_ranges` reduces all ranges of a batch with
the arithmetic of :func:`_reduce_peaks`, so a run with one range is exactly an ``evaluate``
row. Every new (speed, n_x) pair computes its response once (tens to hundreds of ms; cached).

Fixed windows, step after step (:class:`LineEvaluator`, the environment's loop): each window is
a fixed profile set (the episode's irregularity) plus a common vertical profile (the rail's
settlement-induced profile, the same under both rails). By linearity the fixed part's histories
are computed once per (FFT length, speed level) and kept over the judged samples; the common
part needs one rfft per window and 5 of the 18 output channels (a common vertical input does not
roll the symmetric car: dP right = dP left, dQ = -s tan(lambda) dP). The same peaks as
:meth:`FastEvaluator.evaluate_rows` on the full profiles to float32 rounding, at ~10 us per
window instead of ~45.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.fft as sfft
from numba import njit

from . import indices as ix
from .config import PASS_JIT_OPTIONS, jit, jit_fast
from .contact import contact_rows, hertz_stiffness
from .excitation import build_excitation, run_geometry
from .model import CoupledModel, build_model
from .params import ModelParams
from .settlement import NoSettlement, SettlementProfile
from .track import shape_functions
from .validation import check_range
from .vehicle import BODY, PITCH, Z

if TYPE_CHECKING:
    from collections.abc import Callable

#: output channel of the car-body acceleration at the centre (channel 0: above the front bogie)
OUT_ACC_CENTRE = 1

#: Shortest wavelength of the model's excitation (m): the German-spectrum irregularity is
#: drawn over wavelengths 1-80 m (docs/model.md, 'Track irregularity', "customary for metros"; the
#: ``wavelength_min_m`` default of :mod:`solver.irregularity`). A profile grid with
#: dx <= EXCITATION_WAVELENGTH_MIN_M / 2 carries all of it (:func:`check_grid_band`).
EXCITATION_WAVELENGTH_MIN_M = 1.0


@dataclass
class FastResult:
    """Peaks per section (arrays of shape (n_sections,)), SI units, 20 Hz low-passed.

    Fields: the indices :data:`solver.indices.FAST_INDEX_NAMES`, with the names and meaning
    of ``SimulationResult.indices`` (peak |car-body acceleration| above the front bogie and
    at the centre, m/s^2; wheel unloading rate dP/P0 and derailment coefficient Q/P, -), and
    the contact-loss flag ``contact_lost`` (:data:`solver.indices.CONTACT_LOST_NAME`; the
    same definition as the full solver's, :func:`solver.indices.contact_lost`).
    ``contact_loss`` is an alias of ``contact_lost`` (its name before issue 8).

    The index arrays are the evaluator's peaks as computed (the environments read them):
    where ``contact_lost`` is True the linear model has extrapolated past the loss, so
    ``wheel_unloading`` may exceed 1 and ``derailment_coefficient`` is only the bounded
    |Q| / max(P, CONTACT_LOSS_LOAD_N). :attr:`indices` and :meth:`section` report them as
    the full solver does: unloading 1 and Q/P NaN (undefined) there.
    """

    car_body_acc_front: np.ndarray
    car_body_acc_centre: np.ndarray
    wheel_unloading: np.ndarray
    derailment_coefficient: np.ndarray
    contact_lost: np.ndarray

    @property
    def contact_loss(self) -> np.ndarray:
        """Alias of :attr:`contact_lost` (the flag's name before issue 8)."""
        return self.contact_lost

    @property
    def indices(self) -> dict[str, np.ndarray]:
        """{name: (n_sections,) array} for :data:`solver.indices.FAST_INDEX_NAMES`, as
        ``SimulationResult.indices`` reports them: where contact is lost, wheel unloading 1
        and the indices of :data:`solver.indices.UNDEFINED_WHEN_CONTACT_LOST` NaN."""
        lost = np.asarray(self.contact_lost, bool)
        out = {k: np.array(getattr(self, k), dtype=float) for k in ix.FAST_INDEX_NAMES}
        out["wheel_unloading"][lost] = 1.0
        for k in ix.UNDEFINED_WHEN_CONTACT_LOST:
            out[k][lost] = np.nan
        return out

    def section(self, i: int) -> dict[str, float | bool]:
        """Section i's indices (as :attr:`indices`, floats) and ``contact_lost`` (bool): the
        shape of ``SimulationResult.indices`` plus its flag."""
        d: dict[str, float | bool] = {k: float(v[i]) for k, v in self.indices.items()}
        d[ix.CONTACT_LOST_NAME] = bool(self.contact_lost[i])
        return d


if tuple(f.name for f in dataclasses.fields(FastResult)) != (ix.FAST_INDEX_NAMES
                                                             + (ix.CONTACT_LOST_NAME,)):
    raise ImportError("FastResult's fields must be solver.indices.FAST_INDEX_NAMES + "
                      "(CONTACT_LOST_NAME,)")


def track_receptance(model: CoupledModel, omega: np.ndarray) -> np.ndarray:
    """alpha[j, i, k]: rail deflection at wheel i per unit load at wheel k, at omega[j] (m/N).

    alpha_ik = sum_a phi_a(x_i) phi_a(x_k) (2/L) [(K_a + i w C_a - w^2 M)^-1]_{r_i r_k}.
    """
    trk, vm = model.track, model.vehicle
    n_ws = vm.wheelset_dof.shape[0]
    x = np.mod(vm.wheelset_x_m, trk.length_m)
    phi = shape_functions(trk.basis, trk.length_m, trk.n_harmonics, x)  # (n_ws, n_m)
    w = omega[:, None, None, None]
    dyn = trk.kz[None] + 1j * w * trk.cz[None] - w ** 2 * np.diag(trk.mz)[None, None]
    inv = np.linalg.inv(dyn)[:, :, :2, :2] * (2.0 / trk.length_m)  # (nb, n_m, 2, 2)
    # wheel order: (w, side) -> index 2w + side
    alpha = np.einsum("ia,ka,jars->jirks", phi, phi, inv)  # (nb, n_ws, 2, n_ws, 2)
    return alpha.reshape(omega.size, 2 * n_ws, 2 * n_ws)


def _contact_rows(model: CoupledModel):
    """Kinematic rows of every wheel (index 2w + side) on the vehicle DOFs
    (:func:`solver.contact.contact_rows`, the kernel's contact kinematics): Tz the contact
    point's vertical position z_w + s b phi_w, Yc its lateral one y_w - r0 phi_w, Xs the
    longitudinal slip displacement r0 beta - s b psi, Psi the yaw psi_w; sides the sign s."""
    vm = model.vehicle
    return contact_rows(vm.wheelset_dof, vm.n_dof, model.params.track.half_contact_distance_m,
                        model.params.vehicle.wheel_radius_m)


def frequency_response(model: CoupledModel, speed_m_s: float, omega: np.ndarray) -> np.ndarray:
    """H[j, out, in]: outputs per unit wheel input at omega[j].

    Inputs: vertical eta_z of every wheel (2 n_ws), then lateral eta_y (2 n_ws). Outputs: body
    acceleration above the front bogie and at the centre (car 0), then dP of every wheel, then
    dQ of every wheel.
    """
    p = model.params
    vm = model.vehicle
    n = vm.n_dof
    cp = p.contact
    r0 = p.vehicle.wheel_radius_m
    lam = cp.conicity
    tanl = np.tan(lam)
    Tz, Yc, Xs, Psi, s = _contact_rows(model)
    nw = Tz.shape[0]
    P0 = model.static_wheel_load_N.reshape(-1)
    kH = hertz_stiffness(P0, model.hertz_G)  # 3/2 P0^(1/3) / G
    nb = omega.size
    alpha = track_receptance(model, omega)
    kc = np.linalg.solve(np.eye(nw)[None] + kH[None, :, None] * alpha,
                         np.broadcast_to(np.diag(kH), (nb, nw, nw)))  # dP = kc (Tz x - eta_z)
    iw = 1j * omega[:, None, None]
    v = speed_m_s
    f11 = cp.kalker_f11_N
    f22 = cp.kalker_f22_N
    f23 = cp.kalker_f23_Nm
    # creep forces, linear in x (per wheel rows) and in eta_y
    # dFx = -f11 [ -s lam/r0 (Yc x - eta_y) + (i w / v) Xs x ]
    # dFy = -f22 [ (i w / v)(Yc x - eta_y) - Psi x ] + f23 (i w / v) Psi x
    Fx_x = -f11 * (-(s * lam / r0)[None, :, None] * Yc[None] + iw / v * Xs[None])
    Fx_e = -f11 * (s * lam / r0)[None, :, None] * np.eye(nw)[None] * np.ones((nb, 1, 1))
    Fy_x = -f22 * (iw / v * Yc[None] - Psi[None]) + f23 * iw / v * Psi[None]
    Fy_e = f22 * iw / v * np.eye(nw)[None]
    P_x = kc @ Tz[None]
    P_e = -kc
    Q_x = Fy_x - (s * tanl)[None, :, None] * P_x
    Q_ez = -(s * tanl)[None, :, None] * P_e
    Q_ey = Fy_e
    # generalised forces: y <- Q, z <- -P, roll <- -r0 Q - s b P, yaw <- -s b Fx, spin <- r0 Fx
    gQ = Yc.T          # (n, nw)
    gP = -Tz.T
    gF = Xs.T
    A_x = gQ[None] @ Q_x + gP[None] @ P_x + gF[None] @ Fx_x            # (nb, n, n)
    B_ez = gQ[None] @ Q_ez + gP[None] @ P_e                              # (nb, n, nw)
    B_ey = gQ[None] @ Q_ey + gF[None] @ Fx_e
    dyn = (-omega[:, None, None] ** 2 * np.diag(vm.mass)[None] + iw * vm.damping[None]
           + vm.stiffness[None] - A_x)
    rhs = np.concatenate([B_ez, B_ey], axis=2)                           # (nb, n, 2 nw)
    ok = omega > 0
    X = np.zeros((nb, n, 2 * nw), complex)
    X[ok] = np.linalg.solve(dyn[ok], rhs[ok])
    d2 = p.vehicle.half_bogie_distance_m
    w2 = -(omega ** 2)[:, None]
    acc_front = w2 * (X[:, BODY + Z, :] - d2 * X[:, BODY + PITCH, :])
    acc_centre = w2 * X[:, BODY + Z, :]
    dP = P_x @ X + np.concatenate([P_e, np.zeros((nb, nw, nw))], axis=2)
    dQ = Q_x @ X + np.concatenate([Q_ez, Q_ey], axis=2)
    H = np.concatenate([acc_front[:, None], acc_centre[:, None], dP, dQ], axis=1)
    H[~ok] = 0.0
    return H


@jit_fast
def _apply_response(H: np.ndarray, U: np.ndarray, a: np.ndarray, b: np.ndarray, f0: np.ndarray,
                    f1: np.ndarray, Y: np.ndarray):
    """Y[s, o, j] = sum_c H[j-th bin] (U[s, c, j] - a[s, c] f0[j] - b[s, c] f1[j]).

    U is the rfft of the raw profiles; subtracting a f0 + b f1 refers them to the chord
    between their end values. H (4, n_out, nk), U (ns, 4, >= nk), Y (ns, n_out, nk).
    """
    nk = H.shape[2]
    for s in range(U.shape[0]):
        for c in range(4):
            ac = a[s, c]
            bc = b[s, c]
            for j in range(nk):
                U[s, c, j] = U[s, c, j] - ac * f0[j] - bc * f1[j]
        for o in range(H.shape[1]):
            for j in range(nk):
                Y[s, o, j] = (H[0, o, j] * U[s, 0, j] + H[1, o, j] * U[s, 1, j]
                              + H[2, o, j] * U[s, 2, j] + H[3, o, j] * U[s, 3, j])


@jit_fast
def _reduce_one(y: np.ndarray, s: int, j0: int, j1: int, P0: np.ndarray, Q0: np.ndarray, n_wheel: int, min_load: float):
    """(max |acc front|, max |acc centre|, max -dP/P0, max |Q|/max(P, min_load)) of row s of
    y (ns, 2 + 2 n_wheel, n) over the samples j0 <= j < j1, each refined by a parabola
    through the extreme sample and its neighbours when it lies inside the range (histories
    are sampled at ~2 f_max)."""
    acc_f = _peak_of(y, s, 0, 0.0, 1.0, True, j0, j1)
    acc_c = _peak_of(y, s, 1, 0.0, 1.0, True, j0, j1)
    best_u = -1e300
    best_q = 0.0
    for w in range(n_wheel):
        u = _peak_of(y, s, 2 + w, 0.0, -1.0 / P0[w], False, j0, j1)
        if u > best_u:
            best_u = u
        i_best = j0
        v_best = -1.0
        for j in range(j0, j1):
            v = _qp(y, s, w, n_wheel, j, P0, Q0, min_load)
            if v > v_best:
                v_best = v
                i_best = j
        if j0 < i_best < j1 - 1:
            v_best = _vertex(_qp(y, s, w, n_wheel, i_best - 1, P0, Q0, min_load), v_best,
                             _qp(y, s, w, n_wheel, i_best + 1, P0, Q0, min_load))
        if v_best > best_q:
            best_q = v_best
    return acc_f, acc_c, best_u, best_q


@jit_fast
def _reduce_peaks(y: np.ndarray, P0: np.ndarray, Q0: np.ndarray, n_wheel: int, j0: int, j1: int,
                  acc_f: np.ndarray, acc_c: np.ndarray, unload: np.ndarray, qp: np.ndarray,
                  min_load: float):
    """Peaks (:func:`_reduce_one`) of every row of y over the samples j0 <= j < j1."""
    for s in range(y.shape[0]):
        acc_f[s], acc_c[s], unload[s], qp[s] = _reduce_one(y, s, j0, j1, P0, Q0, n_wheel, min_load)


@jit_fast
def _reduce_peaks_ranges(y: np.ndarray, P0: np.ndarray, Q0: np.ndarray, n_wheel: int,
                         rows: np.ndarray, j0s: np.ndarray, j1s: np.ndarray, out: np.ndarray,
                         acc_f: np.ndarray, acc_c: np.ndarray, unload: np.ndarray, qp: np.ndarray,
                         min_load: float):
    """:func:`_reduce_peaks` for several judged ranges per row: range r is samples
    j0s[r] <= j < j1s[r] of row rows[r] of y; its peaks go to entry out[r] of the
    (preallocated) outputs."""
    for r in range(rows.shape[0]):
        o = out[r]
        acc_f[o], acc_c[o], unload[o], qp[o] = _reduce_one(y, rows[r], j0s[r], j1s[r], P0, Q0,
                                                           n_wheel, min_load)


@jit_fast
def _qp(y: np.ndarray, s: int, w: int, n_wheel: int, j: int, P0: np.ndarray, Q0: np.ndarray, min_load: float):
    """|Q| / max(P, min_load) of wheel w at sample j."""
    p = P0[w] + y[s, 2 + w, j]
    if p < min_load:
        p = min_load
    return abs(Q0[w] + y[s, 2 + n_wheel + w, j]) / p


@jit_fast
def _vertex(y0: float, y1: float, y2: float):
    """Vertex value of the parabola through three equally spaced samples (y1 the largest)."""
    den = y0 - 2.0 * y1 + y2
    if den >= 0.0:
        return y1
    return y1 - 0.125 * (y0 - y2) * (y0 - y2) / den


@jit_fast
def _peak_of(y: np.ndarray, s: int, ch: int, offset: float, scale: float, absolute: bool, j0: int, j1: int):
    """max over j0 <= j < j1 of (offset + scale y[s, ch, j]) or of its absolute value,
    parabola-refined when the extreme sample is inside the range."""
    i = j0
    best = -1e300
    for j in range(j0, j1):
        v = offset + scale * y[s, ch, j]
        if absolute:
            v = abs(v)
        if v > best:
            best = v
            i = j
    if i == j0 or i == j1 - 1:
        return best
    v0 = offset + scale * y[s, ch, i - 1]
    v2 = offset + scale * y[s, ch, i + 1]
    if absolute:
        v0 = abs(v0)
        v2 = abs(v2)
    return _vertex(v0, best, v2)


def judged_range(judge_from_m: float | None, judge_to_m: float | None,
                 length_m: float) -> tuple[float, float]:
    """Checked judged range of front-wheelset distance past the first profile sample (m).

    None = the profile's end (0 or ``length_m``); must be 0 <= judge_from_m < judge_to_m <=
    length_m, where length_m = (n_x - 1) dx is the profile length.
    """
    lo = 0.0 if judge_from_m is None else check_range(
        "judge_from_m", judge_from_m, 0.0, length_m, high_inclusive=False)
    hi = length_m if judge_to_m is None else check_range(
        "judge_to_m", judge_to_m, lo, length_m, low_inclusive=False)
    return lo, hi


def check_grid_band(speed_kmh: float, dx_m: float, f_max_hz: float) -> None:
    """Raise ValueError unless a profile grid ``dx_m`` (m) carries the band the fast
    evaluator keeps at ``speed_kmh`` (km/h).

    A profile sampled every dx carries wavelengths down to 2 dx, i.e. frequencies up to its
    Nyquist frequency f_N = v / (2 dx) at speed v (m/s). The evaluator keeps f <= f_max
    (``FastEvaluator.f_max_hz``), and the model's excitation has no wavelength below
    lambda_min = :data:`EXCITATION_WAVELENGTH_MIN_M` (frequencies up to v / lambda_min).
    The grid is refused when

        f_N = v / (2 dx) < min(f_max, v / lambda_min)      (1e-9 relative slack)

    i.e. when it cuts the kept band inside the excitation's band: accepted for
    dx <= max(v / (2 f_max), lambda_min / 2), so any dx <= 0.5 m at every speed, a coarser
    one only where v / (2 dx) >= f_max. Measured (German low irregularity, 10-40 m troughs,
    profile decimated from 0.05 m): a 0.5 m grid is within 2 % of the fine one from 25 to
    110 km/h, a 1 m grid 12 % low on unloading at 80 km/h and a 2 m grid 19 %.
    """
    v = speed_kmh / 3.6
    f_nyq = v / (2.0 * dx_m)
    need = min(f_max_hz, v / EXCITATION_WAVELENGTH_MIN_M)
    if f_nyq < need * (1.0 - 1e-9):
        dx_max = max(v / (2.0 * f_max_hz), EXCITATION_WAVELENGTH_MIN_M / 2.0)
        raise ValueError(
            f"dx_m={dx_m!r} is out of range at speed_kmh={speed_kmh:g}: must be <= {dx_max:.4g} m "
            f"(the grid's Nyquist frequency v/(2 dx_m) = {f_nyq:.3g} Hz must reach min(f_max_hz "
            f"= {f_max_hz:g} Hz, v/{EXCITATION_WAVELENGTH_MIN_M:g} m = "
            f"{v / EXCITATION_WAVELENGTH_MIN_M:.3g} Hz), else the kept band is cut and the "
            "peaks come out low)")


def check_section_length(n_x: int, dx_m: float, span_m: float, name: str = "profiles") -> None:
    """Raise ValueError unless a section of ``n_x`` samples every ``dx_m`` is at least the
    car's wheel span ``span_m`` long: (n_x - 1) dx_m >= span_m (the rows of the input are
    sections; a shorter "section" is usually a transposed (n_x, n_sections) array)."""
    length = (n_x - 1) * dx_m
    if n_x < 2 or length < span_m * (1.0 - 1e-12):
        raise ValueError(
            f"{name} have n_x={n_x} samples every dx_m={dx_m:g} m: the section length "
            f"(n_x - 1) dx_m = {length:g} m is out of range: must be >= the car's wheel span "
            f"{span_m:g} m (rows are sections, columns samples along the track: is the array "
            "transposed, (n_x, n_sections)?)")


def judged_samples(judge_from_m: float, judge_to_m: float, spacing_m: float,
                   n: int) -> tuple[int, int]:
    """(j0, j1): samples j0 <= j < j1 of a history sampled every ``spacing_m`` of
    front-wheelset travel (sample j at X_j = j spacing_m) with X_j in [judge_from_m,
    judge_to_m] (slack 1e-9 sample); at least one: the first at or after judge_from_m."""
    eps = 1e-9
    j0 = min(max(int(np.ceil(judge_from_m / spacing_m - eps)), 0), n - 1)
    j1 = min(int(np.floor(judge_to_m / spacing_m + eps)) + 1, n)
    return j0, max(j1, j0 + 1)


@jit
def _judged_sample_ranges(lo: np.ndarray, hi: np.ndarray, spacing: float, n: int, j0s: np.ndarray,
                          j1s: np.ndarray):
    """:func:`judged_samples` for every range [lo[r], hi[r]] (the same arithmetic; no
    fastmath, so the sample indices equal the scalar function's)."""
    eps = 1e-9
    for r in range(lo.shape[0]):
        j0 = min(max(int(np.ceil(lo[r] / spacing - eps)), 0), n - 1)
        j1 = min(int(np.floor(hi[r] / spacing + eps)) + 1, n)
        j0s[r] = j0
        j1s[r] = max(j1, j0 + 1)


@jit
def _first_bad_range(ranges: np.ndarray, lengths: np.ndarray):
    """Index of the first row [lo, hi] of ``ranges`` that is not a judged range of
    :func:`judged_range` on lengths[row] (0 <= lo < lengths[row], lo < hi <= lengths[row];
    NaN fails), or -1."""
    for i in range(ranges.shape[0]):
        lo = ranges[i, 0]
        hi = ranges[i, 1]
        L = lengths[i]
        if not (lo >= 0.0 and lo < L and hi > lo and hi <= L):
            return i
    return -1


@dataclass
class CheckedRuns:
    """Checked input of ``evaluate_runs`` (:func:`checked_runs`)."""

    speeds_kmh: np.ndarray           # (n_runs,)
    dx_m: float
    profiles_m: list[np.ndarray]     # run r: (4, n_x_r) float64
    ranges_m: np.ndarray             # (sum k_r, 2): the runs' judged ranges one after another
    counts: list[int]                # k_r
    offsets: np.ndarray              # (n_runs + 1,): run r's ranges: rows offsets[r]:offsets[r + 1]

    def ranges_of(self, r: int) -> np.ndarray:
        return self.ranges_m[self.offsets[r]:self.offsets[r + 1]]


def checked_runs(speeds_kmh: list, dx_m: float, profiles_m: list, judge_ranges_m: list, *,
                 min_length_m: float = 0.0,
                 speed_range_kmh: tuple[float, float] = (5.0, 400.0),
                 check_finite: bool = True) -> CheckedRuns:
    """Check the input of ``evaluate_runs`` (both evaluators); raise ValueError naming the
    argument (and the run / range index), its value or shape and what is allowed.

    Run r: ``speeds_kmh[r]`` in ``speed_range_kmh``; ``profiles_m[r]`` (4, n_x_r), finite,
    n_x_r >= 2 and profile length L_r = (n_x_r - 1) dx_m >= ``min_length_m``;
    ``judge_ranges_m[r]`` (k_r, 2), k_r >= 1, every row [from, to] a judged range of
    :func:`judged_range` on L_r: 0 <= from < to <= L_r. ``check_finite=False`` leaves the
    finiteness of the profiles to the caller (the fast evaluator checks its float32 copy).
    """
    dx_m = check_range("dx_m", dx_m, 1e-3, 2.0)
    if isinstance(profiles_m, np.ndarray) and profiles_m.ndim != 3:
        raise ValueError(f"profiles_m has shape {profiles_m.shape}: must be a sequence of "
                         "(4, n_x) arrays, one per run")
    try:
        profiles = list(profiles_m)
    except TypeError:
        raise ValueError(f"profiles_m={profiles_m!r} is out of range: must be a sequence of "
                         "(4, n_x) arrays, one per run") from None
    try:
        ranges_in = list(judge_ranges_m)
    except TypeError:
        raise ValueError(f"judge_ranges_m={judge_ranges_m!r} is out of range: must be a "
                         "sequence of (k, 2) arrays, one per run") from None
    try:
        speeds = np.asarray(speeds_kmh, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"speeds_kmh={speeds_kmh!r} is out of range: must be a sequence of "
                         "numbers (km/h), one per run") from None
    n_runs = len(profiles)
    if speeds.size != n_runs:
        raise ValueError(f"speeds_kmh has {speeds.size} entries: must have one per run of "
                         f"profiles_m ({n_runs})")
    if len(ranges_in) != n_runs:
        raise ValueError(f"judge_ranges_m has {len(ranges_in)} entries: must have one per run "
                         f"of profiles_m ({n_runs})")
    v_lo, v_hi = speed_range_kmh
    bad = ~((speeds >= v_lo) & (speeds <= v_hi))  # NaN is bad too
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        check_range(f"speeds_kmh[{r}]", float(speeds[r]), v_lo, v_hi)
    out_p: list[np.ndarray] = []
    out_r: list[np.ndarray] = []
    lengths = np.empty(n_runs)
    for r in range(n_runs):
        try:
            u = np.asarray(profiles[r], dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"profiles_m[{r}] could not be converted to a float array: must "
                             "be (4, n_x)") from None
        if u.ndim != 2 or u.shape[0] != 4 or u.shape[1] < 2:
            raise ValueError(f"profiles_m[{r}] has shape {u.shape}: must be (4, n_x) with n_x >= "
                             "2 (vertical left, vertical right, lateral left, lateral right)")
        if check_finite and not np.isfinite(u.sum()) and not np.all(np.isfinite(u)):
            raise ValueError(f"profiles_m[{r}] contains non-finite values: must be finite")
        length = (u.shape[1] - 1) * dx_m
        if length < min_length_m:
            raise ValueError(f"profiles_m[{r}] has profile length (n_x - 1) dx_m = {length:g} m "
                             f"(n_x={u.shape[1]}): must be >= the car's wheel span "
                             f"{min_length_m:g} m")
        try:
            jr = np.asarray(ranges_in[r], dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"judge_ranges_m[{r}]={ranges_in[r]!r} could not be converted to a "
                             "float array: must be (k, 2) rows [from, to] (m)") from None
        if jr.ndim != 2 or jr.shape[1] != 2 or jr.shape[0] < 1:
            raise ValueError(f"judge_ranges_m[{r}] has shape {jr.shape}: must be (k, 2) with "
                             "k >= 1 rows [from, to] (m of front-wheelset travel past the "
                             "run's first sample)")
        out_p.append(u)
        out_r.append(jr)
        lengths[r] = length
    counts = [jr.shape[0] for jr in out_r]
    offsets = np.zeros(n_runs + 1, np.int64)
    np.cumsum(counts, out=offsets[1:])
    ranges = np.concatenate(out_r) if n_runs else np.zeros((0, 2))
    L = np.repeat(lengths, counts)
    i = int(_first_bad_range(ranges, L))
    if i >= 0:
        lo, hi = float(ranges[i, 0]), float(ranges[i, 1])
        r = int(np.searchsorted(offsets, i, side="right") - 1)
        try:
            judged_range(lo, hi, float(L[i]))
        except ValueError as e:
            raise ValueError(f"judge_ranges_m[{r}][{i - offsets[r]}] = [{lo!r}, {hi!r}] "
                             f"(profile length {L[i]:g} m): {e}") from None
        raise AssertionError("unreachable: judged_range accepted a range the check refused")
    return CheckedRuns(speeds, dx_m, out_p, ranges, counts, offsets)


def split_runs(offsets: np.ndarray, acc_f: np.ndarray, acc_c: np.ndarray, unload: np.ndarray,
               qp: np.ndarray, contact_lost: np.ndarray) -> list[FastResult]:
    """One :class:`FastResult` per run from flat arrays over all ranges (run r: entries
    offsets[r]:offsets[r + 1])."""
    return [FastResult(acc_f[a:b], acc_c[a:b], unload[a:b], qp[a:b], contact_lost[a:b])
            for a, b in zip(offsets[:-1].tolist(), offsets[1:].tolist())]

def _section_rows(name: str, value: np.ndarray) -> np.ndarray:
    """``value`` as a 2-D float array (n_sections, n_x), or ValueError naming ``name``."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} could not be converted to a float array: must be 2-D "
                         "(n_sections, n_x)") from None
    if a.ndim != 2:
        raise ValueError(f"{name} has shape {a.shape}: must be 2-D (n_sections, n_x), one row "
                         "per section (one section: profile[None, :])")
    return a


def checked_rows(speeds_kmh: list | np.ndarray, profiles_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(speeds (ns,), profiles (ns, 4, n_x)) of an ``evaluate_rows`` call, shapes checked."""
    u = np.asarray(profiles_m)
    if u.ndim != 3 or u.shape[1] != 4:
        raise ValueError(f"profiles_m has shape {u.shape}: must be (n_sections, 4, n_x) "
                         "(vertical left, vertical right, lateral left, lateral right)")
    speeds = np.asarray(speeds_kmh, float).reshape(-1)
    if speeds.size != u.shape[0]:
        raise ValueError(f"speeds_kmh has {speeds.size} entries: must have one per row "
                         f"of profiles_m ({u.shape[0]})")
    return speeds, u


def _instance_lru_cache(maxsize: int):
    """``functools.lru_cache`` for a method with one cache per instance (in the instance's
    ``_method_caches``, dropped when pickled): an lru_cache on the class would keep every
    instance it has seen alive through its keys and share one size bound among them."""
    def decorate(method: Callable[..., Any]):
        name = method.__name__

        @functools.wraps(method)
        def cached(self: Any, *args: Any, **kwargs: Any) -> Any:
            caches = self.__dict__.setdefault("_method_caches", {})
            cache = caches.get(name)
            if cache is None:
                cache = caches[name] = functools.lru_cache(maxsize=maxsize)(functools.partial(method, self))
            return cache(*args, **kwargs)

        return cached

    return decorate


class FastEvaluator:
    """Peaks of car-body acceleration, unloading and Q/P for many sections at once.

    Parameters
    ----------
    params : model parameters (the same as the full solver's).
    f_max_hz : highest frequency kept (default 25 Hz: the 20 Hz zero-phase low-pass of the
        indices leaves 14 % there, 3.8 % at 30 Hz; on the validation grids of
        ``tests/test_fast.py`` 25, 30 and 40 Hz all agree with the full solver well inside the
        tolerance, 25 Hz is the cheapest); the output histories are sampled at ~2 f_max and
        their peaks refined by a parabola.
    settle_s : zero padding after the profile, as time the car body gets to settle (the FFT is
        circular), plus the wheel span (default 2.0 s: the body bounce, damping ratio ~0.2,
        decays to ~10 % of its peak, and what wraps round lands on the quiet lead-in).
    """

    def __init__(self, params: ModelParams | None = None, f_max_hz: float = 25.0,
                 settle_s: float = 2.0) -> None:
        self.params = params or ModelParams()
        self.f_max_hz = check_range("f_max_hz", f_max_hz, 25.0, 500.0)
        self.settle_s = check_range("settle_s", settle_s, 0.0, 60.0)
        self.model = build_model(self.params)
        P0 = self.model.static_wheel_load_N.reshape(-1)
        s = np.tile([-1.0, 1.0], P0.size // 2)
        cp = self.params.contact
        self._P0 = P0
        self._Q0 = -cp.kalker_f23_Nm * s * cp.conicity / self.params.vehicle.wheel_radius_m \
            - s * P0 * np.tan(cp.conicity)
        self._span = float(-self.model.wheelset_x_m.min())
        #: peak unloading above which contact is lost (the full solver's definition,
        #: :func:`solver.indices.contact_loss_unloading`; the smallest over the wheels, whose
        #: static loads differ by < 1e-4)
        self.contact_loss_unloading = float(np.min(ix.contact_loss_unloading(P0)))

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("_method_caches", None)  # the per-instance caches are rebuilt on use
        return state

    @property
    def wheel_span_m(self) -> float:
        """Distance from the front to the rear wheelset (m): the shortest section accepted."""
        return self._span

    def _contact_lost(self, unload: np.ndarray) -> np.ndarray:
        """Contact-loss flags of peak unloadings (:func:`solver.indices.contact_lost` on
        P0 (1 - unloading))."""
        return unload > self.contact_loss_unloading

    def check_grid(self, speed_kmh: float, dx_m: float) -> None:
        """:func:`check_grid_band` with this evaluator's f_max."""
        check_grid_band(speed_kmh, dx_m, self.f_max_hz)

    def n_fft(self, n_x: int, dx_m: float, speed_kmh: float) -> int:
        """FFT length on the input grid: profile + wheel span + settle distance."""
        pad = self._span + self.settle_s * speed_kmh / 3.6
        return sfft.next_fast_len(n_x + int(np.ceil(pad / dx_m)), real=True)

    @_instance_lru_cache(maxsize=128)
    def _response(self, speed_key: float, n: int, dx_m: float) -> np.ndarray:
        """Folded, filtered response H_eff (4, n_out, n_kept) (complex64) for bins up to f_max."""
        v = speed_key / 3.6
        k = 2 * np.pi * sfft.rfftfreq(n, dx_m)
        omega = v * k
        k = k[omega <= 2 * np.pi * self.f_max_hz]
        omega = omega[: k.size]
        H = frequency_response(self.model, v, omega)  # (nb, out, 4 n_ws) vertical then lateral
        xw = self.model.wheelset_x_m
        n_ws = xw.size
        phase = np.exp(1j * k[:, None] * xw[None, :])  # (nb, n_ws)
        nw = 2 * n_ws
        Heff = np.zeros((k.size, H.shape[1], 4), complex)
        for side in range(2):
            cols_v = 2 * np.arange(n_ws) + side
            Heff[:, :, side] = np.einsum("jow,jw->jo", H[:, :, cols_v], phase)
            Heff[:, :, 2 + side] = np.einsum("jow,jw->jo", H[:, :, nw + cols_v], phase)
        f = omega / (2 * np.pi)
        # the indices' zero-phase low-pass (solver.indices.lowpass_gain, FILTER_ORDER): car
        # body channels at CAR_BODY_FILTER_HZ, wheel forces at WHEEL_FORCE_FILTER_HZ
        Heff[:, :2, :] *= ix.lowpass_gain(f, ix.CAR_BODY_FILTER_HZ)[:, None, None]
        Heff[:, 2:, :] *= ix.lowpass_gain(f, ix.WHEEL_FORCE_FILTER_HZ)[:, None, None]
        return np.ascontiguousarray(np.transpose(Heff, (2, 1, 0))).astype(np.complex64)  # (4, n_out, nk)

    @_instance_lru_cache(maxsize=128)
    def _chord_spectra(self, n_x: int, n: int, nk: int) -> tuple[np.ndarray, np.ndarray]:
        """rfft of the end-chord basis: ones and a 0..1 ramp over the n_x profile samples."""
        t = np.linspace(0.0, 1.0, n_x)
        f0 = sfft.rfft(np.ones(n_x), n=n)[:nk]
        f1 = sfft.rfft(t, n=n)[:nk]
        return f0.astype(np.complex64), f1.astype(np.complex64)

    @_instance_lru_cache(maxsize=128)
    def _run_plan(self, speed_kmh: float, n_x: int, dx_m: float) -> tuple:
        """What :meth:`evaluate` derives from (speed, n_x, dx) before its FFTs: (n, H, f0, f1,
        n_out, scale, P0 / scale, Q0 / scale, min_load / scale), the same values."""
        n = self.n_fft(n_x, dx_m, speed_kmh)
        H = self._response(round(speed_kmh, 3), n, round(dx_m, 9))
        nk = H.shape[2]
        f0, f1 = self._chord_spectra(n_x, n, nk)
        n_out = sfft.next_fast_len(2 * (nk - 1), real=True)
        scale = n_out / n
        return (n, H, f0, f1, n_out, scale, self._P0 / scale, self._Q0 / scale,
                ix.DEFAULT_MIN_LOAD_N / scale)

    def evaluate(self, speed_kmh: float, *, dx_m: float, vertical_left_m: np.ndarray,
                 vertical_right_m: np.ndarray, lateral_left_m: np.ndarray | None = None,
                 lateral_right_m: np.ndarray | None = None,
                 judge_from_m: float | None = None,
                 judge_to_m: float | None = None) -> FastResult:
        """Evaluate sections given as arrays (n_sections, n_x) sampled every ``dx_m``.

        Every argument after ``speed_kmh`` is keyword-only. Row i of each array is section
        i's rail profile (m, vertical positive downward, lateral positive to the right) along
        the track, in the direction of travel (lateral None = zero).

        Refused with a ValueError naming the argument, its value and the allowed range:
        ``speed_kmh`` outside 5-400 km/h, ``dx_m`` outside 1e-3-2 m or too coarse for the
        kept band at this speed (:func:`check_grid_band`), arrays that are not 2-D
        (n_sections, n_x) (one section: ``profile[None, :]``) or differ in shape, non-finite
        values, and sections shorter than the car's wheel span (n_x - 1) dx_m <
        :attr:`wheel_span_m` (a transposed (n_x, n_sections) array ends here).

        ``judge_from_m``, ``judge_to_m``: take the peaks only over output samples with the
        front wheelset between these distances X past the first profile sample (0 <= from <
        to <= (n_x - 1) dx_m; None = the profile's ends; both None = the whole record,
        including the run-out after the profile, as before). Output sample j of the
        band-limited history (n_out samples over the FFT period of n input samples) has the
        front wheelset at X_j = j dx_m n / n_out (:meth:`histories`).
        """
        speed_kmh, dx_m, u = self._checked(speed_kmh, dx_m, vertical_left_m, vertical_right_m,
                                           lateral_left_m, lateral_right_m)
        n_x = u.shape[2]
        whole = judge_from_m is None and judge_to_m is None
        if not whole:
            lo, hi = judged_range(judge_from_m, judge_to_m, (n_x - 1) * dx_m)
        y, n = self._histories(speed_kmh, dx_m, u)
        n_out = y.shape[2]
        ns = u.shape[0]
        acc_f, acc_c, unload, qp = (np.empty(ns) for _ in range(4))
        scale = n_out / n
        j0, j1 = (0, n_out) if whole else judged_samples(lo, hi, dx_m * n / n_out, n_out)
        _reduce_peaks(y, self._P0 / scale, self._Q0 / scale, self._P0.size, j0, j1, acc_f,
                      acc_c, unload, qp, ix.DEFAULT_MIN_LOAD_N / scale)
        acc_f *= scale
        acc_c *= scale
        return FastResult(car_body_acc_front=acc_f, car_body_acc_centre=acc_c,
                          wheel_unloading=unload, derailment_coefficient=qp,
                          contact_lost=self._contact_lost(unload))

    def evaluate_rows(self, speeds_kmh: list | np.ndarray, dx_m: float, profiles_m: np.ndarray, *,
                      judge_from_m: float | None = None,
                      judge_to_m: float | None = None) -> FastResult:
        """Rows at their own speeds: ``profiles_m`` (n_sections, 4, n_x), per row the vertical
        left, vertical right, lateral left and lateral right rail profile (m), row i run at
        ``speeds_kmh[i]``; otherwise as :meth:`evaluate`.

        One forward FFT serves every speed: the FFT length is the one :meth:`evaluate` uses
        at the highest speed of the call (more settle padding for the slower rows, which
        changes nothing but the bin spacing), and the rows of each speed get that speed's
        response. Rows that all share one speed give exactly :meth:`evaluate`'s result.
        """
        dx_m = check_range("dx_m", dx_m, 1e-3, 2.0)
        speeds, u = checked_rows(speeds_kmh, profiles_m)
        if u.shape[0] == 0:
            e = np.zeros(0)
            return FastResult(e, e, e, e, np.zeros(0, bool))
        for v in np.unique(speeds):
            check_range("speed_kmh", float(v), 5.0, 400.0)
            self.check_grid(float(v), dx_m)
        if u.shape[2] < 2:
            raise ValueError(f"profiles have n_x={u.shape[2]} samples: need >= 2")
        check_section_length(u.shape[2], dx_m, self._span, "profiles_m rows")
        u = np.ascontiguousarray(u, dtype=np.float32)
        if not np.all(np.isfinite(u)):
            raise ValueError("profiles contain non-finite values")
        n_x = u.shape[2]
        whole = judge_from_m is None and judge_to_m is None
        if not whole:
            lo, hi = judged_range(judge_from_m, judge_to_m, (n_x - 1) * dx_m)
        n = self.n_fft(n_x, dx_m, float(speeds.max()))
        a = np.ascontiguousarray(u[..., 0])
        b = np.ascontiguousarray(u[..., -1]) - a
        U = sfft.rfft(u, n=n, axis=2)
        ns = u.shape[0]
        acc_f, acc_c, unload, qp = (np.empty(ns) for _ in range(4))
        for v in np.unique(speeds):
            rows = np.flatnonzero(speeds == v)
            H = self._response(round(float(v), 3), n, round(dx_m, 9))
            nk = H.shape[2]
            f0, f1 = self._chord_spectra(n_x, n, nk)
            Ur = U[rows] if rows.size < ns else U
            Y = np.empty((rows.size, H.shape[1], nk), np.complex64)
            _apply_response(H, Ur, a[rows], b[rows], f0, f1, Y)
            n_out = sfft.next_fast_len(2 * (nk - 1), real=True)
            y = sfft.irfft(Y, n=n_out, axis=2)
            scale = n_out / n
            j0, j1 = (0, n_out) if whole else judged_samples(lo, hi, dx_m * n / n_out, n_out)
            r = tuple(np.empty(rows.size) for _ in range(4))
            _reduce_peaks(y, self._P0 / scale, self._Q0 / scale, self._P0.size, j0, j1, *r,
                          ix.DEFAULT_MIN_LOAD_N / scale)
            acc_f[rows] = r[0] * scale
            acc_c[rows] = r[1] * scale
            unload[rows] = r[2]
            qp[rows] = r[3]
        return FastResult(car_body_acc_front=acc_f, car_body_acc_centre=acc_c,
                          wheel_unloading=unload, derailment_coefficient=qp,
                          contact_lost=self._contact_lost(unload))

    def evaluate_runs(self, speeds_kmh: list, dx_m: float, profiles_m: list, judge_ranges_m: list
                      ) -> list[FastResult]:
        """Runs of sections, each crossed in one pass at its own speed, judged per range.

        ``speeds_kmh`` (n_runs,): run r's speed; ``profiles_m[r]`` (4, n_x_r): its vertical
        left, vertical right, lateral left and lateral right rail profile (m) every ``dx_m``,
        referred to the chord between its end values as in :meth:`evaluate`;
        ``judge_ranges_m[r]`` (k_r, 2): rows [from, to] of front-wheelset distance past the
        run's first sample, each as ``judge_from_m``, ``judge_to_m`` of :meth:`evaluate`
        (0 <= from < to <= (n_x_r - 1) dx_m). Returns one :class:`FastResult` per run with
        arrays of length k_r, entry i = the peaks over range i.

        Typical use: adjacent sections at one speed in one window [first start - lead, last
        end + trail] with one range per section. Runs with equal (speed, n_x) share one rfft
        and one irfft; each run has :meth:`evaluate`'s FFT length for its n_x and speed, so a
        run with one range gives exactly :meth:`evaluate`'s result for that row and range
        (and :meth:`evaluate_rows`' when the FFT length is the same, i.e. the row's speed is
        the highest of that call).
        """
        c = checked_runs(speeds_kmh, dx_m, profiles_m, judge_ranges_m, min_length_m=self._span,
                         check_finite=False)
        n_runs = len(c.profiles_m)
        if n_runs == 0:
            return []
        for v in np.unique(c.speeds_kmh):
            self.check_grid(float(v), c.dx_m)
        dx_m = c.dx_m
        off = c.offsets
        n_tot = int(off[-1])
        acc_f, acc_c, unload, qp, scales = (np.empty(n_tot) for _ in range(5))
        groups: dict[tuple[float, int], list[int]] = {}
        for r, u in enumerate(c.profiles_m):
            groups.setdefault((float(c.speeds_kmh[r]), u.shape[1]), []).append(r)
        n_wheel = self._P0.size
        for (v, n_x), members in groups.items():
            g = len(members)
            if g == 1:
                r = members[0]
                u = c.profiles_m[r][None].astype(np.float32)                 # (1, 4, n_x)
                idx = np.arange(off[r], off[r + 1])
                rows = np.zeros(idx.size, np.int64)
            else:
                u = np.array([c.profiles_m[r] for r in members], dtype=np.float32)
                idx = np.concatenate([np.arange(off[r], off[r + 1]) for r in members])
                rows = np.repeat(np.arange(g, dtype=np.int64), [c.counts[r] for r in members])
            if not np.isfinite(u.sum()) and not np.all(np.isfinite(u)):
                r = next(m for i, m in enumerate(members) if not np.all(np.isfinite(u[i])))
                raise ValueError(f"profiles_m[{r}] contains non-finite values (in float32): "
                                 "must be finite")
            n, H, f0, f1, n_out, scale, P0s, Q0s, min_s = self._run_plan(v, n_x, dx_m)
            a = np.ascontiguousarray(u[..., 0])
            b = np.ascontiguousarray(u[..., -1]) - a
            U = sfft.rfft(u, n=n, axis=2)
            Y = np.empty((g, H.shape[1], H.shape[2]), np.complex64)
            _apply_response(H, U, a, b, f0, f1, Y)
            y = sfft.irfft(Y, n=n_out, axis=2)
            jr = c.ranges_m[idx]
            j0s = np.empty(idx.size, np.int64)
            j1s = np.empty(idx.size, np.int64)
            _judged_sample_ranges(jr[:, 0], jr[:, 1], dx_m * n / n_out, n_out, j0s, j1s)
            _reduce_peaks_ranges(y, P0s, Q0s, n_wheel, rows, j0s, j1s, idx, acc_f, acc_c,
                                 unload, qp, min_s)
            scales[idx] = scale
        acc_f *= scales
        acc_c *= scales
        return split_runs(off, acc_f, acc_c, unload, qp, self._contact_lost(unload))

    def histories(self, speed_kmh: float, *, dx_m: float, vertical_left_m: np.ndarray,
                  vertical_right_m: np.ndarray, lateral_left_m: np.ndarray | None = None,
                  lateral_right_m: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(X_m, y): the filtered output histories that :meth:`evaluate` reduces to peaks
        (the same keyword-only arguments and checks).

        X_m (n_out,): front-wheelset distance past the first profile sample,
        X_j = j dx_m n / n_out over the FFT period n dx_m (circular: X_j - n dx_m for the
        last samples, where the rear wheelsets are still before the profile's start).
        y (ns, 2 + 4 n_ws, n_out), SI units, 20 Hz low-passed: body acceleration above the
        front bogie and at the centre, then the dynamic wheel load dP of every wheel (index
        2 w + side, side 0 = left), then its lateral force dQ (static P0, Q0 not included).
        """
        speed_kmh, dx_m, u = self._checked(speed_kmh, dx_m, vertical_left_m, vertical_right_m,
                                           lateral_left_m, lateral_right_m)
        y, n = self._histories(speed_kmh, dx_m, u)
        n_out = y.shape[2]
        return np.arange(n_out) * (dx_m * n / n_out), y.astype(float) * (n_out / n)

    def _checked(self, speed_kmh: float, dx_m: float, vertical_left_m: np.ndarray,
                 vertical_right_m: np.ndarray, lateral_left_m: np.ndarray | None,
                 lateral_right_m: np.ndarray | None) -> tuple[float, float, np.ndarray]:
        """Checked speed, grid step and the profiles stacked as u (ns, 4, n_x) float32 (the
        checks of :meth:`evaluate`)."""
        speed_kmh = check_range("speed_kmh", speed_kmh, 5.0, 400.0)
        dx_m = check_range("dx_m", dx_m, 1e-3, 2.0)
        zl = _section_rows("vertical_left_m", vertical_left_m)
        zr = _section_rows("vertical_right_m", vertical_right_m)
        yl = np.zeros_like(zl) if lateral_left_m is None else _section_rows("lateral_left_m", lateral_left_m)
        yr = np.zeros_like(zl) if lateral_right_m is None else _section_rows("lateral_right_m", lateral_right_m)
        if not (zl.shape == zr.shape == yl.shape == yr.shape):
            raise ValueError(f"profile shapes differ: {zl.shape}, {zr.shape}, {yl.shape}, {yr.shape}")
        if zl.shape[1] < 2:
            raise ValueError(f"profiles have n_x={zl.shape[1]} samples: need >= 2")
        u = np.stack([zl, zr, yl, yr], axis=1).astype(np.float32)  # (ns, 4, n_x)
        if not np.all(np.isfinite(u)):
            raise ValueError("profiles contain non-finite values")
        check_section_length(zl.shape[1], dx_m, self._span)
        self.check_grid(speed_kmh, dx_m)
        return speed_kmh, dx_m, u

    def _histories(self, speed_kmh: float, dx_m: float, u: np.ndarray) -> tuple[np.ndarray, int]:
        """(y, n): raw output histories (ns, n_out_channels, n_out) float32, the irfft of the
        kept band on n_out samples (physical values = y n_out / n), and the FFT length n on
        the input grid."""
        n_x = u.shape[2]
        n = self.n_fft(n_x, dx_m, speed_kmh)
        H = self._response(round(speed_kmh, 3), n, round(dx_m, 9))
        nk = H.shape[2]
        f0, f1 = self._chord_spectra(n_x, n, nk)
        a = np.ascontiguousarray(u[..., 0])
        b = np.ascontiguousarray(u[..., -1]) - a
        U = sfft.rfft(u, n=n, axis=2)                                  # (ns, 4, n//2 + 1)
        Y = np.empty((u.shape[0], H.shape[1], nk), np.complex64)
        _apply_response(H, U, a, b, f0, f1, Y)                         # (ns, n_out, nk)
        n_out = sfft.next_fast_len(2 * (nk - 1), real=True)
        # irfft on the coarser grid of the kept band (scaled to the fine grid's amplitudes)
        return sfft.irfft(Y, n=n_out, axis=2), n  # amplitudes of the fine grid: x n_out / n


#: A channel's response to a common vertical input is taken as a real multiple of an earlier
#: channel's when they differ by at most this fraction of the channel's largest bin. On the
#: symmetric vehicle dP right = dP left exactly and dQ = -s tan(lambda) dP to 4-6e-7 (the
#: complex64 rounding of the two responses); anything else keeps its own channel.
COMMON_CHANNEL_RTOL = 2e-6


def common_channel_basis(Hv: np.ndarray, rtol: float = COMMON_CHANNEL_RTOL, *,
                         keep: np.ndarray | None = None
                         ) -> tuple[list[int], np.ndarray, np.ndarray]:
    """(basis, src, ratio) of the responses Hv (n_out, nk) to one input: output o is
    ratio[o] x channel basis[src[o]] of Hv, a real multiple within ``rtol`` of |Hv[o]|'s
    largest bin (:data:`COMMON_CHANNEL_RTOL`); channels that are no such multiple are basis
    channels themselves (ratio 1). Channels with ``keep[o]`` False are left out (src 0,
    ratio 0)."""
    H = np.asarray(Hv, np.complex128)
    basis: list[int] = []
    src = np.zeros(H.shape[0], np.int64)
    ratio = np.zeros(H.shape[0])
    for o in range(H.shape[0]):
        if keep is not None and not keep[o]:
            continue
        ho = H[o]
        peak = float(np.abs(ho).max()) if ho.size else 0.0
        for m, b in enumerate(basis):
            hb = H[b]
            d = float(np.vdot(hb, hb).real)
            r = float((np.vdot(hb, ho) / d).real) if d > 0.0 else 0.0
            if float(np.abs(ho - r * hb).max()) <= rtol * peak:
                src[o], ratio[o] = m, r
                break
        else:
            basis.append(o)
            src[o], ratio[o] = len(basis) - 1, 1.0
    return basis, src, ratio


@jit
def _level_scan(lev: np.ndarray, levels_kmh: np.ndarray, present: np.ndarray):
    """present[l] = level l occurs in lev; returns the level of the highest speed in lev, or
    -1 - r for the first entry r out of range (0 <= lev[r] < levels_kmh.size)."""
    L = levels_kmh.shape[0]
    present[:] = False
    top = 0
    for r in range(lev.shape[0]):
        l = lev[r]
        if l < 0 or l >= L:
            return -1 - r
        present[l] = True
        if levels_kmh[l] > levels_kmh[top] or not present[top]:
            top = l
    return top


@jit
def _need_fill(present: np.ndarray, have: np.ndarray):
    """The first level that occurs (present) whose fixed histories are not kept yet, or -1."""
    for l in range(present.shape[0]):
        if present[l] and not have[l]:
            return l
    return -1


@jit
def _cast_line(line: np.ndarray, first: int, step: int, n_x: int, buf: np.ndarray, a: np.ndarray, b: np.ndarray):
    """buf[r, :n_x] = float32(line[first + r step : first + r step + n_x]), a[r] = buf[r, 0],
    b[r] = buf[r, n_x - 1] - a[r] (float32, as :meth:`FastEvaluator.evaluate_rows`). Returns
    False if a value is not finite."""
    ok = True
    for r in range(buf.shape[0]):
        o = first + r * step
        for j in range(n_x):
            v = np.float32(line[o + j])
            buf[r, j] = v
            if not np.isfinite(v):
                ok = False
        a[r] = buf[r, 0]
        b[r] = buf[r, n_x - 1] - a[r]
    return ok


@jit
def _cast_rows(src: np.ndarray, n_x: int, buf: np.ndarray, a: np.ndarray, b: np.ndarray):
    """buf[r, :n_x] = float32(src[r, :n_x]); a[r] = buf[r, 0]; b[r] = buf[r, n_x - 1] - a[r]
    (float32, as :meth:`FastEvaluator.evaluate_rows`). Returns False if a value is not finite."""
    ok = True
    for r in range(buf.shape[0]):
        for j in range(n_x):
            v = np.float32(src[r, j])
            buf[r, j] = v
            if not np.isfinite(v):
                ok = False
        a[r] = buf[r, 0]
        b[r] = buf[r, n_x - 1] - a[r]
    return ok


@jit_fast
def _apply_common(Hb: np.ndarray, lev: np.ndarray, rows: np.ndarray, Uc: np.ndarray, a: np.ndarray,
                  b: np.ndarray, f0: np.ndarray, f1: np.ndarray, Yb: np.ndarray):
    """Yb[i, m, j] = Hb[lev[r], m, j] (Uc[r, j] - a[r] f0[j] - b[r] f1[j]), r = rows[i], j < nk:
    the basis responses to the common input of row r referred to its end chord (as
    :func:`_apply_response`). Hb (L, nb, nk), Uc (ns, >= nk), Yb (len(rows), nb, >= nk): the
    bins from nk on are left as they are (zero)."""
    nb = Hb.shape[1]
    nk = Hb.shape[2]
    u = np.empty(nk, Yb.dtype)
    for i in range(rows.shape[0]):
        r = rows[i]
        l = lev[r]
        ar = a[r]
        br = b[r]
        for j in range(nk):
            u[j] = Uc[r, j] - ar * f0[j] - br * f1[j]
        for m in range(nb):
            for j in range(nk):
                Yb[i, m, j] = Hb[l, m, j] * u[j]


@jit_fast
def _hist(yF: np.ndarray, l: int, r: int, o: int, yb: np.ndarray, i: int, m: int, j0: int, c: float, j: int):
    """Sample j of the judged history of output o (float64): fixed part + c x common part."""
    return np.float64(yF[l, r, o, j]) + c * np.float64(yb[i, m, j0 + j])


@jit_fast
def _qp_at(yF: np.ndarray, l: int, r: int, op: int, oq: int, yb: np.ndarray, i: int, mp: int,
           mq: int, j0: int, cp: float, cq: float, p0: float, q0: float, min_load: float, j: int):
    """|Q| / max(P, min_load) at judged sample j (float64), as :func:`_qp`."""
    p = p0 + _hist(yF, l, r, op, yb, i, mp, j0, cp, j)
    if p < min_load:
        p = min_load
    return abs(q0 + _hist(yF, l, r, oq, yb, i, mq, j0, cq, j)) / p


@jit_fast
def _max_first(t: np.ndarray, nj: int):
    """(max of t[:nj], index of its first occurrence), as the loop ``if t[j] > best`` of
    :func:`_peak_of` finds them, over eight independent lanes (first occurrence per lane,
    ties between lanes to the lowest index) so that the compares run in parallel."""
    m0 = m1 = m2 = m3 = m4 = m5 = m6 = m7 = -np.inf
    i0 = i1 = i2 = i3 = i4 = i5 = i6 = i7 = 0
    n8 = nj // 8 * 8
    for j in range(0, n8, 8):
        x = t[j]
        g = x > m0
        m0 = x if g else m0
        i0 = j if g else i0
        x = t[j + 1]
        g = x > m1
        m1 = x if g else m1
        i1 = j if g else i1
        x = t[j + 2]
        g = x > m2
        m2 = x if g else m2
        i2 = j if g else i2
        x = t[j + 3]
        g = x > m3
        m3 = x if g else m3
        i3 = j if g else i3
        x = t[j + 4]
        g = x > m4
        m4 = x if g else m4
        i4 = j if g else i4
        x = t[j + 5]
        g = x > m5
        m5 = x if g else m5
        i5 = j if g else i5
        x = t[j + 6]
        g = x > m6
        m6 = x if g else m6
        i6 = j if g else i6
        x = t[j + 7]
        g = x > m7
        m7 = x if g else m7
        i7 = j if g else i7
    best = m0
    idx = i0
    if m1 > best or (m1 == best and i1 + 1 < idx):
        best, idx = m1, i1 + 1
    if m2 > best or (m2 == best and i2 + 2 < idx):
        best, idx = m2, i2 + 2
    if m3 > best or (m3 == best and i3 + 3 < idx):
        best, idx = m3, i3 + 3
    if m4 > best or (m4 == best and i4 + 4 < idx):
        best, idx = m4, i4 + 4
    if m5 > best or (m5 == best and i5 + 5 < idx):
        best, idx = m5, i5 + 5
    if m6 > best or (m6 == best and i6 + 6 < idx):
        best, idx = m6, i6 + 6
    if m7 > best or (m7 == best and i7 + 7 < idx):
        best, idx = m7, i7 + 7
    for j in range(n8, nj):
        if t[j] > best:
            best = t[j]
            idx = j
    return best, idx




@njit(**PASS_JIT_OPTIONS)
def _abs_pass(f: np.ndarray, b: np.ndarray, c32: float, t: np.ndarray):
    """t[j] = |f[j] + c32 b[j]| (float32, as in :func:`_reduce_common`)."""
    for j in range(t.shape[0]):
        t[j] = abs(f[j] + c32 * b[j])


@njit(**PASS_JIT_OPTIONS)
def _wheel_pass(fp: np.ndarray, bp: np.ndarray, fq: np.ndarray, bq: np.ndarray, cp32: float,
                cq32: float, su32: float, p032: float, q032: float, ml32: float, t: np.ndarray,
                q: np.ndarray):
    """dP = fp[j] + cp32 bp[j], dQ = fq[j] + cq32 bq[j] (float32);
    t[j] = su32 dP (the unloading), q[j] = |q032 + dQ| / max(p032 + dP, ml32) (Q/P)."""
    for j in range(t.shape[0]):
        dp = fp[j] + cp32 * bp[j]
        dq = fq[j] + cq32 * bq[j]
        t[j] = su32 * dp
        q[j] = abs(q032 + dq) / max(p032 + dp, ml32)


@njit(**PASS_JIT_OPTIONS)
def _argmax_bits(ti: np.ndarray):
    """The index of the first maximum of the float32 values whose bits are ti (int32): the
    largest key (k << 32) | (2^32 - 1 - j), k the bits mapped to an int32 of the same order
    (k = b ^ ((b >> 31) & 0x7fffffff), -0 and +0 both 0), a vectorised integer max. Returns
    -1 if the value found is NaN (NaN is never a maximum of :func:`_max_first`)."""
    best = np.int64(-9223372036854775807) - np.int64(1)
    for j in range(ti.shape[0]):
        b = np.int64(ti[j])
        key = b ^ ((b >> 31) & 0x7FFFFFFF)
        if key == -1:
            key = 0
        v = (key << 32) | (0xFFFFFFFF - j)
        if v > best:
            best = v
    k = 0xFFFFFFFF - (best & 0xFFFFFFFF)
    if (ti[k] & 0x7FFFFFFF) > 0x7F800000:
        return -1
    return k


@jit_fast
def _first_max(t: np.ndarray, nj: int):
    """(index of the first maximum of t[:nj]): what :func:`_max_first` finds, by
    :func:`_argmax_bits` (t float32, C-contiguous); :func:`_max_first` itself if that finds
    NaN."""
    k = _argmax_bits(t[:nj].view(np.int32))
    if k < 0:
        return _max_first(t, nj)[1]
    return k


@jit_fast
def _reduce_common(yF: np.ndarray, lev: np.ndarray, rows: np.ndarray, yb: np.ndarray,
                   src: np.ndarray, ratio: np.ndarray, j0: int, P0: np.ndarray, Q0: np.ndarray,
                   n_wheel: int, min_load: float, centre: bool,
                   scale: float, t: np.ndarray, q: np.ndarray, acc_f: np.ndarray,
                   acc_c: np.ndarray, unload: np.ndarray, qp: np.ndarray):
    """Peaks of :func:`_reduce_one` of row r = rows[i] (acc x ``scale``), whose histories over
    the judged samples are yF[lev[r], r, o, :] (the fixed part's, kept from sample j0 on) +
    ratio[l, o] yb[i, src[l, o], j0 + :] (the common input's). ``centre`` False: acc_c[r]
    is NaN.

    The largest sample of each history is found on float32 values (t, q: scratch
    (n_judged,) float32, two arrays; :func:`_abs_pass` and :func:`_wheel_pass` compute them
    in vectorised loops, :func:`_first_max` the first index of the maximum),
    then it and its neighbours are evaluated in float64 for the parabola refinement of
    :func:`_peak_of`."""
    nj = t.shape[0]
    ml32 = np.float32(min_load)
    for i in range(rows.shape[0]):
        r = rows[i]
        l = lev[r]
        for o in range(2):
            if o == 1 and not centre:
                acc_c[r] = np.nan
                continue
            c = ratio[l, o]
            m = src[l, o]
            _abs_pass(yF[l, r, o], yb[i, m, j0:j0 + nj], np.float32(c), t)
            k = _first_max(t, nj)
            v = abs(_hist(yF, l, r, o, yb, i, m, j0, c, k))
            if 0 < k < nj - 1:
                v = _vertex(abs(_hist(yF, l, r, o, yb, i, m, j0, c, k - 1)), v,
                            abs(_hist(yF, l, r, o, yb, i, m, j0, c, k + 1)))
            if o == 0:
                acc_f[r] = v * scale
            else:
                acc_c[r] = v * scale
        best_u = -1e300
        best_q = 0.0
        for w in range(n_wheel):
            op = 2 + w
            oq = 2 + n_wheel + w
            cp = ratio[l, op]
            mp = src[l, op]
            cq = ratio[l, oq]
            mq = src[l, oq]
            su = -1.0 / P0[w]
            p0 = P0[w]
            q0 = Q0[w]
            _wheel_pass(yF[l, r, op], yb[i, mp, j0:j0 + nj], yF[l, r, oq], yb[i, mq, j0:j0 + nj],
                        np.float32(cp), np.float32(cq), np.float32(su), np.float32(p0),
                        np.float32(q0), ml32, t, q)
            k = _first_max(t, nj)
            u = su * _hist(yF, l, r, op, yb, i, mp, j0, cp, k)
            if 0 < k < nj - 1:
                u = _vertex(su * _hist(yF, l, r, op, yb, i, mp, j0, cp, k - 1), u,
                            su * _hist(yF, l, r, op, yb, i, mp, j0, cp, k + 1))
            if u > best_u:
                best_u = u
            k = _first_max(q, nj)
            v = _qp_at(yF, l, r, op, oq, yb, i, mp, mq, j0, cp, cq, p0, q0, min_load, k)
            if 0 < k < nj - 1:
                v = _vertex(_qp_at(yF, l, r, op, oq, yb, i, mp, mq, j0, cp, cq, p0, q0, min_load,
                                   k - 1), v,
                            _qp_at(yF, l, r, op, oq, yb, i, mp, mq, j0, cp, cq, p0, q0, min_load,
                                   k + 1))
            if v > best_q:
                best_q = v
        unload[r] = best_u
        qp[r] = best_q


def _pocketfft():
    """scipy's pocketfft binding (r2c, c2r) for the line evaluator's hot loop, without the
    per-call dispatch of ``scipy.fft`` (~6 us a call), if it is there and gives exactly what
    ``scipy.fft.rfft`` / ``irfft`` give; else None (then ``scipy.fft`` is used)."""
    try:
        from scipy.fft._pocketfft import pypocketfft as pp

        x = np.random.default_rng(0).standard_normal((3, 20)).astype(np.float32)
        X = pp.r2c(x, (1,), True, 0, None, 1)
        y = pp.c2r(X, (1,), 20, False, 2, None, 1)
        if (X.dtype == np.complex64 and np.array_equal(X, sfft.rfft(x, axis=1))
                and y.dtype == np.float32 and np.array_equal(y, sfft.irfft(X, n=20, axis=1))):
            return pp
    except Exception:  # any failure: the public API
        pass
    return None


_PP = _pocketfft()


def _rfft_rows(buf: np.ndarray, out: np.ndarray) -> np.ndarray:
    """rfft of each row of buf (float32, already zero-padded to the FFT length) into out."""
    if _PP is not None:
        return _PP.r2c(buf, (1,), True, 0, out, 1)
    out[...] = sfft.rfft(buf, axis=1)
    return out


def _irfft_last(Y: np.ndarray, n_out: int, out: np.ndarray) -> np.ndarray:
    """irfft of length n_out along the last axis of Y (n_out // 2 + 1 bins) into out."""
    if _PP is not None:
        return _PP.c2r(Y, (Y.ndim - 1,), n_out, False, 2, out, 1)
    out[...] = sfft.irfft(Y, n=n_out, axis=-1)
    return out


class LineEvaluator:
    """The fast evaluator on fixed windows of one line, evaluated step after step.

    Row r (a section's window, ``n_x`` samples every ``dx_m``) is the profile set
    fixed[r] + [c[r], c[r], 0, 0] (vertical left, vertical right, lateral left, lateral right):
    ``fixed`` (n_rows, 4, n_x) set once (:meth:`set_fixed`: the environment's irregularity
    sample, drawn per episode) and a common vertical profile c (n_rows, n_x) given per call (the
    rail's settlement-induced profile, the same under both rails), row r at speed
    ``levels_kmh[level[r]]``, judged over [judge_from_m, judge_to_m] as in
    :meth:`FastEvaluator.evaluate`. :meth:`evaluate` returns what
    ``FastEvaluator.evaluate_rows(levels_kmh[level], dx_m, fixed + [c, c, 0, 0], judge_from_m=..,
    judge_to_m=..)`` returns, to float32 rounding (measured: within 1e-5 relative; each is
    within 5e-6 of the same arithmetic in float64; tests/test_env_speed_invariants.py). The
    FFT length is the one of the call's highest speed, as there.

    How: the model is linear, so each history is that of fixed[r] plus that of c[r]. The
    former is computed once per (FFT length, level) after :meth:`set_fixed`, on first use,
    and kept over the judged samples only. The latter needs one rfft per row and few output
    channels: a common vertical input does not roll a symmetric car (no lateral creep), so
    dP right = dP left and dQ = -s tan(lambda) dP, and only acc front, acc centre and the dP
    of each wheelset (6 of 18 channels) are transformed back (:func:`common_channel_basis`
    finds this from the response, for any parameter set). ``centre=False`` leaves out the
    centre acceleration (``car_body_acc_centre`` is then NaN). Buffers are reused between
    calls: one instance per thread.
    """

    def __init__(self, fe: "FastEvaluator", levels_kmh: list | np.ndarray | tuple, dx_m: float, n_x: int,
                 judge_from_m: float | None = None, judge_to_m: float | None = None, *,
                 n_rows: int, centre: bool = True) -> None:
        self.fe = fe
        self.levels_kmh = np.asarray(levels_kmh, float).reshape(-1).copy()
        if self.levels_kmh.size == 0:
            raise ValueError("levels_kmh is empty: must hold at least one speed (km/h)")
        for v in self.levels_kmh:
            check_range("speed_kmh", float(v), 5.0, 400.0)
        self.dx_m = check_range("dx_m", dx_m, 1e-3, 2.0)
        for v in self.levels_kmh:
            fe.check_grid(float(v), self.dx_m)
        self.n_x = int(n_x)
        if self.n_x < 2:
            raise ValueError(f"n_x={n_x!r}: need >= 2 samples")
        check_section_length(self.n_x, self.dx_m, fe.wheel_span_m, "windows")
        self.n_rows = int(n_rows)
        if self.n_rows < 1:
            raise ValueError(f"n_rows={n_rows!r}: need >= 1 row")
        self.judge = judged_range(judge_from_m, judge_to_m, (self.n_x - 1) * self.dx_m)
        self.whole = judge_from_m is None and judge_to_m is None
        self.centre = bool(centre)
        self._plans: dict[int, dict] = {}
        self._n_of_level = [self.fe.n_fft(self.n_x, self.dx_m, float(v)) for v in self.levels_kmh]
        self._present = np.zeros(self.levels_kmh.size, bool)
        self.set_fixed(np.zeros((self.n_rows, 4, self.n_x)))

    def set_fixed(self, fixed: np.ndarray) -> None:
        """The fixed profiles (n_rows, 4, n_x) (m); forgets the histories kept of the old ones."""
        f = np.asarray(fixed)
        if f.shape != (self.n_rows, 4, self.n_x):
            raise ValueError(f"fixed has shape {f.shape}: must be ({self.n_rows}, 4, {self.n_x})")
        f = np.ascontiguousarray(f, dtype=np.float32)
        if not np.all(np.isfinite(f)):
            raise ValueError("fixed profiles contain non-finite values")
        self._fixed = f
        self._fixed_zero = not f.any()
        self._fixed_spectra: dict[int, np.ndarray] = {}
        for plan in self._plans.values():
            plan["have"][:] = self._fixed_zero
            if self._fixed_zero:
                for g in plan["groups"]:
                    g["yF"][:] = 0.0

    # ------------------------------------------------------------------ plans
    def _plan(self, n: int) -> dict:
        """Per FFT length n: buffers, and groups of levels with one (nk, n_out), each with its
        basis responses, chord spectra, judged samples and kept fixed histories."""
        plan = self._plans.get(n)
        if plan is not None:
            return plan
        fe, dx, ns = self.fe, self.dx_m, self.n_rows
        per = []
        keep = np.ones(fe._P0.size * 2 + 2, bool)    # the output channels that are reduced
        if not self.centre:
            keep[OUT_ACC_CENTRE] = False
        for v in self.levels_kmh:
            H = fe._response(round(float(v), 3), n, round(dx, 9))
            nk = H.shape[2]
            n_out = sfft.next_fast_len(2 * (nk - 1), real=True)
            basis, src, ratio = common_channel_basis(H[0] + H[1], keep=keep)
            per.append((H, nk, n_out, basis, src, ratio))
        by_shape: dict[tuple[int, int], list[int]] = {}
        for l, (_H, nk, n_out, *_r) in enumerate(per):
            by_shape.setdefault((nk, n_out), []).append(l)
        L = self.levels_kmh.size
        n_ch = per[0][0].shape[1]
        groups = []
        for (nk, n_out), levels in by_shape.items():
            nb = max(len(per[l][3]) for l in levels)
            Hb = np.zeros((L, nb, nk), np.complex64)
            src = np.zeros((L, n_ch), np.int64)
            ratio = np.zeros((L, n_ch))
            for l in levels:
                H, _nk, _no, basis, s, r = per[l]
                Hv = H[0] + H[1]
                Hb[l, :len(basis)] = Hv[basis]
                src[l], ratio[l] = s, r
            scale = n_out / n
            lo, hi = self.judge
            j0, j1 = (0, n_out) if self.whole else judged_samples(lo, hi, dx * n / n_out, n_out)
            f0, f1 = fe._chord_spectra(self.n_x, n, nk)
            member = np.zeros(L, bool)
            member[levels] = True
            nbins = n_out // 2 + 1
            groups.append({
                "levels": levels, "member": member, "nk": nk, "n_out": n_out, "Hb": Hb,
                "H": [per[l][0] if member[l] else None for l in range(L)],
                "src": src, "ratio": ratio, "f0": f0, "f1": f1, "j0": j0, "nj": j1 - j0,
                "scale": scale, "P0": fe._P0 / scale, "Q0": fe._Q0 / scale,
                "min_load": ix.DEFAULT_MIN_LOAD_N / scale,
                "yF": np.zeros((L, ns, n_ch, j1 - j0), np.float32),
                "t": np.zeros(j1 - j0, np.float32), "q": np.zeros(j1 - j0, np.float32),
                # irfft input: bins nk.. stay zero (the kept band ends there)
                "Yb": np.zeros((ns, nb, max(nbins, nk)), np.complex64),
                "yb": np.empty((ns, nb, n_out), np.float32),
            })
        group_of = [None] * L
        for g in groups:
            for l in g["levels"]:
                group_of[l] = g
        plan = {"groups": groups, "group_of": group_of, "have": np.full(L, self._fixed_zero),
                "buf": np.zeros((ns, n), np.float32),
                "a": np.empty(ns, np.float32), "b": np.empty(ns, np.float32),
                "U": np.empty((ns, n // 2 + 1), np.complex64),
                "rows": np.arange(ns, dtype=np.int64)}
        self._plans[n] = plan
        return plan

    def _fill_fixed(self, n: int, plan: dict, l: int) -> None:
        """The fixed profiles' histories at level l over the judged samples (every row)."""
        U = self._fixed_spectra.get(n)
        if U is None:
            U = self._fixed_spectra[n] = sfft.rfft(self._fixed, n=n, axis=2)
        f = self._fixed
        a = np.ascontiguousarray(f[..., 0])
        b = np.ascontiguousarray(f[..., -1]) - a
        g = plan["group_of"][l]
        H = g["H"][l]
        Y = np.empty((self.n_rows, H.shape[1], g["nk"]), np.complex64)
        _apply_response(H, U.copy(), a, b, g["f0"], g["f1"], Y)
        y = sfft.irfft(Y, n=g["n_out"], axis=2)
        g["yF"][l] = y[:, :, g["j0"]:g["j0"] + g["nj"]]
        plan["have"][l] = True

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, level: np.ndarray, common_m: np.ndarray) -> FastResult:
        """Peaks of every row: ``level`` (n_rows,) int speed level of each row, ``common_m``
        (n_rows, n_x) the common vertical profile (m) of each row (any strides)."""
        c = np.asarray(common_m)
        if c.shape != (self.n_rows, self.n_x):
            raise ValueError(f"common_m has shape {c.shape}: must be ({self.n_rows}, {self.n_x})")
        lev, plan = self._start(level)
        if not _cast_rows(c.astype(np.float64, copy=False), self.n_x, plan["buf"], plan["a"],
                          plan["b"]):
            raise ValueError("common_m contains non-finite values (in float32)")
        return self._finish(lev, plan)

    def evaluate_line(self, level: np.ndarray, line_m: np.ndarray, first: int, step: int) -> FastResult:
        """:meth:`evaluate` with row r = line_m[first + r step : first + r step + n_x] of one
        array (float64, 1-D): the windows of a line, without a view per call."""
        out = self.peaks_line(level, line_m, first, step)
        return FastResult(car_body_acc_front=out[0], car_body_acc_centre=out[1],
                          wheel_unloading=out[2], derailment_coefficient=out[3],
                          contact_lost=self.fe._contact_lost(out[2]))

    def peaks_line(self, level: np.ndarray, line_m: np.ndarray, first: int, step: int) -> np.ndarray:
        """:meth:`evaluate_line`'s peaks as one new (4, n_rows) float64 array: car-body
        acceleration front and centre (m/s^2), wheel unloading and Q/P (-) (the contact-loss
        flags are ``fe.contact_loss_unloading`` < row 2)."""
        if not (type(line_m) is np.ndarray and line_m.ndim == 1 and line_m.dtype == np.float64):
            raise ValueError("line_m must be a 1-D float64 array")
        first, step = int(first), int(step)
        if first < 0 or step < 0 or first + (self.n_rows - 1) * step + self.n_x > line_m.size:
            raise ValueError(f"rows first={first}, step={step} of n_x={self.n_x} samples do not "
                             f"fit in line_m of {line_m.size} samples")
        lev, plan = self._start(level)
        if not _cast_line(line_m, first, step, self.n_x, plan["buf"], plan["a"], plan["b"]):
            raise ValueError("line_m contains non-finite values (in float32)")
        return self._peaks(lev, plan)

    def _start(self, level: np.ndarray) -> tuple[np.ndarray, dict]:
        lev = level
        if not (type(lev) is np.ndarray and lev.dtype == np.int64 and lev.shape == (self.n_rows,)):
            lev = np.asarray(level)
            if lev.shape != (self.n_rows,) or lev.dtype.kind not in "iu":
                raise ValueError(f"level has shape {lev.shape} and dtype {lev.dtype}: must be "
                                 f"({self.n_rows},) integers")
            lev = lev.astype(np.int64)
        top = _level_scan(lev, self.levels_kmh, self._present)
        if top < 0:
            r = -1 - top
            raise ValueError(f"level[{r}]={int(lev[r])} is out of range: must be >= 0 and < "
                             f"{self.levels_kmh.size}")
        # the highest speed of the call sets the FFT length (as evaluate_rows)
        n = self._n_of_level[top]
        plan = self._plans.get(n)
        return lev, (plan if plan is not None else self._plan(n))

    def _finish(self, lev: np.ndarray, plan: dict) -> FastResult:
        out = self._peaks(lev, plan)
        return FastResult(car_body_acc_front=out[0], car_body_acc_centre=out[1],
                          wheel_unloading=out[2], derailment_coefficient=out[3],
                          contact_lost=self.fe._contact_lost(out[2]))

    def _peaks(self, lev: np.ndarray, plan: dict) -> np.ndarray:
        """The (4, n_rows) peaks of the rows cast into ``plan["buf"]``."""
        out = np.empty((4, self.n_rows))
        acc_f, acc_c, unload, qp = out
        Uc = _rfft_rows(plan["buf"], plan["U"])
        l = _need_fill(self._present, plan["have"])
        while l >= 0:       # first use of a level since set_fixed: its fixed histories
            self._fill_fixed(plan["buf"].shape[1], plan, l)
            l = _need_fill(self._present, plan["have"])
        groups = plan["groups"]
        for g in groups:
            if len(groups) == 1:
                rows, Yb, yb = plan["rows"], g["Yb"], g["yb"]
            else:
                rows = np.flatnonzero(g["member"][lev]).astype(np.int64)
                if rows.size == 0:
                    continue
                Yb, yb = g["Yb"][:rows.size], g["yb"][:rows.size]
            _apply_common(g["Hb"], lev, rows, Uc, plan["a"], plan["b"], g["f0"], g["f1"], Yb)
            _irfft_last(Yb, g["n_out"], yb)
            _reduce_common(g["yF"], lev, rows, yb, g["src"], g["ratio"], g["j0"], g["P0"],
                           g["Q0"], self.fe._P0.size, g["min_load"], self.centre, g["scale"],
                           g["t"], g["q"], acc_f, acc_c, unload, qp)
        return out


@functools.lru_cache(maxsize=8)
def evaluator_for(params: ModelParams) -> FastEvaluator:
    """One :class:`FastEvaluator` per parameter set and process (its responses are cached)."""
    return FastEvaluator(params)


def fast_indices(speed_kmh: float, settlement: SettlementProfile | None = None,
                 irregularity: Any = None, seed: int | None = None,
                 params: ModelParams | None = None) -> FastResult:
    """The fast evaluator on exactly the excitation :func:`solver.simulate.simulate` builds
    (same run geometry, rail-on-fasteners deformation, irregularity sample and taper:
    :func:`solver.excitation.build_excitation`)."""
    params = params or ModelParams()
    settlement = settlement or NoSettlement()
    fe = evaluator_for(params)
    x0, dist = run_geometry(fe.model, settlement, None, None, None)
    exc = build_excitation(fe.model, settlement, irregularity, seed, x0, dist)
    return fe.evaluate(speed_kmh, dx_m=exc.dx_m, vertical_left_m=exc.vertical_left_m[None],
                       vertical_right_m=exc.vertical_right_m[None],
                       lateral_left_m=exc.lateral_left_m[None],
                       lateral_right_m=exc.lateral_right_m[None])
