"""Validated parameter sets of the vehicle, the track, the tunnel and the simulation.

Every parameter is SI (the unit is in its name). Defaults and their sources:

* [S] the published case study (Niu et al. 2024) and the typical ranges of docs/model.md,
  'Vehicle' and 'Track, tunnel and soil'.
* [H] assumed: typical metro B-type car values (primary stiffnesses per axle box, bogie and
  wheelset inertias) that were recorded, when these defaults were set, as Table 6 (motor car)
  of an article in Mathematical Problems in Engineering (Hindawi), 2020, article number
  1584624 (DOI 10.1155/2020/1584624 by Hindawi's numbering). Its title and authors were not
  recorded and could not be checked, so treat these values as assumptions, not as a verified
  source: each lies inside the typical range of docs/model.md, 'Vehicle', where it gives one
  (checked in tests/test_params_sources.py) and the assembled car meets the frequency targets
  there (tests/test_vehicle_model.py).
* [A] engineering assumption (inside the typical range of docs/model.md where it gives one); the
  reasoning is stated where used.

A parameter set loads from and saves to YAML (:func:`load_params`, :func:`save_params`); unknown
keys are rejected by name. :func:`load_params` also takes the name of a shipped preset
(:mod:`solver.presets`). Wrong values raise ``ValueError`` naming the parameter, its value and
the allowed range.
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml

from .atomic_io import atomic_write_text
from .presets import PRESETS, preset_dict
from .tunnel_params import TunnelParams
from .validation import check_int_range, check_nonnegative, check_positive, check_range, coerce_fields

GRAVITY_M_S2 = 9.81


def _check_all(obj: Any, ranges: dict[str, tuple[float | None, float | None, bool]]) -> None:
    """Check each named float field against (low, high, low_inclusive)."""
    for name, (low, high, low_inclusive) in ranges.items():
        check_range(f"{type(obj).__name__}.{name}", getattr(obj, name), low, high,
                    low_inclusive=low_inclusive)


_POS = (0.0, None, False)
_NONNEG = (0.0, None, True)


@dataclass(frozen=True)
class VehicleParams:
    """One metro car: car body, two bogies, four wheelsets (35 DOF), linear suspensions.

    Masses and geometry [S] (the published case study). Inertias of bogie and wheelset and the
    primary stiffnesses [H]. Car-body pitch/yaw inertia [H] scaled by mass (48.8 t / 43.08 t);
    roll inertia, secondary stiffnesses and all dampers [A] mid-range of the typical values,
    chosen so that body bounce is ~1 Hz and bogie bounce ~8 Hz (docs/model.md, 'Vehicle').
    Suspension values are per axle box (primary) and per side of one bogie (secondary).
    Heights are vertical distances (m): ``h_body_secondary_m`` from the car-body centre of
    gravity down to the secondary suspension plane, ``h_bogie_secondary_m`` from the bogie
    centre of gravity up to it, ``h_bogie_primary_m`` from the bogie centre of gravity down to
    the primary suspension (wheelset axle) plane [A, typical metro].
    """

    car_body_mass_kg: float = 48_800.0
    car_body_roll_inertia_kgm2: float = 1.0e5
    car_body_pitch_inertia_kgm2: float = 1.64e6
    car_body_yaw_inertia_kgm2: float = 1.62e6
    bogie_mass_kg: float = 2_310.0
    bogie_roll_inertia_kgm2: float = 1.43e3
    bogie_pitch_inertia_kgm2: float = 1.85e3
    bogie_yaw_inertia_kgm2: float = 2.95e3
    wheelset_mass_kg: float = 2_080.0
    wheelset_roll_inertia_kgm2: float = 0.801e3
    wheelset_spin_inertia_kgm2: float = 0.104e3
    wheelset_yaw_inertia_kgm2: float = 0.814e3
    half_wheelbase_m: float = 1.1
    half_bogie_distance_m: float = 6.25
    car_length_m: float = 19.0
    wheel_radius_m: float = 0.42
    primary_half_span_m: float = 1.0
    secondary_half_span_m: float = 1.0
    h_body_secondary_m: float = 1.0
    h_bogie_secondary_m: float = 0.2
    h_bogie_primary_m: float = 0.1
    primary_kx_N_m: float = 10.6e6
    primary_ky_N_m: float = 7.8e6
    primary_kz_N_m: float = 1.7e6
    primary_cx_Ns_m: float = 0.0
    primary_cy_Ns_m: float = 0.0
    primary_cz_Ns_m: float = 20.0e3
    secondary_kx_N_m: float = 0.21e6
    secondary_ky_N_m: float = 0.2e6
    secondary_kz_N_m: float = 0.45e6
    secondary_cx_Ns_m: float = 0.0
    secondary_cy_Ns_m: float = 30.0e3
    secondary_cz_Ns_m: float = 30.0e3
    n_cars: int = 1

    def __post_init__(self) -> None:
        ranges = {f.name: _POS for f in fields(self) if f.name != "n_cars"}
        for name in ("primary_cx_Ns_m", "primary_cy_Ns_m", "primary_cz_Ns_m", "secondary_cx_Ns_m",
                     "secondary_cy_Ns_m", "secondary_cz_Ns_m", "h_body_secondary_m",
                     "h_bogie_secondary_m", "h_bogie_primary_m"):
            ranges[name] = _NONNEG
        _check_all(self, ranges)
        check_int_range("VehicleParams.n_cars", self.n_cars, 1, 20)
        if self.half_wheelbase_m >= self.half_bogie_distance_m:
            raise ValueError(
                f"VehicleParams.half_wheelbase_m={self.half_wheelbase_m} is out of range: must be "
                f"< half_bogie_distance_m={self.half_bogie_distance_m}")
        span = 2 * (self.half_bogie_distance_m + self.half_wheelbase_m)
        if span >= self.car_length_m:
            raise ValueError(
                f"VehicleParams.car_length_m={self.car_length_m} is out of range: must be > the "
                f"wheel span 2*(half_bogie_distance_m + half_wheelbase_m)={span:g}")

    @property
    def static_wheel_load_N(self) -> float:
        """P0 = (m_c/8 + m_t/4 + m_w/2) g, docs/model.md, 'Vehicle' (75.71 kN for the defaults)."""
        return (self.car_body_mass_kg / 8 + self.bogie_mass_kg / 4
                + self.wheelset_mass_kg / 2) * GRAVITY_M_S2


@dataclass(frozen=True)
class ContactParams:
    """Wheel–rail contact (docs/model.md, 'Contact').

    Hertz constant G = g_coefficient * R^(-g_exponent) * 1e-8 m/N^(2/3): 4.57, 0.149 for a
    conical tread [S]. Friction coefficient 0.3 [S, typical].

    Kalker creep coefficients f11, f22 (N) and f23 (N m) [A]: recorded, when the defaults were
    set, as Zhai's values for a worn tread, but not traced to a table here. They are
    taken to hold at ``kalker_reference_load_N`` = 75.71 kN, the default car's static wheel
    load P0 (docs/model.md, 'Vehicle'), and are scaled with the wheel load N as (N/N_ref)^(2/3)
    for f11, f22 and N/N_ref for f23 (the contact ellipse grows as N^(1/3)). An earlier text said they
    were given for ~70 kN; no source for that figure was recorded, and the code has always
    used 75.71 kN. The spin creep moment (coefficient f33) is not modelled, so there is no
    f33 parameter (files that still set ``kalker_f33_Nm2`` load with a warning, the value
    ignored).

    Equivalent conicity 0.05 [A]: the model takes the wheel–rail geometry "at least through
    an equivalent conicity" (docs/model.md, 'Contact'), whose source gives no value. 0.05 is the
    conicity of a 1:20 conical tread (cone slope 1/20), the tread the Hertz constant
    (4.57 R^-0.149, docs/model.md, 'Contact') is given for; a worn or profiled tread would have
    a larger one. It also sets the floor of Q/P on a smooth
    track, about tan(conicity) (README).

    Flange contact: a lateral spring beyond the flangeway clearance [A, typical 9 mm,
    1.5e8 N/m].
    """

    hertz_g_coefficient: float = 4.57
    hertz_g_exponent: float = 0.149
    friction: float = 0.3
    conicity: float = 0.05
    kalker_f11_N: float = 9.43e6
    kalker_f22_N: float = 8.39e6
    kalker_f23_Nm: float = 1.3e3
    kalker_reference_load_N: float = 75.71e3
    flange_clearance_m: float = 0.009
    flange_stiffness_N_m: float = 1.5e8

    def __post_init__(self) -> None:
        _check_all(self, {
            "hertz_g_coefficient": _POS, "hertz_g_exponent": (0.0, 1.0, True),
            "friction": (0.0, 1.0, False), "conicity": (0.0, 0.5, True),
            "kalker_f11_N": _NONNEG, "kalker_f22_N": _NONNEG, "kalker_f23_Nm": _NONNEG,
            "kalker_reference_load_N": _POS,
            "flange_clearance_m": _POS, "flange_stiffness_N_m": _NONNEG,
        })

    def hertz_constant(self, wheel_radius_m: float) -> float:
        """G (m/N^(2/3)) of P = (dz/G)^(3/2)."""
        return self.hertz_g_coefficient * wheel_radius_m ** (-self.hertz_g_exponent) * 1e-8


@dataclass(frozen=True)
class TrackParams:
    """Rails (CHN60 [S]), fasteners, track slab and the slab–segment layer.

    Fastener vertical 60 MN/m (the Winkler check value of docs/model.md, 'Closed-form checks',
    top of the 20–60 MN/m range), damping 60 kN s/m, lateral 30 MN/m / 50 kN s/m [S typical]. Rail torsional fastener
    stiffness 1.9e5 N m/rad per fastener and rail head height above the shear centre 0.08 m
    [A]. Slab concrete 3.25e10 Pa, 2500 kg/m^3, 2.6 m x 0.3 m [S typical]; slab–segment layer
    1e9 N/m per m and 5e4 N s/m per m [S typical]. Rayleigh damping of slab and tunnel: damping
    ratio ``rayleigh_damping_ratio`` at ``rayleigh_f1_hz`` and ``rayleigh_f2_hz`` [A].
    """

    rail_youngs_modulus_Pa: float = 2.059e11
    rail_Iy_m4: float = 3.217e-5
    rail_Iz_m4: float = 5.24e-6
    rail_torsion_GK_Nm2: float = 1.9587e5
    rail_mass_kg_m: float = 60.64
    rail_polar_inertia_kgm2_m: float = 7850.0 * (3.217e-5 + 5.24e-6)
    rail_head_height_m: float = 0.08
    gauge_m: float = 1.435
    half_contact_distance_m: float = 0.75
    fastener_spacing_m: float = 0.6
    fastener_kz_N_m: float = 60e6
    fastener_cz_Ns_m: float = 60e3
    fastener_ky_N_m: float = 30e6
    fastener_cy_Ns_m: float = 50e3
    fastener_k_torsion_Nm_rad: float = 1.9e5
    fastener_c_torsion_Nms_rad: float = 50.0
    slab_youngs_modulus_Pa: float = 3.25e10
    slab_density_kg_m3: float = 2500.0
    slab_width_m: float = 2.6
    slab_thickness_m: float = 0.3
    layer_k_N_m2: float = 1.0e9
    layer_c_Ns_m2: float = 5.0e4
    rayleigh_damping_ratio: float = 0.05
    rayleigh_f1_hz: float = 1.0
    rayleigh_f2_hz: float = 100.0

    def __post_init__(self) -> None:
        ranges = {f.name: _POS for f in fields(self)}
        for name in ("fastener_cz_Ns_m", "fastener_cy_Ns_m", "fastener_c_torsion_Nms_rad",
                     "layer_c_Ns_m2", "rayleigh_damping_ratio", "rail_head_height_m"):
            ranges[name] = _NONNEG
        ranges["rayleigh_damping_ratio"] = (0.0, 0.5, True)
        _check_all(self, ranges)
        if self.rayleigh_f2_hz <= self.rayleigh_f1_hz:
            raise ValueError(f"TrackParams.rayleigh_f2_hz={self.rayleigh_f2_hz} is out of range: "
                             f"must be > rayleigh_f1_hz={self.rayleigh_f1_hz}")

    @property
    def rail_EI_vertical_Nm2(self) -> float:
        return self.rail_youngs_modulus_Pa * self.rail_Iy_m4

    @property
    def rail_EI_lateral_Nm2(self) -> float:
        return self.rail_youngs_modulus_Pa * self.rail_Iz_m4

    @property
    def slab_EI_Nm2(self) -> float:
        """E_s * b h^3 / 12."""
        return self.slab_youngs_modulus_Pa * self.slab_width_m * self.slab_thickness_m ** 3 / 12

    @property
    def slab_mass_kg_m(self) -> float:
        return self.slab_density_kg_m3 * self.slab_width_m * self.slab_thickness_m

    def rayleigh_coefficients(self) -> tuple[float, float]:
        """(alpha, beta) with zeta = alpha/(2 w) + beta w / 2 = ratio at w1 and w2."""
        w1 = 2 * math.pi * self.rayleigh_f1_hz
        w2 = 2 * math.pi * self.rayleigh_f2_hz
        z = self.rayleigh_damping_ratio
        return 2 * z * w1 * w2 / (w1 + w2), 2 * z / (w1 + w2)


@dataclass(frozen=True)
class SimulationParams:
    """Time integration and the cyclic ring.

    ``dt_s``: None (default) picks 1e-4 s (docs/model.md, 'Time integration': a modal rail
    truncated at a half-wave of one fastener bay allows ~1e-4 s) or 95 % of the stability limit where that is smaller
    (low speeds: the creep damping of the lateral model); an explicit value beyond the limit is
    refused;
    ring length 60 m [A: fits a 19 m car and lets track waves die within a lap; checked against
    a long straight track in the tests]; harmonics default to the largest number below half the
    number of fasteners on the ring (docs/model.md, 'Cyclic model'). Results are recorded every
    ``record_every`` steps. ``lead_in_m``: distance run before the excitation (irregularity is
    tapered in over ``taper_m``) so the run starts from static equilibrium.
    """

    dt_s: float | None = None
    ring_length_m: float = 60.0
    n_harmonics: int | None = None
    record_every: int = 10
    lead_in_m: float = 20.0
    taper_m: float = 10.0
    lead_out_m: float = 20.0
    profile_dx_m: float = 0.05
    quasi_static_above_hz: float = 250.0

    def __post_init__(self) -> None:
        if self.dt_s is not None:
            check_range("SimulationParams.dt_s", self.dt_s, 1e-7, 1e-2)
        check_range("SimulationParams.ring_length_m", self.ring_length_m, 30.0, 5000.0)
        if self.n_harmonics is not None:
            check_int_range("SimulationParams.n_harmonics", self.n_harmonics, 1, 5000)
        check_int_range("SimulationParams.record_every", self.record_every, 1, 10_000)
        check_nonnegative("SimulationParams.lead_in_m", self.lead_in_m)
        check_nonnegative("SimulationParams.taper_m", self.taper_m)
        check_nonnegative("SimulationParams.lead_out_m", self.lead_out_m)
        check_range("SimulationParams.profile_dx_m", self.profile_dx_m, 1e-3, 1.0)
        check_range("SimulationParams.quasi_static_above_hz", self.quasi_static_above_hz, 20.0, 1e6)
        if self.taper_m > self.lead_in_m:
            raise ValueError(f"SimulationParams.taper_m={self.taper_m} is out of range: must be "
                             f"<= lead_in_m={self.lead_in_m}")


@dataclass(frozen=True)
class ModelParams:
    """Everything one simulation needs besides the excitation: vehicle, contact, track, tunnel."""

    vehicle: VehicleParams = field(default_factory=VehicleParams)
    contact: ContactParams = field(default_factory=ContactParams)
    track: TrackParams = field(default_factory=TrackParams)
    tunnel: Any = None  # solver.tunnel_params.TunnelParams; None -> its defaults (__post_init__)
    simulation: SimulationParams = field(default_factory=SimulationParams)

    def __post_init__(self) -> None:
        if self.tunnel is None:
            object.__setattr__(self, "tunnel", TunnelParams())

    def replace(self, **sections: Any) -> "ModelParams":
        """A copy with whole sections or ``section__field=value`` entries replaced."""
        updates: dict[str, Any] = {}
        nested: dict[str, dict[str, Any]] = {}
        for key, value in sections.items():
            if "__" in key:
                sec, name = key.split("__", 1)
                nested.setdefault(sec, {})[name] = value
            else:
                updates[key] = value
        for sec, kw in nested.items():
            base = updates.get(sec, getattr(self, sec))
            updates[sec] = dataclasses.replace(base, **kw)
        return dataclasses.replace(self, **updates)


# ----------------------------------------------------------------------------- file I/O

def _section_classes() -> dict[str, type]:
    return {"vehicle": VehicleParams, "contact": ContactParams, "track": TrackParams,
            "tunnel": TunnelParams, "simulation": SimulationParams}


def params_to_dict(params: ModelParams) -> dict[str, Any]:
    """Plain nested dict of every parameter (YAML-serialisable)."""
    out: dict[str, Any] = {}
    for sec in _section_classes():
        obj = getattr(params, sec)
        out[sec] = obj.to_dict() if hasattr(obj, "to_dict") else dataclasses.asdict(obj)
    return out


#: Fields that older versions wrote and that no longer exist: section -> {field: why}. A file
#: setting one still loads (with a warning), since the value never changed any result.
REMOVED_FIELDS: dict[str, dict[str, str]] = {
    "contact": {"kalker_f33_Nm2": "the spin creep moment is not modelled; the value was never "
                                  "used by the solver"},
}


def _drop_removed(section: str, values: dict[str, Any], source: str) -> dict[str, Any]:
    removed = REMOVED_FIELDS.get(section, {})
    gone = sorted(k for k in values if k in removed)
    if not gone:
        return values
    for k in gone:
        warnings.warn(f"{source}: {section}.{k} is no longer a parameter ({removed[k]}); "
                      f"ignored", UserWarning, stacklevel=3)
    return {k: v for k, v in values.items() if k not in gone}


def params_from_dict(data: dict[str, Any], source: str = "parameters") -> ModelParams:
    """Build :class:`ModelParams` from a nested dict; missing keys keep defaults, unknown keys raise."""
    if not isinstance(data, dict):
        raise ValueError(f"{source}: top level must be a mapping of sections, got {type(data).__name__}")
    classes = _section_classes()
    unknown = sorted(set(data) - set(classes))
    if unknown:
        raise ValueError(f"{source}: unknown section(s) {unknown}; allowed: {sorted(classes)}")
    kwargs: dict[str, Any] = {}
    for sec, cls in classes.items():
        values = data.get(sec) or {}
        if not isinstance(values, dict):
            raise ValueError(f"{source}: section '{sec}' must be a mapping")
        if hasattr(cls, "from_dict"):
            kwargs[sec] = cls.from_dict(values, source=f"{source}: {sec}")
            continue
        values = _drop_removed(sec, values, source)
        names = {f.name for f in fields(cls)}
        bad = sorted(set(values) - names)
        if bad:
            raise ValueError(f"{source}: unknown key(s) {bad} in section '{sec}'; "
                             f"allowed: {sorted(names)}")
        kwargs[sec] = cls(**coerce_fields(cls, values, f"{source}: {sec}"))
    return ModelParams(**kwargs)


def load_preset(name: str) -> ModelParams:
    """The shipped parameter preset ``name`` (:mod:`solver.presets`) as :class:`ModelParams`
    (validated); an unknown name raises ``ValueError`` listing the presets."""
    return params_from_dict(preset_dict(name), source=f"parameter preset {name!r}")


def load_params(source: str | os.PathLike, *, what: str = "params") -> ModelParams:
    """Read a YAML parameter file (see :func:`save_params` for the layout), or a parameter preset
    shipped with the package by name (:mod:`solver.presets`, e.g. ``"published_calibrated"``).

    A file wins over a preset of the same name. ``what`` names the input in the error raised when
    ``source`` is neither a file nor a preset (the CLI passes ``"--params"``); that error lists
    the presets.
    """
    p = Path(source)
    if not p.is_file():
        if isinstance(source, str) and source in PRESETS:
            return load_preset(source)
        why = ("is a directory, not a parameter file" if p.is_dir() else
               "does not exist: no such file")
        raise ValueError(f"{what} {str(source)!r} {why}, and not a parameter preset; must be a "
                         f"YAML parameter file or one of the presets: {', '.join(sorted(PRESETS))}")
    try:
        data = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"params file {str(p)!r} is not valid YAML: {exc}") from None
    return params_from_dict(data, source=str(p))


def save_params(params: ModelParams, path: str | os.PathLike) -> None:
    """Write every parameter to a YAML file, atomically (temp file + os.replace)."""
    atomic_write_text(path, yaml.safe_dump(params_to_dict(params), sort_keys=False))


__all__ = [
    "GRAVITY_M_S2", "VehicleParams", "ContactParams", "TrackParams", "SimulationParams",
    "ModelParams", "load_params", "save_params", "params_to_dict", "params_from_dict",
    "check_positive",
]
