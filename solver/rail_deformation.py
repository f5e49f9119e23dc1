"""Static rail deformation caused by tunnel settlement (docs/model.md, 'Settlement to rail deformation'), analytical.

Model (z positive downward, SI units). Per unit settlement nothing else loads the track
(self-weight and wheel loads are linear and superpose), so the stack is:

* ``rails_per_slab`` identical rails (n, default 2), each a beam of bending stiffness E_r I_r and
  length l_r, simply supported at both ends, carried by M discrete fasteners at x_j (spacing l_f);
* each fastener a spring k_f between the rail and the slab;
* the track slab an Euler beam E_s I_s on a Winkler mortar layer of modulus k_m (N/m per m)
  whose base is displaced by the settlement Z(x) of the segment (imposed, no feedback).

Derivation
----------
1. Rail. F_j (N, positive = pulling the rail down) is the force fastener j exerts on one rail.
   Simply supported beam: z_r,i = sum_j R_ij F_j, R from the two formulas of docs/model.md,
   'Settlement to rail deformation' (see :func:`simply_supported_influence`); the same R
   evaluated at any x gives the rail between the fasteners (cubic between load points, the beam's own deflection shape).
2. Slab. E_s I_s w'''' + k_m (w - Z) = q with q = -n sum_j F_j delta(x - x_j) (the reactions of
   the fasteners of n rails). With the infinite-beam Green's function (Hetenyi)
   G(u) = beta/(2 k_m) exp(-beta|u|)(cos beta u + sin beta|u|), beta = (k_m/(4 E_s I_s))^(1/4),
       w(x) = k_m int G(x - xi) Z(xi) dxi - n sum_j G(x - x_j) F_j = a(x) - n sum_j S(x, x_j) F_j.
3. Mortar integral, exactly. Z is the piecewise-linear interpolant of the grid samples,
   Z(x) = sum_m Z_m hat_m(x) (a sample's hat falls to 0 one step dx beyond the grid ends; zero
   beyond). Since hat = second difference of a ramp, with H2 = G * ramp (double antiderivative),
       K(u) = (G * hat)(u) = hat(u)/k_m + [D(u+dx) - 2 D(u) + D(u-dx)]/dx,
       D(u) = exp(-beta|u|)(cos beta u - sin beta|u|) / (4 k_m beta),
   and a(x) = k_m sum_m K(x - x_m) Z_m (exact; a uniform Z gives a = Z).
4. Compatibility F_j = k_f (w(x_j) - z_r,j) closes it:
       (R + n S + I/k_f) F = a(x_f),
   a symmetric positive-definite M x M system, solved once (Cholesky). Then
   rail_z(x) = R(x, x_f) F and slab_z(x) = a(x) - n S(x, x_f) F on the output grid.

The slab is treated as infinite (Z = 0 beyond the grid); the rail spans the grid plus a margin
(default 10 / beta_min, beta_min the slowest decay rate of the coupled rail-slab system), rounded
outward to whole fastener bays with the rail ends half a bay beyond the end fasteners, so the
simply supported ends see a negligible (< 1e-4 relative) response.

Numerics: R + n S + I/k_f has condition ~ (l_r/l_f)^4 (3e8 for a 225 m rail), harmless in double
precision for sections up to a few km (200 m at 0.1 m: ~30 ms; 1 km: ~0.3 s). The model is linear:
no fastener gap or tension limit. Checked against an independent FE model of the same stack
(tests/reference/fe_beam.py: 6e-8 A at s = 10 m with h = l_f/4, converging as h^4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg

from .settlement import SettlementProfile, sample_on_grid
from .validation import check_finite as _check_finite
from .validation import check_positive as _check_positive

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = [
    "DEFAULT_RAIL_EI_NM2",
    "DEFAULT_SLAB_EI_NM2",
    "TrackStack",
    "RailDeformation",
    "RailLayout",
    "rail_layout",
    "simply_supported_influence",
    "winkler_green",
    "winkler_hat_kernel",
    "rail_profile_from_settlement",
    "rail_profile_for",
    "validate_grid",
]

#: CHN60 rail, vertical bending: E = 2.059e11 Pa, I_y = 3.217e-5 m^4.
DEFAULT_RAIL_EI_NM2 = 2.059e11 * 3.217e-5
#: Track slab, E = 3.25e10 Pa, rectangular 2.6 m wide x 0.3 m thick: E b h^3 / 12.
DEFAULT_SLAB_EI_NM2 = 3.25e10 * 2.6 * 0.3**3 / 12.0
#: Default margin in units of the slowest decay length 1/beta_min.
MARGIN_DECAY_LENGTHS = 10.0


# --------------------------------------------------------------------------- validation
def validate_grid(x_m: ArrayLike, settlement_z_m: ArrayLike) -> tuple[np.ndarray, np.ndarray, float]:
    """Check an evenly spaced grid and its settlement samples; return (x, z, dx).

    x_m: 1-D, >= 2 points, finite, strictly increasing, spacing constant to 1e-6 relative.
    settlement_z_m: same shape, finite.
    """
    if np.ndim(x_m) != 1:
        raise ValueError(f"x_m has shape {np.shape(x_m)}: must be a 1-D array")
    x = np.asarray(x_m, dtype=float)
    if x.size < 2:
        raise ValueError(f"x_m has {x.size} points: must have at least 2")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"x_m contains {x[~np.isfinite(x)][0]!r}: all values must be finite")
    d = np.diff(x)
    dx = (x[-1] - x[0]) / (x.size - 1)
    if not dx > 0.0 or not np.all(d > 0.0):
        raise ValueError("x_m is not strictly increasing: must be an increasing, evenly spaced grid")
    dev = float(np.max(np.abs(d - dx)))
    if dev > 1e-6 * dx:
        raise ValueError(
            f"x_m spacing varies by {dev:.3g} m around dx={dx:.6g} m: must be evenly spaced "
            f"(deviation <= 1e-6 dx)"
        )
    if np.ndim(settlement_z_m) != 1 or np.shape(settlement_z_m)[0] != x.size:
        raise ValueError(
            f"settlement_z_m has shape {np.shape(settlement_z_m)}: must be 1-D with the length of "
            f"x_m ({x.size})"
        )
    z = np.asarray(settlement_z_m, dtype=float)
    if not np.all(np.isfinite(z)):
        raise ValueError(f"settlement_z_m contains {z[~np.isfinite(z)][0]!r}: all values must be finite")
    return x, z, float(dx)


@dataclass(frozen=True)
class TrackStack:
    """Validated parameters of the rail-fastener-slab-mortar stack (SI units)."""

    rail_EI_Nm2: float = DEFAULT_RAIL_EI_NM2  # one rail, vertical bending E_r I_r
    fastener_stiffness_N_m: float = 60e6  # k_f, one fastener of one rail
    fastener_spacing_m: float = 0.6  # l_f
    slab_EI_Nm2: float = DEFAULT_SLAB_EI_NM2  # E_s I_s of the whole slab
    mortar_modulus_N_m2: float = 1.0e9  # k_m, N/m per m of track under the whole slab
    rails_per_slab: int = 2  # n rails on one slab, all seeing the same settlement

    def __post_init__(self) -> None:
        for name in (
            "rail_EI_Nm2",
            "fastener_stiffness_N_m",
            "fastener_spacing_m",
            "slab_EI_Nm2",
            "mortar_modulus_N_m2",
        ):
            object.__setattr__(self, name, _check_positive(name, getattr(self, name)))
        n = self.rails_per_slab
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"rails_per_slab={n!r} is out of range: must be an integer >= 1")
        object.__setattr__(self, "rails_per_slab", int(n))

    @property
    def beta_rail_per_m(self) -> float:
        """(k_f / l_f / (4 E_r I_r))^(1/4): rail on smeared fasteners over a rigid base."""
        k = self.fastener_stiffness_N_m / self.fastener_spacing_m
        return (k / (4.0 * self.rail_EI_Nm2)) ** 0.25

    @property
    def beta_slab_per_m(self) -> float:
        """(k_m / (4 E_s I_s))^(1/4): slab alone on the mortar."""
        return (self.mortar_modulus_N_m2 / (4.0 * self.slab_EI_Nm2)) ** 0.25

    @property
    def beta_min_per_m(self) -> float:
        """Slowest spatial decay rate |Re lambda| of the coupled rail-slab system.

        w ~ exp(lambda x), mu = lambda^4 solves (EI_r mu + k)(EI_s mu + n k + k_m) = n k^2,
        k = k_f / l_f (fasteners smeared).
        """
        k = self.fastener_stiffness_N_m / self.fastener_spacing_m
        n, er, es, km = self.rails_per_slab, self.rail_EI_Nm2, self.slab_EI_Nm2, self.mortar_modulus_N_m2
        mus = np.roots([er * es, er * (n * k + km) + es * k, k * km]).astype(complex)
        rates = []
        for mu in mus:
            r, phi = abs(mu) ** 0.25, np.angle(mu)
            for q in range(4):
                re = abs(r * math.cos((phi + 2.0 * math.pi * q) / 4.0))
                if re > 0.0:
                    rates.append(re)
        return float(min(rates + [self.beta_rail_per_m, self.beta_slab_per_m]))

    @property
    def default_margin_m(self) -> float:
        """MARGIN_DECAY_LENGTHS / beta_min (m)."""
        return MARGIN_DECAY_LENGTHS / self.beta_min_per_m


@dataclass(frozen=True)
class RailLayout:
    """Rail supports and fastener positions shared by the analytical and FE models."""

    rail_start_m: float
    rail_end_m: float
    fastener_x_m: np.ndarray

    @property
    def rail_length_m(self) -> float:
        return self.rail_end_m - self.rail_start_m


def rail_layout(
    x_first_m: float, x_last_m: float, fastener_spacing_m: float, margin_m: float, fastener_offset_m: float = 0.0
) -> RailLayout:
    """Fasteners at x = offset + j l_f covering [x_first - margin, x_last + margin].

    The rail ends lie half a bay beyond the end fasteners, l_r = M l_f, and at least margin_m
    beyond the grid on both sides.
    """
    lf = _check_positive("fastener_spacing_m", fastener_spacing_m)
    margin = _check_finite("margin_m", margin_m)
    if margin < 0.0:
        raise ValueError(f"margin_m={margin_m!r} is out of range: must be >= 0")
    off = _check_finite("fastener_offset_m", fastener_offset_m)
    j0 = math.floor((x_first_m - margin - off) / lf + 0.5)
    j1 = math.ceil((x_last_m + margin - off) / lf - 0.5)
    j1 = max(j1, j0)
    xf = off + lf * np.arange(j0, j1 + 1, dtype=float)
    return RailLayout(float(xf[0] - 0.5 * lf), float(xf[-1] + 0.5 * lf), xf)


@dataclass(frozen=True, eq=False)
class RailDeformation:
    """Static rail deformation over a settled track bed (z in m, positive downward).

    fastener_force_N: force of each fastener on ONE rail, F_j = k_f (slab_z - rail_z) at x_j,
    positive = pulling the rail down (spring in tension). Fasteners cover the rail
    [rail_start_m, rail_end_m], i.e. the grid plus the margin.
    """

    x_m: np.ndarray
    settlement_z_m: np.ndarray
    rail_z_m: np.ndarray
    slab_z_m: np.ndarray
    fastener_x_m: np.ndarray
    fastener_force_N: np.ndarray
    rail_start_m: float
    rail_end_m: float


# --------------------------------------------------------------------------- closed forms
def simply_supported_influence(x_eval_m: ArrayLike, x_load_m: ArrayLike, length_m: float, EI_Nm2: float) -> np.ndarray:
    """R[i, j] (m/N): deflection at x_eval[i] of a simply supported beam of length l under a unit
    load at x_load[j] (coordinates measured from the left support, 0 <= x <= l).

    x_i >= x_j: R = (l - x_j)/(6 EI l) [l/(l - x_j) (x_i - x_j)^3 + (2 l x_j - x_j^2) x_i - x_i^3]
    x_i <  x_j: R = x_i (l - x_j)/(6 EI l) (2 l x_j - x_j^2 - x_i^2)
    (the first is evaluated as [l (x_i - x_j)^3 + (l - x_j)((2 l x_j - x_j^2) x_i - x_i^3)]/(6 EI l),
    algebraically identical and finite for a load at the support x_j = l).
    """
    l = _check_positive("length_m", length_m)
    ei = _check_positive("EI_Nm2", EI_Nm2)
    xi = np.asarray(x_eval_m, dtype=float)[:, None]
    xj = np.asarray(x_load_m, dtype=float)[None, :]
    tol = 1e-9 * l
    for name, v in (("x_eval_m", xi), ("x_load_m", xj)):
        if v.size and not (np.all(np.isfinite(v)) and v.min() >= -tol and v.max() <= l + tol):
            raise ValueError(f"{name} spans [{v.min()!r}, {v.max()!r}]: must lie in [0, length_m={l!r}]")
    # both branches share b (c x_i - x_i^3)/(6 EI l); the x_i >= x_j branch adds (x_i - x_j)^3/(6 EI)
    b = l - xj
    bc = b * (2.0 * l * xj - xj * xj)
    r = (xi * bc - (xi * xi * xi) * b) / (6.0 * ei * l)
    d = np.maximum(xi - xj, 0.0)
    r += d * d * d / (6.0 * ei)
    return r


def _simply_supported_slope(x_eval: np.ndarray, x_load: np.ndarray, l: float, ei: float) -> np.ndarray:
    """dR/dx_i (rad/N), the derivative of :func:`simply_supported_influence` in x_eval."""
    xi = x_eval[:, None]
    xj = x_load[None, :]
    b = l - xj
    bc = b * (2.0 * l * xj - xj * xj)
    t = (bc - (3.0 * xi * xi) * b) / (6.0 * ei * l)
    d = np.maximum(xi - xj, 0.0)
    t += d * d / (2.0 * ei)
    return t


def _hermite_eval(nodes: np.ndarray, w: np.ndarray, t: np.ndarray, xq: np.ndarray) -> np.ndarray:
    """Cubic Hermite interpolation of (w, dw/dx) given at increasing nodes, evaluated at xq."""
    e = np.clip(np.searchsorted(nodes, xq, side="right") - 1, 0, nodes.size - 2)
    h = nodes[e + 1] - nodes[e]
    s = (xq - nodes[e]) / h
    s2, s3 = s * s, s * s * s
    return (
        (1.0 - 3.0 * s2 + 2.0 * s3) * w[e]
        + (s - 2.0 * s2 + s3) * h * t[e]
        + (3.0 * s2 - 2.0 * s3) * w[e + 1]
        + (s3 - s2) * h * t[e + 1]
    )


def winkler_green(u_m: ArrayLike, beta_per_m: float, k_N_m2: float) -> np.ndarray:
    """Hetenyi: deflection (m/N) of an infinite beam on a Winkler bed at distance u from a unit
    load, G(u) = beta/(2k) exp(-beta|u|)(cos beta u + sin beta|u|)."""
    bu = beta_per_m * np.abs(np.asarray(u_m, dtype=float))
    return beta_per_m / (2.0 * k_N_m2) * np.exp(-bu) * (np.cos(bu) + np.sin(bu))


def _d_term(u: np.ndarray, beta: float, k: float) -> np.ndarray:
    bu = beta * np.abs(u)
    return np.exp(-bu) * (np.cos(bu) - np.sin(bu)) / (4.0 * k * beta)


def winkler_hat_kernel(u_m: ArrayLike, dx_m: float, beta_per_m: float, k_N_m2: float) -> np.ndarray:
    """K(u) = (G * hat)(u) (m/N per m): response of the infinite Winkler beam at distance u
    to a unit hat-shaped distributed load of half-width dx (peak 1 N/m),
    K(u) = hat(u)/k + [D(u+dx) - 2 D(u) + D(u-dx)]/dx, D(u) = e^(-beta|u|)(cos beta u - sin beta|u|)/(4 k beta).
    """
    u = np.asarray(u_m, dtype=float)
    hat = np.clip(1.0 - np.abs(u) / dx_m, 0.0, None)
    d2 = _d_term(u + dx_m, beta_per_m, k_N_m2) - 2.0 * _d_term(u, beta_per_m, k_N_m2) + _d_term(
        u - dx_m, beta_per_m, k_N_m2
    )
    return hat / k_N_m2 + d2 / dx_m


#: kernels are truncated beyond WINDOW_DECAY_LENGTHS / beta (exp(-24) = 4e-11 relative)
WINDOW_DECAY_LENGTHS = 24.0


def _window(dx: float, beta: float, n_grid: int) -> int:
    return int(min(math.ceil(WINDOW_DECAY_LENGTHS / (beta * dx)) + 1, n_grid + 1))


def _point_loads_response_on_grid(
    x0: float, dx: float, n: int, xf: np.ndarray, lf: float, F: np.ndarray, beta: float, km: float
) -> np.ndarray:
    """sum_j G(x_i - x_j) F_j on the grid x_i = x0 + i dx, for evenly spaced x_j (windowed)."""
    xg = x0 + dx * np.arange(n)
    w = int(min(math.ceil(WINDOW_DECAY_LENGTHS / (beta * lf)) + 1, xf.size))
    centre = np.rint((xg - xf[0]) / lf).astype(np.int64)
    idx = centre[:, None] + np.arange(-w, w + 1)[None, :]
    valid = (idx >= 0) & (idx < xf.size)
    idc = np.clip(idx, 0, xf.size - 1)
    g = winkler_green(xg[:, None] - xf[idc], beta, km)
    return np.sum(np.where(valid, g * F[idc], 0.0), axis=1)


def _mortar_response_at(xq: np.ndarray, x0: float, dx: float, z: np.ndarray, beta: float, km: float) -> np.ndarray:
    """a(x_q) = k_m sum_m K(x_q - x_m) Z_m at arbitrary points (windowed, exact to ~1e-13)."""
    n = z.size
    w = _window(dx, beta, n)
    centre = np.rint((xq - x0) / dx).astype(np.int64)
    idx = centre[:, None] + np.arange(-w, w + 1)[None, :]
    valid = (idx >= 0) & (idx < n)
    idc = np.clip(idx, 0, n - 1)
    u = xq[:, None] - (x0 + idc * dx)
    kern = winkler_hat_kernel(u, dx, beta, km)
    return km * np.sum(np.where(valid, kern * z[idc], 0.0), axis=1)


def _mortar_response_on_grid(dx: float, z: np.ndarray, beta: float, km: float) -> np.ndarray:
    """a(x_i) on the grid itself: discrete convolution with the sampled kernel."""
    n = z.size
    w = _window(dx, beta, n)
    kern = km * winkler_hat_kernel(dx * np.arange(-w, w + 1), dx, beta, km)
    return np.convolve(z, kern, mode="full")[w : w + n]


# --------------------------------------------------------------------------- public solver
def rail_profile_from_settlement(
    x_m: ArrayLike,
    settlement_z_m: ArrayLike,
    *,
    rail_EI_Nm2: float = DEFAULT_RAIL_EI_NM2,
    fastener_stiffness_N_m: float = 60e6,
    fastener_spacing_m: float = 0.6,
    slab_EI_Nm2: float = DEFAULT_SLAB_EI_NM2,
    mortar_modulus_N_m2: float = 1.0e9,
    rails_per_slab: int = 2,
    margin_m: float | None = None,
    fastener_offset_m: float = 0.0,
) -> RailDeformation:
    """Rail profile over the settlement Z sampled on the evenly spaced grid x_m (see module doc).

    Solves (R + n S + I/k_f) F = a(x_f); rail_z = R(x, x_f) F, slab_z = a(x) - n S(x, x_f) F.
    Z is taken as the piecewise-linear interpolant of the samples, falling to zero one step beyond
    the grid ends. Fasteners at x = fastener_offset_m + j fastener_spacing_m; margin_m (m) of
    rail beyond each grid end, default 10 / beta_min (about 10 m for the defaults).
    """
    x, z, dx = validate_grid(x_m, settlement_z_m)
    stack = TrackStack(
        rail_EI_Nm2, fastener_stiffness_N_m, fastener_spacing_m, slab_EI_Nm2, mortar_modulus_N_m2, rails_per_slab
    )
    margin = stack.default_margin_m if margin_m is None else margin_m
    lay = rail_layout(x[0], x[-1], stack.fastener_spacing_m, margin, fastener_offset_m)
    xf = lay.fastener_x_m
    l_r, s0 = lay.rail_length_m, lay.rail_start_m
    n, kf = stack.rails_per_slab, stack.fastener_stiffness_N_m
    beta, km = stack.beta_slab_per_m, stack.mortar_modulus_N_m2
    x0 = float(x[0])

    # the system (R + n S + I/k_f) F = a
    uf = xf - s0
    R = simply_supported_influence(uf, uf, l_r, stack.rail_EI_Nm2)
    S = scipy.linalg.toeplitz(winkler_green(xf - xf[0], beta, km))  # evenly spaced fasteners
    A = R + n * S
    A[np.diag_indices_from(A)] += 1.0 / kf
    a = _mortar_response_at(xf, x0, dx, z, beta, km)
    if np.any(a):
        F = scipy.linalg.cho_solve(scipy.linalg.cho_factor(A, check_finite=False), a, check_finite=False)
    else:
        F = np.zeros_like(a)

    # fields on the output grid (grid points exactly x0 + i dx). Between load points the rail is
    # the exact cubic of R: Hermite interpolation of (R F, dR/dx F) at supports and fasteners.
    xg = x0 + dx * np.arange(x.size)
    un = np.concatenate(([0.0], uf, [l_r]))
    w_n = simply_supported_influence(un, uf, l_r, stack.rail_EI_Nm2) @ F
    t_n = _simply_supported_slope(un, uf, l_r, stack.rail_EI_Nm2) @ F
    rail_z = _hermite_eval(un, w_n, t_n, np.clip(xg - s0, 0.0, l_r))
    slab_z = _mortar_response_on_grid(dx, z, beta, km) - n * _point_loads_response_on_grid(
        x0, dx, x.size, xf, stack.fastener_spacing_m, F, beta, km
    )
    return RailDeformation(
        x_m=x.copy(),
        settlement_z_m=z.copy(),
        rail_z_m=rail_z,
        slab_z_m=slab_z,
        fastener_x_m=xf,
        fastener_force_N=F,
        rail_start_m=lay.rail_start_m,
        rail_end_m=lay.rail_end_m,
    )


def rail_profile_for(profile: SettlementProfile, x_m: ArrayLike, **stack) -> RailDeformation:
    """rail_profile_from_settlement(x_m, profile(x_m), **stack) for a SettlementProfile."""
    z = sample_on_grid(profile, x_m)
    return rail_profile_from_settlement(x_m, z, **stack)
