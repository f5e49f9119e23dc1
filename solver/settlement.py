"""Settlement profiles Z(x) of the tunnel invert.

Conventions: x (m) along the track, Z (m) vertical settlement, positive DOWNWARD
(a trough of depth A has Z = A > 0 at its bottom). Every profile is callable,
``profile(x_m) -> z_m``, works on scalars and arrays, and reports the interval
where it can be non-zero through :meth:`SettlementProfile.support`.

Profiles add up: ``CosineTrough(10, 0.1) + GaussianTrough(0.05, 4, 30)`` is a
:class:`CompositeProfile` whose value is the sum of its parts.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Iterable

import numpy as np

from .validation import check_nonnegative as _non_negative
from .validation import check_positive as _positive
from .validation import check_range as _range

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

#: |position| along the line (m) above which a 0.05 m profile grid loses float precision
MAX_POSITION_M = 1.0e6
#: longest trough wavelength (m): beyond 10 km a "trough" is regional subsidence
MAX_WAVELENGTH_M = 1.0e4

__all__ = [
    "SettlementProfile",
    "CosineTrough",
    "GaussianTrough",
    "SampledProfile",
    "CompositeProfile",
    "NoSettlement",
    "sample_on_grid",
]


# --------------------------------------------------------------------------- validation
def _as_x(x_m: ArrayLike) -> np.ndarray:
    x = np.asarray(x_m, dtype=float)
    if not np.all(np.isfinite(x)):
        bad = x[~np.isfinite(x)].ravel()[0]
        raise ValueError(f"x_m contains {bad!r}: all positions must be finite")
    return x


# --------------------------------------------------------------------------- base class
class SettlementProfile(ABC):
    """Settlement Z(x) (m, positive downward) of the tunnel invert along x (m)."""

    @abstractmethod
    def _evaluate(self, x: np.ndarray) -> np.ndarray:
        """Z at the finite float array x (same shape)."""

    @abstractmethod
    def support(self) -> tuple[float, float]:
        """(x_min, x_max) in m outside which Z = 0 (infinite bounds allowed).

        A profile that is zero everywhere returns the degenerate interval (0.0, 0.0).
        """

    def __call__(self, x_m: ArrayLike) -> np.ndarray:
        """Z(x_m) in m (downward positive); float array of the shape of x_m."""
        x = _as_x(x_m)
        return np.asarray(self._evaluate(x), dtype=float)

    def length_scale_m(self) -> float:
        """Shortest length over which the profile changes shape (m; inf if none): a
        sampling grid must resolve it (see :func:`solver.excitation.check_resolved`)."""
        return math.inf

    def is_zero(self) -> bool:
        """True if the profile is identically zero."""
        return False

    def extent(self, rel_tol: float = 1e-6) -> tuple[float, float]:
        """A finite interval (m) outside which |Z| <= rel_tol * max|Z|.

        Equals :meth:`support` for profiles of compact support; infinite-support profiles
        (Gaussian) override it.
        """
        _positive("rel_tol", rel_tol)
        return self.support()

    def __add__(self, other: "SettlementProfile") -> "CompositeProfile":
        if not isinstance(other, SettlementProfile):
            return NotImplemented
        return CompositeProfile((self, other))

    def __radd__(self, other: object):
        # lets sum([p1, p2, ...]) work (sum starts from the integer 0)
        if isinstance(other, (int, float)) and other == 0:
            return CompositeProfile((self,))
        return NotImplemented


# --------------------------------------------------------------------------- concrete profiles
@dataclass(frozen=True)
class CosineTrough(SettlementProfile):
    """Concave full-wave cosine trough of wavelength s and depth A, centred at x_c.

    Z = A/2 (1 - cos(2 pi (x - x0)/s)) for x0 <= x <= x0 + s, zero elsewhere, x0 = x_c - s/2.
    Z, dZ/dx are continuous; the curvature jumps from 0 to A/2 (2 pi/s)^2 at both ends.
    """

    wavelength_m: float
    depth_m: float
    centre_m: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "wavelength_m", _range("wavelength_m", self.wavelength_m, 0.0,
                                                        MAX_WAVELENGTH_M, low_inclusive=False))
        object.__setattr__(self, "depth_m", _non_negative("depth_m", self.depth_m))
        object.__setattr__(self, "centre_m", _range("centre_m", self.centre_m, -MAX_POSITION_M,
                                                    MAX_POSITION_M))

    def length_scale_m(self) -> float:
        return self.wavelength_m

    @property
    def start_m(self) -> float:
        """x0 = x_c - s/2, the left end of the trough (m)."""
        return self.centre_m - 0.5 * self.wavelength_m

    def _evaluate(self, x: np.ndarray) -> np.ndarray:
        xi = x - self.start_m
        inside = (xi >= 0.0) & (xi <= self.wavelength_m)
        z = 0.5 * self.depth_m * (1.0 - np.cos(2.0 * np.pi * xi / self.wavelength_m))
        return np.where(inside, z, 0.0)

    def support(self) -> tuple[float, float]:
        return (self.start_m, self.start_m + self.wavelength_m)

    def is_zero(self) -> bool:
        return self.depth_m == 0.0


@dataclass(frozen=True)
class GaussianTrough(SettlementProfile):
    """Peck (Gaussian) settlement trough of maximum depth A and inflection distance i.

    Z = A exp(-(x - x_c)^2 / (2 i^2)); non-zero everywhere, see :meth:`extent`.
    """

    depth_m: float
    inflection_m: float
    centre_m: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "depth_m", _non_negative("depth_m", self.depth_m))
        object.__setattr__(self, "inflection_m", _range("inflection_m", self.inflection_m, 0.0,
                                                        MAX_WAVELENGTH_M / 4, low_inclusive=False))
        object.__setattr__(self, "centre_m", _range("centre_m", self.centre_m, -MAX_POSITION_M,
                                                    MAX_POSITION_M))

    def length_scale_m(self) -> float:
        """4 i: the trough's width between its 2-sigma points."""
        return 4.0 * self.inflection_m

    def _evaluate(self, x: np.ndarray) -> np.ndarray:
        u = (x - self.centre_m) / self.inflection_m
        return self.depth_m * np.exp(-0.5 * u * u)

    def support(self) -> tuple[float, float]:
        if self.depth_m == 0.0:
            return (0.0, 0.0)
        return (-math.inf, math.inf)

    def extent(self, rel_tol: float = 1e-6) -> tuple[float, float]:
        """x_c -/+ i sqrt(2 ln(1/rel_tol)): where Z has fallen to rel_tol * A."""
        tol = _positive("rel_tol", rel_tol)
        if tol >= 1.0:
            raise ValueError(f"rel_tol={rel_tol!r} is out of range: must be in (0, 1)")
        if self.depth_m == 0.0:
            return (0.0, 0.0)
        half = self.inflection_m * math.sqrt(2.0 * math.log(1.0 / tol))
        return (self.centre_m - half, self.centre_m + half)

    def is_zero(self) -> bool:
        return self.depth_m == 0.0


@dataclass(frozen=True, eq=False)
class SampledProfile(SettlementProfile):
    """Measured/tabulated settlement: linear interpolation of (x_m, z_m).

    Z = linear interpolation of the samples for x_m[0] <= x <= x_m[-1], and Z = 0 outside
    (so Z jumps at the ends unless z_m[0] = z_m[-1] = 0). x_m strictly increasing, all finite,
    at least two samples.
    """

    x_m: np.ndarray
    z_m: np.ndarray

    def __post_init__(self) -> None:
        for name, v in (("x_m", self.x_m), ("z_m", self.z_m)):
            if np.ndim(v) != 1:
                raise ValueError(f"{name} has shape {np.shape(v)}: must be a 1-D array")
        try:
            x = np.array(self.x_m, dtype=float)
            z = np.array(self.z_m, dtype=float)
        except (TypeError, ValueError):
            raise ValueError("x_m, z_m are out of range: must be arrays of real numbers") from None
        if x.size < 2:
            raise ValueError(f"x_m has {x.size} samples: must have at least 2")
        if z.size != x.size:
            raise ValueError(f"z_m has {z.size} samples: must have as many as x_m ({x.size})")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"x_m contains {x[~np.isfinite(x)][0]!r}: all values must be finite")
        if not np.all(np.isfinite(z)):
            raise ValueError(f"z_m contains {z[~np.isfinite(z)][0]!r}: all values must be finite")
        dx = np.diff(x)
        if not np.all(dx > 0.0):
            k = int(np.argmax(~(dx > 0.0)))
            raise ValueError(
                f"x_m[{k + 1}]={x[k + 1]!r} is out of range: x_m must be strictly increasing "
                f"(must be > x_m[{k}]={x[k]!r})"
            )
        x.setflags(write=False)
        z.setflags(write=False)
        object.__setattr__(self, "x_m", x)
        object.__setattr__(self, "z_m", z)

    def _evaluate(self, x: np.ndarray) -> np.ndarray:
        return np.interp(x, self.x_m, self.z_m, left=0.0, right=0.0)

    def support(self) -> tuple[float, float]:
        if self.is_zero():
            return (0.0, 0.0)
        return (float(self.x_m[0]), float(self.x_m[-1]))

    def is_zero(self) -> bool:
        return not np.any(self.z_m)


@dataclass(frozen=True, eq=False)
class CompositeProfile(SettlementProfile):
    """Sum of several profiles: Z(x) = sum_k Z_k(x)."""

    parts: tuple = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if isinstance(self.parts, SettlementProfile):
            raise ValueError("parts=<a single profile> is out of range: must be a sequence of profiles")
        try:
            parts = tuple(self.parts)
        except TypeError:
            raise ValueError(f"parts={self.parts!r} is out of range: must be a sequence of profiles") from None
        flat: list[SettlementProfile] = []
        for k, p in enumerate(parts):
            if not isinstance(p, SettlementProfile):
                raise ValueError(f"parts[{k}]={p!r} is out of range: must be a SettlementProfile")
            if isinstance(p, CompositeProfile):
                flat.extend(p.parts)
            else:
                flat.append(p)
        object.__setattr__(self, "parts", tuple(flat))

    def _evaluate(self, x: np.ndarray) -> np.ndarray:
        z = np.zeros(x.shape, dtype=float)
        for p in self.parts:
            z = z + p._evaluate(x)
        return z

    def _union(self, bounds: Iterable[tuple[float, float]]) -> tuple[float, float]:
        lo, hi = math.inf, -math.inf
        for a, b in bounds:
            lo, hi = min(lo, a), max(hi, b)
        return (0.0, 0.0) if lo > hi else (lo, hi)

    def support(self) -> tuple[float, float]:
        return self._union(p.support() for p in self.parts if not p.is_zero())

    def length_scale_m(self) -> float:
        return min((p.length_scale_m() for p in self.parts if not p.is_zero()), default=math.inf)

    def extent(self, rel_tol: float = 1e-6) -> tuple[float, float]:
        _positive("rel_tol", rel_tol)
        return self._union(p.extent(rel_tol) for p in self.parts if not p.is_zero())

    def is_zero(self) -> bool:
        return all(p.is_zero() for p in self.parts)

    def __add__(self, other: SettlementProfile) -> "CompositeProfile":
        if not isinstance(other, SettlementProfile):
            return NotImplemented
        return CompositeProfile(self.parts + (other,))


@dataclass(frozen=True)
class NoSettlement(SettlementProfile):
    """Z(x) = 0 everywhere (support reported as the degenerate interval (0, 0))."""

    def _evaluate(self, x: np.ndarray) -> np.ndarray:
        return np.zeros(x.shape, dtype=float)

    def support(self) -> tuple[float, float]:
        return (0.0, 0.0)

    def is_zero(self) -> bool:
        return True


# --------------------------------------------------------------------------- helper
def sample_on_grid(profile: SettlementProfile, x_m: ArrayLike) -> np.ndarray:
    """Z_n = profile(x_n) on the 1-D, finite, strictly increasing grid x_m (m)."""
    if not isinstance(profile, SettlementProfile):
        raise ValueError(f"profile={profile!r} is out of range: must be a SettlementProfile")
    x = np.asarray(x_m, dtype=float)
    if x.ndim != 1 or x.size < 1:
        raise ValueError(f"x_m has shape {x.shape}: must be a non-empty 1-D array")
    x = _as_x(x)
    if x.size > 1 and not np.all(np.diff(x) > 0.0):
        raise ValueError("x_m is not strictly increasing: must be a strictly increasing grid")
    return profile(x)
