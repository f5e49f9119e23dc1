"""The wheels' input: the rail excitation of a run, from a settlement and an irregularity or
from profile arrays.

* :func:`run_geometry`: where a run over a settlement starts and how far the front wheelset
  travels (it starts ``lead_in_m`` before the settled region and the run ends when the rear
  wheelset is ``lead_out_m`` past it; over a measured irregularity alone, its recorded range);
* :func:`build_excitation`: on the run's grid (``SimulationParams.profile_dx_m``, checked to
  resolve the settlement: :func:`check_resolved`), settlement Z(x) -> rail profile by the
  rail-on-fasteners model (:mod:`solver.rail_deformation`) -> + random (German spectrum,
  :func:`solver.irregularity.sample_german`) or measured irregularity, left and right rail,
  tapered in from the run's start (raised cosine over ``taper_m``, so the run starts from the
  exact static equilibrium on a smooth track);
* :func:`checked_profiles`, :func:`profile_excitation`: rail profiles given as arrays (the
  input of :func:`solver.simulate.simulate_arrays`), each referred to the chord between its
  end values (:func:`chord_referenced`, as the fast evaluator refers them).

:func:`solver.simulate.simulate` builds its excitation here and integrates it
(:func:`solver.simulate.run`); :func:`solver.fast.fast_indices` judges the same excitation
with the fast evaluator.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .irregularity import IrregularityProfile, sample_german
from .model import CoupledModel
from .rail_deformation import rail_profile_from_settlement
from .settlement import SettlementProfile
from .validation import check_range

__all__ = ["Excitation", "run_geometry", "build_excitation", "check_resolved",
           "MIN_STEPS_PER_LENGTH_SCALE", "chord_referenced", "checked_profiles",
           "profile_excitation"]


@dataclass
class Excitation:
    """Vertical (rail profile incl. settlement-induced deformation) and lateral input per rail."""

    x0_m: float
    dx_m: float
    vertical_left_m: np.ndarray
    vertical_right_m: np.ndarray
    lateral_left_m: np.ndarray
    lateral_right_m: np.ndarray
    settlement_m: np.ndarray
    rail_settlement_m: np.ndarray

    @property
    def x_m(self) -> np.ndarray:
        return self.x0_m + self.dx_m * np.arange(self.vertical_left_m.size)


def _taper(x: np.ndarray, x0: float, length: float) -> np.ndarray:
    """Raised-cosine ramp from 0 at x0 to 1 at x0 + length."""
    if length <= 0:
        return (x >= x0).astype(float)
    u = np.clip((x - x0) / length, 0.0, 1.0)
    return 0.5 * (1 - np.cos(np.pi * u))


def run_geometry(model: CoupledModel, settlement: SettlementProfile,
                 irregularity: IrregularityProfile | None, distance_m: float | None,
                 x_start_m: float | None) -> tuple[float, float]:
    """(x of the front wheelset at t = 0, distance it travels) for a run over ``settlement``."""
    sim = model.params.simulation
    span = float(-model.wheelset_x_m.min())
    if settlement.is_zero():
        lo, hi = 0.0, 0.0
    else:
        lo, hi = settlement.extent()
    if x_start_m is None:
        if irregularity is not None and settlement.is_zero():
            x_start_m = float(irregularity.x_m[0])
        else:
            x_start_m = lo - sim.lead_in_m
    if distance_m is None:
        if irregularity is not None and settlement.is_zero():
            distance_m = float(irregularity.x_m[-1]) - x_start_m
        else:
            distance_m = (hi + sim.lead_out_m + span) - x_start_m
    check_range("distance_m", distance_m, 1.0, 1e5)
    return float(x_start_m), float(distance_m)


def build_excitation(model: CoupledModel, settlement: SettlementProfile, irregularity: Any,
                     seed: int | None, x_start_m: float, distance_m: float,
                     rail_deformation: bool = True) -> Excitation:
    """Sample settlement-induced rail profile + irregularity on the run's grid."""
    sim, tp = model.params.simulation, model.params.track
    dx = sim.profile_dx_m
    check_resolved(settlement, dx)
    n = int(np.ceil(distance_m / dx)) + 2
    x = x_start_m + dx * np.arange(n)
    z_settle = settlement(x)
    if rail_deformation and not settlement.is_zero():
        rd = rail_profile_from_settlement(
            x, z_settle, rail_EI_Nm2=tp.rail_EI_vertical_Nm2,
            fastener_stiffness_N_m=tp.fastener_kz_N_m, fastener_spacing_m=tp.fastener_spacing_m,
            slab_EI_Nm2=tp.slab_EI_Nm2, mortar_modulus_N_m2=tp.layer_k_N_m2)
        z_rail = np.asarray(rd.rail_z_m, float)
    else:
        z_rail = z_settle.copy()
    zeros = np.zeros(n)
    vl, vr, ll, lr = zeros, zeros, zeros, zeros
    if isinstance(irregularity, IrregularityProfile):
        # measured: zero outside the recorded range, tapered in from the run's start
        inside = (x >= irregularity.x_m[0]) & (x <= irregularity.x_m[-1])
        vl, vr, ll, lr = (np.zeros(n) for _ in range(4))
        a, b, c, d = irregularity.interpolate(x[inside])
        vl[inside], vr[inside], ll[inside], lr[inside] = a, b, c, d
        ramp = _taper(x, max(x_start_m, float(irregularity.x_m[0])), sim.taper_m)
        vl, vr, ll, lr = vl * ramp, vr * ramp, ll * ramp, lr * ramp
    elif irregularity not in (None, "none"):
        rng = np.random.default_rng(seed)
        prof = sample_german(float(x[-1] - x[0]), dx, irregularity, rng, x0_m=float(x[0]))
        vl, vr, ll, lr = (np.interp(x, prof.x_m, arr) for arr in
                          (prof.left_vertical_m, prof.right_vertical_m,
                           prof.left_lateral_m, prof.right_lateral_m))
        ramp = _taper(x, x_start_m, sim.taper_m)
        vl, vr, ll, lr = vl * ramp, vr * ramp, ll * ramp, lr * ramp
    return Excitation(x0_m=float(x[0]), dx_m=dx, vertical_left_m=z_rail + vl,
                      vertical_right_m=z_rail + vr, lateral_left_m=np.asarray(ll, float),
                      lateral_right_m=np.asarray(lr, float), settlement_m=z_settle,
                      rail_settlement_m=z_rail)


#: the profile grid must put at least this many steps on a settlement's shortest length scale
MIN_STEPS_PER_LENGTH_SCALE = 4


def check_resolved(settlement: SettlementProfile, profile_dx_m: float) -> None:
    """Raise unless the profile grid resolves the settlement: its shortest length scale (a
    cosine trough's wavelength, a Gaussian's 4 i) >= MIN_STEPS_PER_LENGTH_SCALE grid steps."""
    if settlement.is_zero():
        return
    scale = settlement.length_scale_m()
    need = MIN_STEPS_PER_LENGTH_SCALE * profile_dx_m
    if scale < need:
        raise ValueError(
            f"the settlement's shortest length scale ({scale:g} m, a cosine trough's wavelength_m or "
            f"4 x a Gaussian's inflection_m) is out of range: must be >= {MIN_STEPS_PER_LENGTH_SCALE} "
            f"profile grid steps = {need:g} m (SimulationParams.profile_dx_m = {profile_dx_m:g} m)")


def chord_referenced(profile_m: np.ndarray) -> np.ndarray:
    """Profile relative to the chord between its end values (last axis):
    u_j - u_0 - (u_{n-1} - u_0) j/(n - 1), as :class:`solver.fast.FastEvaluator` refers it
    (a uniform settlement or a constant grade excites nothing)."""
    u = np.asarray(profile_m, float)
    a = u[..., :1]
    b = u[..., -1:]
    return u - a - (b - a) * np.linspace(0.0, 1.0, u.shape[-1])


def _profile_array(name: str, value: Any, n: int | None) -> np.ndarray:
    """``value`` as a finite 1-D float array (of length ``n`` when given)."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} could not be converted to a float array") from None
    if a.ndim != 1:
        raise ValueError(f"{name} has shape {a.shape}: must be 1-D (n_x,)")
    if n is not None and a.size != n:
        raise ValueError(f"profile shapes differ: {name} has shape {a.shape}, "
                         f"vertical_left_m has ({n},)")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains non-finite values: must be finite")
    return a


def checked_profiles(vertical_left_m: Any, vertical_right_m: Any, lateral_left_m: Any = None,
                     lateral_right_m: Any = None) -> tuple[np.ndarray, ...]:
    """The four rail profiles as finite 1-D float arrays of one length n_x (vertical left,
    vertical right, lateral left, lateral right; a lateral one None = zeros); ValueError naming
    the profile otherwise."""
    zl = _profile_array("vertical_left_m", vertical_left_m, None)
    n_x = zl.size
    zr = _profile_array("vertical_right_m", vertical_right_m, n_x)
    yl = (np.zeros(n_x) if lateral_left_m is None
          else _profile_array("lateral_left_m", lateral_left_m, n_x))
    yr = (np.zeros(n_x) if lateral_right_m is None
          else _profile_array("lateral_right_m", lateral_right_m, n_x))
    return zl, zr, yl, yr


def profile_excitation(dx_m: float, zl: np.ndarray, zr: np.ndarray, yl: np.ndarray,
                       yr: np.ndarray) -> Excitation:
    """The excitation of profiles given as arrays (:func:`checked_profiles`), from x = 0 every
    ``dx_m``: each referred to its end chord (:func:`chord_referenced`), no settlement."""
    u = chord_referenced(np.stack([zl, zr, yl, yr]))
    zeros = np.zeros(zl.size)
    return Excitation(x0_m=0.0, dx_m=dx_m, vertical_left_m=u[0], vertical_right_m=u[1],
                      lateral_left_m=u[2], lateral_right_m=u[3], settlement_m=zeros,
                      rail_settlement_m=zeros)
