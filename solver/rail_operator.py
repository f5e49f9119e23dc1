"""Settlement -> rail profile as a precomputed polyphase convolution (batched, numba).

:func:`solver.rail_deformation.rail_profile_from_settlement` solves the rail-fastener-slab-mortar
stack (docs/model.md, 'Settlement to rail deformation') afresh for every profile, a dense
Cholesky over all fasteners: 9-17 ms for 180 m, 0.4-1 s for 1,280 m and 10 s for 4,080 m
at dx = 0.5 m. The map is linear in the settlement samples z, and on a grid whose spacing dx is
commensurate with the fastener spacing l_f it commutes with a shift by one period of p samples
(p dx = q l_f), apart from the finite rail's ends. So it is a polyphase convolution (Crochiere &
Rabiner, *Multirate Digital Signal Processing*, 1983, ch. 3; Vaidyanathan, *Multirate Systems and
Filter Banks*, 1993, ch. 4), one kernel per grid phase:

    rail_i = sum_m z_m K_{phase(m)}[i - m],   phase(m) = m mod p,   |i - m| <= L,

z (m, positive downward) the settlement samples, rail (m) the rail profile at the same samples,
K_r[d] (dimensionless, m of rail per m of settlement) the rail at sample m + d for z = 1 at one
sample m = r (mod p) and 0 at all others. That unit sample is a hat of half-width dx, since the
solver takes z as the piecewise-linear interpolant of the samples, falling to zero one step
beyond the grid ends; a convolution whose inputs stop at the grid ends assumes the same.

Kernels. Each K_r is read off the exact solver: one call per phase on a grid of
2 H + p samples, H = 36 / (beta_min dx), with the unit sample in the middle (beta_min: the
slowest decay rate of the coupled rail-slab system, :attr:`TrackStack.beta_min_per_m`). The
kernels decay as exp(-beta_min |d| dx); they are kept out to the last tap above 1e-9 of the peak
plus ln(1e3) / (beta_min dx) samples, i.e. to where the envelope falls below 1e-12 of its peak,
and set to zero beyond (L = 53, 107 taps, 26.5 m each side for the defaults at dx = 0.5 m). Below
~1e-11 of the peak the taps carry the solver's own rounding (about 2e-11 of the peak on this
grid; it grows with the rail's length), so the tail is extrapolated, not read.

Agreement with the solver (tests/test_rail_operator.py, |difference| / max|z|, smooth and
rough profiles). Interior: <= 6e-11 on grids up to 100 m, i.e. the solver's own rounding, which
grows with the rail's length (~l_r^4: 1e-8 at 500 m, up to 3e-7 at 1,280 m, where the solver with
a 12 m instead of a 9.6 m margin differs from itself by as much). Ends: the solver's rail is
finite, simply supported a margin 10 / beta_min (9.6 m) beyond each grid end, the convolution's
rail infinite; the end's correction crosses the margin twice, exp(-2 * 10) = 2e-9 at most with
beta_min; measured <= 1.5e-10 within L samples of the ends (the zero settlement beyond the grid
ends is the same in both).

Grid convention: samples at x_i = x0_m + i dx_m (absolute coordinates, m), fasteners at
fastener_offset_m + j l_f (absolute, as in :func:`rail_profile_from_settlement`). Only
(x0_m - fastener_offset_m) mod l_f matters; a grid that starts elsewhere needs its own operator.

Cost: the sum runs in a numba kernel (the project's :func:`solver.config.jit` options, no
fastmath) over 64-byte aligned buffers, four input samples per pass over the kernel, so each
output is loaded and stored once per four multiply-adds: ~11 ns per sample at dx = 0.5 m on one
core (28 us in the kernel, 30 us per call for 2,560 samples), linear in the samples and in the
lines of a batch. Measured and slower on the same line: np.convolve per phase, 294 us; scipy's
rfft + irfft pair alone, before any kernel is applied, 32 us (17 us per line in batches of 12).
Building the operator costs p solver calls on ~72 m of track: 0.02-0.3 s at dx = 0.5 m, 2 s at
0.05 m, 20 s at 0.01 m.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .config import jit
from .params import TrackParams
from .rail_deformation import TrackStack, rail_profile_from_settlement
from .validation import check_finite, check_range

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = [
    "MAX_PERIOD",
    "KERNEL_TRUNCATION",
    "RailDeformationOperator",
    "grid_period",
]

#: Largest period (samples) accepted: p kernels of 2 L + 1 taps are stored.
MAX_PERIOD = 240
#: Relative tolerance of "p dx is a multiple of l_f".
PERIOD_RTOL = 1e-9
#: Kernels are cut where their envelope falls below this fraction of their peak.
KERNEL_TRUNCATION = 1e-12
#: Last level read directly from the solver's response (well above its rounding, ~2e-11).
KERNEL_ANCHOR = 1e-9
#: Half-width of the grid the kernels are read from, in decay lengths 1 / beta_min.
KERNEL_WINDOW_DECAY_LENGTHS = 36.0
#: Range of dx_m (m): below 0.01 m the constructor's solves grow as dx^-3 (p solves of 1/dx).
DX_RANGE_M = (0.01, 5.0)
#: Input samples per pass of the kernel loop.
_GROUP = 4
_F64 = np.dtype(np.float64)


def grid_period(dx_m: float, fastener_spacing_m: float) -> int:
    """Smallest p >= 1 with p dx_m a multiple of fastener_spacing_m (relative tolerance 1e-9).

    0.5 m or 0.6 m on 0.6 m fasteners: p = 6 (3 m) or 1. Raises ValueError if p > MAX_PERIOD.
    """
    dx = check_range("dx_m", dx_m, 0.0, None, low_inclusive=False)
    lf = check_range("fastener_spacing_m", fastener_spacing_m, 0.0, None, low_inclusive=False)
    for p in range(1, MAX_PERIOD + 1):
        q = p * dx / lf
        k = round(q)
        if k >= 1 and abs(q - k) <= PERIOD_RTOL * q:
            return p
    raise ValueError(
        f"dx_m={dx_m!r} and fastener_spacing_m={fastener_spacing_m!r} are not commensurate: the "
        f"rule is p * dx_m = k * fastener_spacing_m (relative tolerance {PERIOD_RTOL:g}) for "
        f"integers k >= 1 and p <= {MAX_PERIOD}; choose dx_m = k * fastener_spacing_m / p"
    )


def _aligned_zeros(shape: tuple[int, ...]) -> np.ndarray:
    """np.zeros(shape) starting on a 64-byte boundary (the kernel loop's vector loads)."""
    size = int(np.prod(shape))
    raw = np.zeros(size + 8)
    lead = ((64 - raw.ctypes.data % 64) % 64) // 8
    return raw[lead : lead + size].reshape(shape)


@jit
def _polyphase_apply(z: np.ndarray, kg: np.ndarray, period: int, set_step: int, half_width: int,
                     out: np.ndarray) -> int:
    """out[r, i] = sum_m z[r, m] K_{m mod p}[i - m + L] with the kernels grouped four by four.

    kg[s, g, t] = K_{(s set_step + g) mod p}[t - g]: the kernels of the four inputs j..j+3 of a
    group starting at phase s set_step, each shifted by its offset g inside the group (zero
    outside), so buf[j + t] += sum_g z[j + g] kg[s, g, t] adds the whole group in one pass.
    Returns -1, or the first row containing a non-finite value (its output is then not written).
    """
    m, n = z.shape
    tg = kg.shape[2]
    raw = np.empty(n + tg + 12)
    lead = ((64 - raw.ctypes.data % 64) % 64) // 8  # buf 64-byte aligned, like kg (5-20 % faster)
    buf = raw[lead : lead + n + tg + 4]
    for r in range(m):
        buf[:] = 0.0
        zr = z[r]
        bad = 0.0
        for j in range(0, n, 4):
            z0 = zr[j]
            z1 = zr[j + 1] if j + 1 < n else 0.0
            z2 = zr[j + 2] if j + 2 < n else 0.0
            z3 = zr[j + 3] if j + 3 < n else 0.0
            bad += (z0 - z0) + (z1 - z1) + (z2 - z2) + (z3 - z3)  # nan iff some value is inf/nan
            k = kg[(j % period) // set_step]
            k0 = k[0]
            k1 = k[1]
            k2 = k[2]
            k3 = k[3]
            b = buf[j : j + tg]
            for t in range(tg):
                b[t] = b[t] + z0 * k0[t] + z1 * k1[t] + z2 * k2[t] + z3 * k3[t]
        if not bad == 0.0:
            return r
        o = out[r]
        for i in range(n):
            o[i] = buf[half_width + i]
    return -1


class RailDeformationOperator:
    """Precomputed linear map settlement z -> rail profile on an evenly spaced grid (m, down +).

    ``RailDeformationOperator(track, dx_m, x0_m=0.0, fastener_offset_m=0.0).apply(z)`` equals
    ``rail_profile_from_settlement(x, z, **op.reference_kwargs).rail_z_m`` on the grid
    x = x0_m + dx_m * arange(n_x) (see the module docstring for the equation, the kernels and the
    measured agreement: <= 6e-11 of max|z| in the interior of grids up to 100 m, <= 1.5e-10
    within L samples of the ends).

    track: the stack exactly as :func:`solver.excitation.build_excitation` passes it
    (rail_EI_vertical_Nm2, fastener_kz_N_m, fastener_spacing_m, slab_EI_Nm2, layer_k_N_m2;
    two rails per slab, the solver's default margin); default ``TrackParams()``.
    dx_m: grid spacing (m), 0.01 to 5, commensurate with the fastener spacing (period
    p = :func:`grid_period`, at most 240 samples). x0_m: the grid's first sample (m);
    fastener_offset_m: a fastener's position (m), fasteners at fastener_offset_m + j l_f.
    Building costs p solves of ~72 m of track (0.02-0.3 s for the defaults at dx = 0.5 m).
    """

    def __init__(
        self,
        track: TrackParams | None = None,
        dx_m: float = 0.5,
        *,
        x0_m: float = 0.0,
        fastener_offset_m: float = 0.0,
    ) -> None:
        if track is None:
            track = TrackParams()
        if not isinstance(track, TrackParams):
            raise TypeError(f"track is a {type(track).__name__}: must be a solver.params.TrackParams")
        self._track = track
        self._dx = check_range("dx_m", dx_m, *DX_RANGE_M)
        self._x0 = check_finite("x0_m", x0_m)
        self._offset = check_finite("fastener_offset_m", fastener_offset_m)
        self._stack = TrackStack(
            rail_EI_Nm2=track.rail_EI_vertical_Nm2,
            fastener_stiffness_N_m=track.fastener_kz_N_m,
            fastener_spacing_m=track.fastener_spacing_m,
            slab_EI_Nm2=track.slab_EI_Nm2,
            mortar_modulus_N_m2=track.layer_k_N_m2,
        )
        self._p = grid_period(self._dx, track.fastener_spacing_m)
        self._kernels, self._tail = self._read_kernels()
        self._half = (self._kernels.shape[1] - 1) // 2
        self._set_step, self._grouped = self._group_kernels(self._kernels, self._p)
        self._kernels.setflags(write=False)

    # ------------------------------------------------------------------ construction
    def _read_kernels(self) -> tuple[np.ndarray, float]:
        """(K[r, L + d], tail): the kernels read off the exact solver, one unit sample per phase,
        truncated at L (see the module docstring), and the largest cut tap relative to the peak."""
        p, dx = self._p, self._dx
        beta = self._stack.beta_min_per_m
        h = int(math.ceil(KERNEL_WINDOW_DECAY_LENGTHS / (beta * dx)))
        c = p * int(math.ceil(h / p))  # the unit samples at c .. c + p - 1: phases 0 .. p - 1
        x = self._x0 + dx * np.arange(c + p + h)
        raw = np.empty((p, 2 * h + 1))
        kw = self.reference_kwargs
        for r in range(p):
            z = np.zeros(x.size)
            z[c + r] = 1.0
            rail = rail_profile_from_settlement(x, z, **kw).rail_z_m
            raw[r] = rail[c + r - h : c + r + h + 1]
        env = np.max(np.abs(raw), axis=0)
        env = np.maximum(env, env[::-1]) / env.max()  # symmetric envelope, relative to the peak
        dist = np.abs(np.arange(-h, h + 1))
        anchor = int(dist[env >= KERNEL_ANCHOR].max())
        half = int(math.ceil(anchor + math.log(KERNEL_ANCHOR / KERNEL_TRUNCATION) / (beta * dx)))
        half = min(half, h)
        tail = float(env[dist > half].max()) if half < h else 0.0
        return np.ascontiguousarray(raw[:, h - half : h + half + 1]), tail

    @staticmethod
    def _group_kernels(k: np.ndarray, p: int) -> tuple[int, np.ndarray]:
        """kg[s, g, t] = K_{(s step + g) mod p}[t - g] for the group phases s step, step = gcd(4, p);
        t padded to a multiple of 4."""
        step = math.gcd(_GROUP, p)
        n_taps = k.shape[1]
        tg = -(-(n_taps + _GROUP - 1) // _GROUP) * _GROUP
        kg = _aligned_zeros((p // step, _GROUP, tg))
        for s in range(p // step):
            for g in range(_GROUP):
                kg[s, g, g : g + n_taps] = k[(s * step + g) % p]
        return step, kg

    # ------------------------------------------------------------------ properties
    @property
    def track(self) -> TrackParams:
        return self._track

    @property
    def stack(self) -> TrackStack:
        """The rail-fastener-slab-mortar parameters the kernels were computed for."""
        return self._stack

    @property
    def dx_m(self) -> float:
        return self._dx

    @property
    def x0_m(self) -> float:
        return self._x0

    @property
    def fastener_offset_m(self) -> float:
        return self._offset

    @property
    def period(self) -> int:
        """p: samples per period of the grid relative to the fasteners."""
        return self._p

    @property
    def half_width(self) -> int:
        """L: each kernel spans sample offsets -L .. L."""
        return self._half

    @property
    def kernel_length(self) -> int:
        """2 L + 1 taps per kernel."""
        return 2 * self._half + 1

    @property
    def kernels(self) -> np.ndarray:
        """(p, 2 L + 1), read-only: kernels[r, L + d] = K_r[d], rail at sample m + d per unit z at
        sample m, m = r (mod p)."""
        return self._kernels

    @property
    def truncated_tail(self) -> float:
        """Largest |K| beyond the cut relative to the peak, as read from the solver (its rounding)."""
        return self._tail

    @property
    def reference_kwargs(self) -> dict[str, float]:
        """Keyword arguments of :func:`rail_profile_from_settlement` for the same stack and fasteners."""
        s = self._stack
        return {
            "rail_EI_Nm2": s.rail_EI_Nm2,
            "fastener_stiffness_N_m": s.fastener_stiffness_N_m,
            "fastener_spacing_m": s.fastener_spacing_m,
            "slab_EI_Nm2": s.slab_EI_Nm2,
            "mortar_modulus_N_m2": s.mortar_modulus_N_m2,
            "fastener_offset_m": self._offset,
        }

    @property
    def kernel_args(self) -> tuple[np.ndarray, int, int, int]:
        """(grouped kernels, period, set step, half width): the arguments after ``z`` of the
        numba kernel :func:`_polyphase_apply` (``_polyphase_apply(z2d, *op.kernel_args, out2d)``,
        returns -1 or the first row with a non-finite value), for callers that apply the map
        inside their own kernels; the same arithmetic as :meth:`apply`."""
        return self._grouped, self._p, self._set_step, self._half

    def grid(self, n_x: int) -> np.ndarray:
        """The grid x0_m + dx_m * arange(n_x) (m) that :meth:`apply` assumes."""
        return self._x0 + self._dx * np.arange(int(n_x))

    def __repr__(self) -> str:
        return (
            f"RailDeformationOperator(dx_m={self._dx!r}, x0_m={self._x0!r}, "
            f"fastener_offset_m={self._offset!r}, period={self._p}, kernel_length={self.kernel_length})"
        )

    # ------------------------------------------------------------------ application
    def apply(self, z: ArrayLike, out: np.ndarray | None = None) -> np.ndarray:
        """Rail profile (m) for the settlement samples z (m) on the grid x0_m + dx_m * arange(n_x).

        z: shape (n_x,) or (m, n_x), n_x >= 2, finite; each row one line on the same grid.
        Returns the same shape: rail_i = sum_m z_m K_{m mod p}[i - m]. ``out`` (float64,
        C-contiguous, z's shape) receives the result; it may be z itself (in place).
        """
        a = z if type(z) is np.ndarray else np.asarray(z)
        if a.dtype is not _F64 and a.dtype != _F64:
            if a.dtype.kind not in "biuf":
                raise ValueError(f"z has dtype {a.dtype}: must be real (float)")
            a = a.astype(np.float64)
        shape = a.shape
        if len(shape) == 1:
            z2 = a.reshape(1, shape[0])
        elif len(shape) == 2:
            z2 = a
        else:
            raise ValueError(f"z has shape {shape}: must be (n_x,) or (m, n_x)")
        if shape[-1] < 2:
            raise ValueError(f"z has shape {shape}: must have n_x >= 2 samples")
        if not z2.flags.c_contiguous:
            z2 = np.ascontiguousarray(z2)
        if out is None:
            res = np.empty(shape)
        else:
            if not (
                isinstance(out, np.ndarray)
                and out.shape == shape
                and out.dtype == np.float64
                and out.flags.c_contiguous
                and out.flags.writeable
            ):
                raise ValueError(
                    f"out must be a writeable C-contiguous float64 array of shape {shape}"
                )
            res = out
            if res.ctypes.data != z2.ctypes.data and np.may_share_memory(res, z2):
                z2 = z2.copy()  # a partial overlap: rows would be overwritten before they are read
        bad = _polyphase_apply(z2, self._grouped, self._p, self._set_step, self._half,
                               res if res.ndim == 2 else res.reshape(z2.shape))
        if bad >= 0:
            row = z2[bad]
            v = float(row[~np.isfinite(row)][0])
            where = f" (row {bad})" if len(shape) == 2 else ""
            raise ValueError(f"z contains {v!r}{where}: all values must be finite")
        return res

    __call__ = apply
