"""Random track irregularity: German spectra, trigonometric-series samples, CSV I/O.

Model: docs/model.md, 'Track irregularity' (the German spectra, ORE B176, 1989).

Conventions: x along the track (m), y lateral positive to the right, z vertical positive
downward. Left rail at y = -b, right rail at y = +b (b = 0.75 m). A positive vertical
irregularity means the rail top is lower (a dip); a positive gauge irregularity means the
gauge is wider (right rail further right, left rail further left).

One-sided spectra in m^2/(rad/m) of the spatial angular frequency W (rad/m):

    S_v = A_v Wc^2 / ((W^2 + Wr^2)(W^2 + Wc^2))                       vertical
    S_a = A_a Wc^2 / ((W^2 + Wr^2)(W^2 + Wc^2))                       alignment
    S_c = (A_v/b^2) Wc^2 W^2 / ((W^2 + Wr^2)(W^2 + Wc^2)(W^2 + Ws^2))   cross-level angle
    S_g = A_g Wc^2 W^2 / ((W^2 + Wr^2)(W^2 + Wc^2)(W^2 + Ws^2))         gauge

Samples: eta(x) = sum_k sqrt(2 S(W_k) dW) cos(W_k x + phi_k), phi_k ~ U[0, 2 pi).
"""
from __future__ import annotations

import csv
import functools
import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Union

import numpy as np
import scipy.fft as sfft
from scipy import integrate

from .atomic_io import atomic_write_text
from .config import jit
from .validation import check_positive as _check_positive

__all__ = [
    "WC_RAD_M",
    "WR_RAD_M",
    "WS_RAD_M",
    "B_HALF_GAUGE_M",
    "GermanSpectrum",
    "GERMAN_LOW",
    "GERMAN_HIGH",
    "german_spectrum",
    "IrregularityProfile",
    "sample_german",
    "sample_german_fft",
    "rms_german",
    "read_irregularity_csv",
    "write_irregularity_csv",
    "CSV_COLUMNS",
    "COMPONENTS",
]

# --- constants of the German spectra (docs/model.md, 'Track irregularity') ---------------------
WC_RAD_M = 0.8246  # rad/m
WR_RAD_M = 0.0206  # rad/m
WS_RAD_M = 0.438  # rad/m
B_HALF_GAUGE_M = 0.75  # half distance between rolling circles (m)

# roughness coefficients A (m^2 rad/m)
_LOW = dict(A_v=4.032e-7, A_a=2.119e-7, A_g=5.32e-8)
_HIGH = dict(A_v=1.080e-6, A_a=6.125e-7, A_g=1.032e-7)

#: spectral components, in the order their phases are drawn by `sample_german`
COMPONENTS = ("vertical", "cross_level", "alignment", "gauge")

_MIN_TERMS = 500
_BLOCK_POINTS = 256  # points per block in the block-matrix series evaluation
_MAX_CHUNK_ELEMS = 4_000_000  # bound on the (terms x blocks) working arrays


def _as_frequency(W: float | list | np.ndarray) -> np.ndarray:
    w = np.asarray(W, dtype=float)
    if not np.all(np.isfinite(w)) or np.any(w < 0.0):
        raise ValueError(f"W={W!r} is out of range: must be finite and >= 0 rad/m")
    return w


def _out(arr: np.ndarray):
    """Return a numpy scalar for 0-d results, the array otherwise."""
    return arr[()] if arr.ndim == 0 else arr


@dataclass(frozen=True)
class GermanSpectrum:
    """German track-irregularity spectra (one-sided, m^2/(rad/m)); see module docstring.

    A_v, A_a, A_g: roughness coefficients (m^2 rad/m); Wc, Wr, Ws: cut-off frequencies
    (rad/m); b: half distance between rolling circles (m).
    """

    A_v: float
    A_a: float
    A_g: float
    Wc: float = WC_RAD_M
    Wr: float = WR_RAD_M
    Ws: float = WS_RAD_M
    b: float = B_HALF_GAUGE_M

    def __post_init__(self) -> None:
        for name in ("A_v", "A_a", "A_g", "Wc", "Wr", "Ws", "b"):
            object.__setattr__(self, name, _check_positive(name, getattr(self, name)))

    @classmethod
    def low(cls, b: float = B_HALF_GAUGE_M) -> "GermanSpectrum":
        """Low-interference spectrum (A_v = 4.032e-7, A_a = 2.119e-7, A_g = 5.32e-8)."""
        return cls(b=b, **_LOW)

    @classmethod
    def high(cls, b: float = B_HALF_GAUGE_M) -> "GermanSpectrum":
        """High-interference spectrum (A_v = 1.080e-6, A_a = 6.125e-7, A_g = 1.032e-7)."""
        return cls(b=b, **_HIGH)

    def _base(self, w: np.ndarray) -> np.ndarray:
        # Wc^2 / ((W^2 + Wr^2)(W^2 + Wc^2))
        w2 = w * w
        return self.Wc**2 / ((w2 + self.Wr**2) * (w2 + self.Wc**2))

    def vertical(self, W: float | np.ndarray) -> np.ndarray | np.generic:
        """S_v(W) = A_v Wc^2 / ((W^2+Wr^2)(W^2+Wc^2)), m^2/(rad/m)."""
        w = _as_frequency(W)
        return _out(self.A_v * self._base(w))

    def alignment(self, W: float | np.ndarray) -> np.ndarray | np.generic:
        """S_a(W) = A_a Wc^2 / ((W^2+Wr^2)(W^2+Wc^2)), m^2/(rad/m)."""
        w = _as_frequency(W)
        return _out(self.A_a * self._base(w))

    def cross_level(self, W: float | np.ndarray) -> np.ndarray | np.generic:
        """Angle spectrum S_c(W) = (A_v/b^2) Wc^2 W^2 / ((W^2+Wr^2)(W^2+Wc^2)(W^2+Ws^2)), rad^2/(rad/m)."""
        w = _as_frequency(W)
        w2 = w * w
        return _out((self.A_v / self.b**2) * self._base(w) * w2 / (w2 + self.Ws**2))

    def gauge(self, W: float | list | np.ndarray) -> np.ndarray | np.generic:
        """S_g(W) = A_g Wc^2 W^2 / ((W^2+Wr^2)(W^2+Wc^2)(W^2+Ws^2)), m^2/(rad/m)."""
        w = _as_frequency(W)
        w2 = w * w
        return _out(self.A_g * self._base(w) * w2 / (w2 + self.Ws**2))

    def psd(self, component: str, W: float | np.ndarray) -> np.ndarray | np.generic:
        """Dispatch to one of `vertical`, `cross_level`, `alignment`, `gauge`."""
        comp = _check_component(component)
        return getattr(self, comp)(W)


GERMAN_LOW = GermanSpectrum.low()
GERMAN_HIGH = GermanSpectrum.high()

_LEVEL_NAMES = {
    "german-low": "low",
    "low": "low",
    "german_low": "low",
    "german-high": "high",
    "high": "high",
    "german_high": "high",
}


def german_spectrum(level: str) -> GermanSpectrum:
    """Spectrum for `level` in {"german-low", "low", "german-high", "high"} (case-insensitive)."""
    if isinstance(level, GermanSpectrum):
        return level
    key = level.strip().lower() if isinstance(level, str) else None
    if key not in _LEVEL_NAMES:
        raise ValueError(
            f"level={level!r} is out of range: must be one of "
            "'german-low', 'low', 'german-high', 'high'"
        )
    return GERMAN_LOW if _LEVEL_NAMES[key] == "low" else GERMAN_HIGH


def _check_component(component: str) -> str:
    comp = component.strip().lower().replace("-", "_") if isinstance(component, str) else None
    if comp == "crosslevel":
        comp = "cross_level"
    if comp not in COMPONENTS:
        raise ValueError(
            f"component={component!r} is out of range: must be one of {', '.join(COMPONENTS)}"
        )
    return comp


def _resolve_spectrum(level_or_spectrum: str | GermanSpectrum, name: str = "level_or_spectrum") -> GermanSpectrum:
    if isinstance(level_or_spectrum, GermanSpectrum):
        return level_or_spectrum
    if isinstance(level_or_spectrum, str):
        return german_spectrum(level_or_spectrum)
    raise ValueError(
        f"{name}={level_or_spectrum!r} is out of range: must be a GermanSpectrum or one of "
        "'german-low', 'low', 'german-high', 'high'"
    )


def _check_band(wavelength_min_m: float, wavelength_max_m: float) -> tuple[float, float]:
    lmin = _check_positive("wavelength_min_m", wavelength_min_m)
    lmax = _check_positive("wavelength_max_m", wavelength_max_m)
    if lmax <= lmin:
        raise ValueError(
            f"wavelength_max_m={wavelength_max_m!r} is out of range: must be > "
            f"wavelength_min_m={wavelength_min_m!r}"
        )
    return lmin, lmax


# --- profile ------------------------------------------------------------------------------
_PROFILE_FIELDS = ("left_vertical_m", "right_vertical_m", "left_lateral_m", "right_lateral_m")


@dataclass
class IrregularityProfile:
    """Left/right rail irregularity sampled at positions x_m (m, strictly increasing).

    Vertical values positive = rail top lower; lateral values positive = displaced to the right.
    b_m is the half distance between rolling circles used by `cross_level_rad`.
    """

    x_m: np.ndarray
    left_vertical_m: np.ndarray
    right_vertical_m: np.ndarray
    left_lateral_m: np.ndarray
    right_lateral_m: np.ndarray
    b_m: float = field(default=B_HALF_GAUGE_M)

    def __post_init__(self) -> None:
        self.b_m = _check_positive("b_m", self.b_m)
        for name in ("x_m",) + _PROFILE_FIELDS:
            raw = getattr(self, name)
            try:
                arr = np.array(raw, dtype=float)  # copy: the profile owns its data
            except (TypeError, ValueError):
                raise ValueError(f"{name} could not be converted to a float array") from None
            if arr.ndim != 1:
                raise ValueError(f"{name} has shape {arr.shape}: must be one-dimensional")
            if not np.all(np.isfinite(arr)):
                bad = int(np.flatnonzero(~np.isfinite(arr))[0])
                raise ValueError(f"{name}[{bad}]={float(arr[bad])!r} is out of range: must be finite")
            setattr(self, name, arr)
        n = self.x_m.size
        if n < 2:
            raise ValueError(f"x_m has {n} point(s): must have at least 2")
        for name in _PROFILE_FIELDS:
            m = getattr(self, name).size
            if m != n:
                raise ValueError(f"{name} has length {m}: must equal len(x_m)={n}")
        d = np.diff(self.x_m)
        if np.any(d <= 0.0):
            i = int(np.flatnonzero(d <= 0.0)[0])
            raise ValueError(
                f"x_m must be strictly increasing: x_m[{i}]={float(self.x_m[i])!r}, "
                f"x_m[{i + 1}]={float(self.x_m[i + 1])!r}"
            )

    # -- constructors
    @classmethod
    def zeros(cls, x_m: list | np.ndarray, b_m: float = B_HALF_GAUGE_M) -> "IrregularityProfile":
        """A perfect track (all irregularities zero) at positions x_m."""
        x = np.asarray(x_m, dtype=float)
        z = np.zeros(x.shape)
        return cls(x, z, z, z, z, b_m=b_m)

    # -- derived quantities
    def __len__(self) -> int:
        return int(self.x_m.size)

    @property
    def length_m(self) -> float:
        """x_m[-1] - x_m[0] (m)."""
        return float(self.x_m[-1] - self.x_m[0])

    @property
    def vertical_m(self) -> np.ndarray:
        """Mean vertical irregularity z_v = (z_L + z_R)/2 (m, positive down)."""
        return 0.5 * (self.left_vertical_m + self.right_vertical_m)

    @property
    def cross_level_rad(self) -> np.ndarray:
        """Cross-level angle theta_c = (z_R - z_L)/(2 b) (rad; positive = right rail lower)."""
        return (self.right_vertical_m - self.left_vertical_m) / (2.0 * self.b_m)

    @property
    def alignment_m(self) -> np.ndarray:
        """Alignment y_a = (y_L + y_R)/2 (m, positive to the right)."""
        return 0.5 * (self.left_lateral_m + self.right_lateral_m)

    @property
    def gauge_m(self) -> np.ndarray:
        """Gauge irregularity g = y_R - y_L (m; positive = gauge widening)."""
        return self.right_lateral_m - self.left_lateral_m

    # -- interpolation
    def _check_inside(self, x: np.ndarray, name: str) -> np.ndarray:
        if not np.all(np.isfinite(x)):
            raise ValueError(f"{name} contains non-finite values: must be finite")
        lo, hi = float(self.x_m[0]), float(self.x_m[-1])
        tol = 1e-9 * max(1.0, abs(lo), abs(hi))
        if x.size and (x.min() < lo - tol or x.max() > hi + tol):
            raise ValueError(
                f"{name} spans [{float(x.min())!r}, {float(x.max())!r}] m which is out of range: must lie "
                f"within the profile range [{lo!r}, {hi!r}] m"
            )
        return np.clip(x, lo, hi)

    def interpolate(self, x: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Linear interpolation at arbitrary positions x (any shape, inside the range).

        Returns (left_vertical, right_vertical, left_lateral, right_lateral) in m.
        """
        xa = self._check_inside(np.asarray(x, dtype=float), "x")
        flat = xa.ravel()
        out = tuple(
            np.interp(flat, self.x_m, getattr(self, f)).reshape(xa.shape) for f in _PROFILE_FIELDS
        )
        return out  # type: ignore[return-value]

    def resample(self, x_new: list) -> "IrregularityProfile":
        """New profile linearly interpolated at x_new (1D, strictly increasing, inside range)."""
        x = np.asarray(x_new, dtype=float)
        if x.ndim != 1:
            raise ValueError(f"x_new has shape {x.shape}: must be one-dimensional")
        xc = self._check_inside(x, "x_new")
        vals = [np.interp(xc, self.x_m, getattr(self, f)) for f in _PROFILE_FIELDS]
        return IrregularityProfile(x, *vals, b_m=self.b_m)


# --- random samples -----------------------------------------------------------------------
def _series_uniform(
    x0: float, dx: float, n_pts: int, W: np.ndarray, amp: np.ndarray, phase: np.ndarray
) -> np.ndarray:
    """eta_j = sum_k amp_k cos(W_k (x0 + j dx) + phase_k) for j = 0..n_pts-1, all rows at once.

    amp, phase: (n_series, n_terms). Uses the block form x = x_b + m dx:
    cos(W m dx + W x_b + p) = cos(W m dx) cos(W x_b + p) - sin(W m dx) sin(W x_b + p),
    so each block of B points is a (B x K) @ (K x blocks) matrix product (BLAS).
    """
    n_series, n_terms = amp.shape
    B = min(_BLOCK_POINTS, n_pts)
    n_blocks = -(-n_pts // B)
    m = np.arange(B, dtype=float) * dx
    arg = np.outer(m, W)  # (B, K)
    Cm, Sm = np.cos(arg), np.sin(arg)
    out = np.empty((n_series, n_blocks * B))
    xb_all = x0 + np.arange(n_blocks, dtype=float) * (B * dx)
    per_chunk = max(1, _MAX_CHUNK_ELEMS // max(1, n_terms))
    for s in range(n_series):
        for c0 in range(0, n_blocks, per_chunk):
            xb = xb_all[c0 : c0 + per_chunk]
            th = np.outer(W, xb) + phase[s][:, None]  # (K, nb)
            a = amp[s][:, None]
            blk = Cm @ (a * np.cos(th)) - Sm @ (a * np.sin(th))  # (B, nb)
            out[s, c0 * B : (c0 + xb.size) * B] = blk.T.ravel()
    return out[:, :n_pts]


def _check_sample_args(length_m: float, dx_m: float, wavelength_min_m: float,
                       wavelength_max_m: float, x0_m: float, rng: np.random.Generator):
    """Checked (length, dx, lmin, lmax, x0) of a random sample (shared by both samplers)."""
    length = _check_positive("length_m", length_m)
    dx = _check_positive("dx_m", dx_m)
    if dx > length:
        raise ValueError(f"dx_m={dx_m!r} is out of range: must be <= length_m={length_m!r}")
    lmin, lmax = _check_band(wavelength_min_m, wavelength_max_m)
    if lmin < 2.0 * dx:
        raise ValueError(
            f"wavelength_min_m={wavelength_min_m!r} is out of range: must be >= 2*dx_m={2 * dx!r}"
        )
    try:
        x0 = float(x0_m)
    except (TypeError, ValueError):
        raise ValueError(f"x0_m={x0_m!r} is out of range: must be a finite number") from None
    if not math.isfinite(x0):
        raise ValueError(f"x0_m={x0_m!r} is out of range: must be a finite number")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng={rng!r} is out of range: must be a numpy.random.Generator")
    return length, dx, lmin, lmax, x0


def _rails(x: np.ndarray, eta: np.ndarray, spec: GermanSpectrum,
           checked: bool = False) -> IrregularityProfile:
    """Left/right rails from (vertical, cross-level, alignment, gauge):
    z_L = z_v - b theta_c, z_R = z_v + b theta_c, y_L = y_a - g/2, y_R = y_a + g/2.
    ``checked``: x is a new strictly increasing float array (a sample of checked arguments),
    so a finite sample makes the profile from the new arrays without the constructor's copies
    and checks (anything else goes through the constructor, which names what is wrong)."""
    z_v, theta_c, y_a, g = eta
    b = spec.b
    fields = dict(x_m=x, left_vertical_m=z_v - b * theta_c, right_vertical_m=z_v + b * theta_c,
                  left_lateral_m=y_a - 0.5 * g, right_lateral_m=y_a + 0.5 * g)
    if checked and all(np.isfinite(v).all() for v in fields.values()):
        prof = object.__new__(IrregularityProfile)
        prof.__dict__.update(fields, b_m=float(b))
        return prof
    return IrregularityProfile(**fields, b_m=b)


def _terms(spec: GermanSpectrum, W: np.ndarray, dW: float, rng: np.random.Generator):
    """(amplitudes sqrt(2 S(W_k) dW), phases ~ U[0, 2 pi)) of the four components, (4, n_terms)
    each; the phases are one draw in the order of :data:`COMPONENTS`."""
    phases = rng.uniform(0.0, 2.0 * math.pi, size=(len(COMPONENTS), W.size))
    amp = np.sqrt(2.0 * dW * np.vstack([spec.psd(c, W) for c in COMPONENTS]))
    return amp, phases


def sample_german(
    length_m: float,
    dx_m: float,
    level_or_spectrum: Union[str, GermanSpectrum],
    rng: np.random.Generator,
    wavelength_min_m: float = 1.0,
    wavelength_max_m: float = 80.0,
    n_terms: int | None = None,
    x0_m: float = 0.0,
) -> IrregularityProfile:
    """Random left/right irregularity from the German spectra (trigonometric series).

    eta(x) = sum_k sqrt(2 S(W_k) dW) cos(W_k x + phi_k), W_k midpoints of n_terms equal bins
    between 2 pi/wavelength_max_m and 2 pi/wavelength_min_m, phi_k ~ U[0, 2 pi) from rng,
    drawn as one (4, n_terms) array in the order vertical, cross-level, alignment, gauge.
    Rails: z_L = z_v - b theta_c, z_R = z_v + b theta_c, y_L = y_a - g/2, y_R = y_a + g/2.

    Points: x = x0_m + j dx_m, j = 0..floor(length_m/dx_m) (last point <= x0_m + length_m).
    Default n_terms: smallest count with period 2 pi/dW >= 2 length_m, and at least 500.
    wavelength_min_m must be >= 2 dx_m (no aliasing on the sampling grid).
    """
    length, dx, lmin, lmax, x0 = _check_sample_args(length_m, dx_m, wavelength_min_m,
                                                    wavelength_max_m, x0_m, rng)
    spec = _resolve_spectrum(level_or_spectrum)

    w_lo, w_hi = 2.0 * math.pi / lmax, 2.0 * math.pi / lmin
    if n_terms is None:
        # period 2 pi / dW >= 2 L  <=>  dW <= pi / L
        n = max(_MIN_TERMS, int(math.ceil((w_hi - w_lo) * length / math.pi)))
    else:
        if isinstance(n_terms, bool) or not isinstance(n_terms, (int, np.integer)) or n_terms < 1:
            raise ValueError(f"n_terms={n_terms!r} is out of range: must be an integer >= 1")
        n = int(n_terms)
    dW = (w_hi - w_lo) / n
    W = w_lo + (np.arange(n) + 0.5) * dW

    amp, phases = _terms(spec, W, dW, rng)

    n_pts = int(math.floor(length / dx * (1.0 + 1e-12))) + 1
    eta = _series_uniform(x0, dx, n_pts, W, amp, phases)
    x = x0 + np.arange(n_pts, dtype=float) * dx
    return _rails(x, eta, spec)


def sample_german_fft(
    length_m: float,
    dx_m: float,
    level_or_spectrum: Union[str, GermanSpectrum],
    rng: np.random.Generator,
    wavelength_min_m: float = 1.0,
    wavelength_max_m: float = 80.0,
    x0_m: float = 0.0,
) -> IrregularityProfile:
    """The same trigonometric series as :func:`sample_german`, on the FFT's frequency grid.

    eta(x_j) = sum_k sqrt(2 S(W_k) dW) cos(W_k x_j + phi_k) with W_k = k dW, dW = 2 pi/(M dx),
    every k with 2 pi/wavelength_max_m <= W_k <= 2 pi/wavelength_min_m and 0 < k < M/2, and
    M = next_fast_len(2 n_pts): the period M dx is at least twice the sample's length, as in
    :func:`sample_german`. Evaluated exactly as an inverse real FFT of length M (O(M log M)
    instead of O(n_pts x n_terms): 0.5 ms against 36 ms for a 1.3 km line at 0.5 m; what
    depends on the arguments alone, the band's bins, amplitudes and points, is computed once
    per set of arguments and kept, the same numbers). Phases phi ~ U[0, 2 pi) from ``rng``,
    one (4, n_terms) draw (vertical, cross-level, alignment, gauge). Not the same sample as
    :func:`sample_german` for the same generator.
    """
    length, dx, lmin, lmax, x0 = _check_sample_args(length_m, dx_m, wavelength_min_m,
                                                    wavelength_max_m, x0_m, rng)
    spec = _resolve_spectrum(level_or_spectrum)
    g = _fft_grid(length, dx, lmin, lmax, x0, spec)
    # the draw of _terms (one (4, n_terms) array), then C_k = 0.5 M amp_k e^{i (phi_k + W_k x0)}
    phases = rng.uniform(0.0, 2.0 * math.pi, size=(len(COMPONENTS), g.W.size))
    C = np.zeros((len(COMPONENTS), g.M // 2 + 1), complex)
    # irfft(C)[j] = (2/M) Re sum_k C_k e^{2 pi i k j / M} for 0 < k < M/2
    _band_spectrum(g.half_M_amp, phases, g.W_x0, g.k0, C)
    eta = sfft.irfft(C, n=g.M, axis=1)[:, :g.n_pts]
    return _rails(g.x.copy(), eta, spec, checked=g.x_increasing)


@jit
def _band_spectrum(amp: np.ndarray, phases: np.ndarray, w_x0: np.ndarray, k0: int, C: np.ndarray):
    """C[c, k0 + k] = amp[c, k] e^{i theta}, theta = phases[c, k] + w_x0[k]: numpy's
    ``amp * np.exp(1j * theta)``, whose complex exponential of +-0 + i theta is cexp's
    (cos theta, sin theta) from the C library and whose product by the real amp is
    (amp cos theta, amp sin theta) (the cross terms are +-0): the same numbers, without the
    complex temporaries (tests/test_env_step_speed_kernels.py)."""
    for c in range(amp.shape[0]):
        for k in range(amp.shape[1]):
            th = phases[c, k] + w_x0[k]
            a = amp[c, k]
            C[c, k0 + k] = complex(a * math.cos(th), a * math.sin(th))


@dataclass(frozen=True)
class _FFTGrid:
    """What :func:`sample_german_fft` computes from its arguments alone (read-only arrays):
    points, FFT length, the band's bins k0..k1, W_k, 0.5 M sqrt(2 S(W_k) dW) per component
    (:func:`_terms`' amplitudes times 0.5 M, as the sample multiplies them), W_k x0, the
    points' x and whether they increase strictly (they may not for a huge x0 and a tiny dx)."""

    n_pts: int
    M: int
    k0: int
    k1: int
    W: np.ndarray
    half_M_amp: np.ndarray
    W_x0: np.ndarray
    x: np.ndarray
    x_increasing: bool


@functools.lru_cache(maxsize=64)
def _fft_grid(length: float, dx: float, lmin: float, lmax: float, x0: float,
              spec: GermanSpectrum) -> _FFTGrid:
    n_pts = int(math.floor(length / dx * (1.0 + 1e-12))) + 1
    M = sfft.next_fast_len(2 * n_pts, real=True)
    dW = 2.0 * math.pi / (M * dx)
    k0 = max(1, int(math.ceil((2.0 * math.pi / lmax) / dW - 1e-9)))
    k1 = min((M - 1) // 2, int(math.floor((2.0 * math.pi / lmin) / dW + 1e-9)))
    W = np.arange(k0, k1 + 1) * dW
    amp = np.sqrt(2.0 * dW * np.vstack([spec.psd(c, W) for c in COMPONENTS]))
    arrays = dict(W=W, half_M_amp=0.5 * M * amp, W_x0=W * x0,
                  x=x0 + np.arange(n_pts, dtype=float) * dx)
    for a in arrays.values():
        a.setflags(write=False)
    return _FFTGrid(n_pts=n_pts, M=M, k0=k0, k1=k1, x_increasing=bool(np.all(np.diff(arrays["x"]) > 0.0)),
                    **arrays)


def rms_german(
    component: str,
    level: Union[str, GermanSpectrum] = "low",
    wavelength_min_m: float = 1.0,
    wavelength_max_m: float = 80.0,
) -> float:
    """r.m.s. sqrt(int_{2pi/lmax}^{2pi/lmin} S(W) dW) of one component (m, or rad for cross_level)."""
    comp = _check_component(component)
    spec = _resolve_spectrum(level, "level")
    lmin, lmax = _check_band(wavelength_min_m, wavelength_max_m)
    f = getattr(spec, comp)
    w_lo, w_hi = 2.0 * math.pi / lmax, 2.0 * math.pi / lmin
    val, _ = integrate.quad(lambda w: float(f(w)), w_lo, w_hi, limit=200, epsrel=1e-10)
    return math.sqrt(val)


# --- CSV I/O ------------------------------------------------------------------------------
#: canonical CSV columns (SI); each may instead carry the suffix _mm (converted to m)
CSV_COLUMNS = ("distance_m",) + _PROFILE_FIELDS


def _column_map(header: list[str], path: str, line: int) -> dict[str, tuple[int, float]]:
    """Map canonical column name -> (index in row, scale to metres)."""
    allowed: dict[str, tuple[str, float]] = {}
    for name in CSV_COLUMNS:
        stem = name[: -len("_m")]
        allowed[name] = (name, 1.0)
        allowed[stem + "_mm"] = (name, 1.0e-3)
    found: dict[str, tuple[int, float]] = {}
    extra = []
    for i, raw in enumerate(header):
        key = raw.strip().lower()
        if key not in allowed:
            extra.append(raw.strip())
            continue
        canon, scale = allowed[key]
        if canon in found:
            raise ValueError(f"{path}: line {line}: column {canon!r} given more than once (as {raw.strip()!r})")
        found[canon] = (i, scale)
    if extra:
        raise ValueError(
            f"{path}: line {line}: unexpected column(s) {extra}: allowed are {list(CSV_COLUMNS)} "
            "(or the same names with suffix _mm)"
        )
    missing = [c for c in CSV_COLUMNS if c not in found]
    if missing:
        raise ValueError(
            f"{path}: line {line}: missing column(s) {missing} (with suffix _m or _mm)"
        )
    return found


def read_irregularity_csv(path: str | os.PathLike, b_m: float = B_HALF_GAUGE_M) -> IrregularityProfile:
    """Read a measured irregularity CSV (comma-separated, header row required).

    Columns (any order): distance_m, left_vertical_m, right_vertical_m, left_lateral_m,
    right_lateral_m; each may be given as *_mm instead (converted to m). Blank lines and lines
    starting with '#' are ignored. Errors are ValueError with the file path and line number.
    """
    p = str(path)
    if not os.path.isfile(p):
        raise ValueError(f"{p}: irregularity file does not exist (or is not a regular file)")
    try:
        with open(p, newline="", encoding="utf-8") as fh:
            lines = list(enumerate(csv.reader(fh), start=1))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ValueError(f"{p}: cannot read irregularity file: {exc}") from None

    rows = [
        (ln, r)
        for ln, r in lines
        if any(c.strip() for c in r) and not r[0].lstrip().startswith("#")
    ]
    if not rows:
        raise ValueError(f"{p}: file is empty: a header row {list(CSV_COLUMNS)} is required")
    header_ln, header = rows[0]
    cmap = _column_map(header, p, header_ln)
    data_rows = rows[1:]
    if len(data_rows) < 2:
        raise ValueError(f"{p}: {len(data_rows)} data row(s): at least 2 are required")

    ncol = len(header)
    out = {c: np.empty(len(data_rows)) for c in CSV_COLUMNS}
    for k, (ln, r) in enumerate(data_rows):
        if len(r) != ncol:
            raise ValueError(f"{p}: line {ln}: {len(r)} cell(s): the header has {ncol} columns")
        for canon, (i, scale) in cmap.items():
            cell = r[i].strip()
            try:
                v = float(cell)
            except ValueError:
                raise ValueError(
                    f"{p}: line {ln}: column {header[i].strip()!r}: {cell!r} is not a number"
                ) from None
            if not math.isfinite(v):
                raise ValueError(
                    f"{p}: line {ln}: column {header[i].strip()!r}: {cell!r} is out of range: "
                    "must be finite (no NaN or inf)"
                )
            out[canon][k] = v * scale
    x = out["distance_m"]
    d = np.diff(x)
    if np.any(d <= 0.0):
        k = int(np.flatnonzero(d <= 0.0)[0]) + 1
        raise ValueError(
            f"{p}: line {data_rows[k][0]}: distance {float(x[k])!r} m is not greater than the previous "
            f"{float(x[k - 1])!r} m: distance must be strictly increasing"
        )
    return IrregularityProfile(x, *(out[c] for c in _PROFILE_FIELDS), b_m=b_m)


def write_irregularity_csv(path: str | os.PathLike, profile: IrregularityProfile) -> None:
    """Write `profile` as CSV in metres (columns CSV_COLUMNS), atomically (temp file + os.replace)."""
    if not isinstance(profile, IrregularityProfile):
        raise ValueError(f"profile={type(profile).__name__} is out of range: must be an IrregularityProfile")
    target = Path(path)
    directory = target.parent if str(target.parent) else Path(".")
    if not directory.is_dir():
        raise ValueError(f"{target}: directory {str(directory)!r} does not exist")
    cols = [profile.x_m] + [getattr(profile, f) for f in _PROFILE_FIELDS]
    buf = io.StringIO(newline="")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for row in zip(*cols):
        w.writerow([repr(float(v)) for v in row])
    atomic_write_text(target, buf.getvalue())
