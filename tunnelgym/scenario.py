"""Scenarios: every number of the maintenance environment, in one YAML file.

A scenario is a nested mapping of sections (``line``, ``regional``, ``troughs``, ``hotspots``,
``events``, ``feedback``, ``monitoring``, ``speeds``, ``works``, ``costs``, ``safety``,
``model``). Every default lives in ``tunnelgym/scenarios/default.yaml`` (each value there with
its source: ``[spec N]`` = section N of ``docs/environment.md``, ``[spec/solver N]`` = section N of
``docs/model.md``, ``[A]`` = an engineering assumption; ``docs/scenario_fields.md`` lists them);
the presets next to it (``published``, ``soft_clay``, ``stable``) and user files only override
fields. A file may name a preset to start from with ``base: <preset>``.

Every field is checked on load: a missing section, an unknown key, a wrong type or a value
outside its range raises :class:`ScenarioError` (a ``ValueError``) naming the field (dotted
path), its value and the allowed values or range, before any episode starts.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
from dataclasses import dataclass, field, fields
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

if TYPE_CHECKING:
    from solver.params import ModelParams

PRESETS = ("default", "published", "soft_clay", "stable")


class ScenarioError(ValueError):
    """A scenario file or mapping is malformed (the message names the field)."""


def _f(low: float | None = None, high: float | None = None, *, low_open: bool = False,
       kind: type = float, choices: tuple | None = None) -> Any:
    """A scenario field: its type and allowed range (checked on load; no default in code)."""
    return field(metadata={"low": low, "high": high, "low_open": low_open, "kind": kind,
                           "choices": choices})


@dataclass(frozen=True)
class LineSpec:
    """Geometry of the line and of each section's evaluation window (m)."""

    section_length_m: float = _f(20.0, 1000.0)
    grid_dx_m: float = _f(0.1, 1.0)
    window_lead_m: float = _f(20.0, 200.0)
    window_trail_m: float = _f(0.0, 50.0)


@dataclass(frozen=True)
class RegionalSpec:
    """Regional subsidence: a smooth drift rate(x) = rate (1 + variation sin(2 pi x / wavelength + phase))."""

    rate_m_per_year: float = _f(0.0, 0.2)
    spatial_variation: float = _f(0.0, 1.0)
    variation_wavelength_m: float = _f(100.0, 1e5)


@dataclass(frozen=True)
class TroughSpec:
    """Local troughs: gamma-process depth with power-law mean E[D(t)] ~ (t + t0)^b - t0^b."""

    per_km: float = _f(0.0, 100.0)
    shape: str = _f(kind=str, choices=("cosine", "gaussian"))
    wavelength_min_m: float = _f(5.0, 200.0)
    wavelength_max_m: float = _f(5.0, 200.0)
    exponent_b: float = _f(0.05, 1.0)
    age_t0_years: float = _f(0.0, 100.0)
    mean_depth_10y_m: float = _f(0.0, 1.0)
    depth_log_sigma: float = _f(0.0, 2.0)
    cv_10y: float = _f(0.05, 2.0)


@dataclass(frozen=True)
class HotspotSpec:
    """Hotspots: extra troughs that grow factor_min..factor_max times faster."""

    spacing_m: float = _f(10.0, 1e6)
    factor_min: float = _f(1.0, 100.0)
    factor_max: float = _f(1.0, 100.0)


@dataclass(frozen=True)
class EventSpec:
    """Poisson events (adjacent construction, leakage): a new trough or a sped-up one."""

    rate_per_km_year: float = _f(0.0, 10.0)
    depth_median_m: float = _f(0.0, 1.0)
    depth_log_sigma: float = _f(0.0, 3.0)
    new_trough_probability: float = _f(0.0, 1.0)
    speedup_factor: float = _f(1.0, 100.0)


@dataclass(frozen=True)
class FeedbackSpec:
    """Optional feedback: rough track settles faster, lower speed lowers the train-induced part."""

    enabled: bool = _f(kind=bool)
    rate_per_mm_chord: float = _f(0.0, 1.0)
    train_induced_fraction: float = _f(0.0, 1.0)
    speed_exponent: float = _f(0.0, 4.0)


@dataclass(frozen=True)
class MonitoringSpec:
    """Monthly levelling (points every point_spacing_m with Gaussian noise), the irregularity level,
    and the relative noise of the measured indices: measured = max(0, true (1 + sigma z)), z ~ N(0, 1)."""

    levelling_noise_m: float = _f(0.0, 0.01)
    point_spacing_m: float = _f(0.5, 50.0)
    growth_smoothing: float = _f(0.0, 1.0, low_open=True)
    irregularity: str = _f(kind=str, choices=("german-low", "german-high", "none"))
    car_body_acc_noise: float = _f(0.0, 1.0)
    wheel_unloading_noise: float = _f(0.0, 1.0)
    derailment_coefficient_noise: float = _f(0.0, 1.0)


@dataclass(frozen=True)
class SpeedSpec:
    """Speed levels (km/h): index 0 is the line speed, then the restrictions."""

    levels_kmh: tuple = _f(kind=tuple)


@dataclass(frozen=True)
class WorksSpec:
    """Works per section: fastener shimming and grouting, and the monthly capacity."""

    capacity_per_month: int = _f(0, 1000, kind=int)
    shim_reserve_m: float = _f(0.0, 0.2)
    shim_min_reserve_m: float = _f(0.0, 0.2)
    shim_min_change_m: float = _f(0.0, 0.05)
    shim_runout_m: float = _f(0.0, 100.0)
    grout_uplift_mean_m: float = _f(0.0, 0.1)
    grout_uplift_sd_m: float = _f(0.0, 0.1)
    grout_uplift_min_m: float = _f(0.0, 0.1)
    grout_uplift_max_m: float = _f(0.0, 0.1)
    grout_loss_fraction_min: float = _f(0.0, 1.0)
    grout_loss_fraction_max: float = _f(0.0, 1.0)
    grout_loss_months_min: int = _f(1, 120, kind=int)
    grout_loss_months_max: int = _f(1, 120, kind=int)
    grout_rate_factor_min: float = _f(0.0, 1.0)
    grout_rate_factor_max: float = _f(0.0, 1.0)
    grout_taper_m: float = _f(0.0, 100.0)
    grout_min_interval_months: int = _f(0, 120, kind=int)


@dataclass(frozen=True)
class CostSpec:
    """Costs (CNY) and the traffic that turns restrictions and discomfort into money."""

    shim_per_cell_cny: float = _f(0.0, 1e9)
    grout_per_cell_cny: float = _f(0.0, 1e9)
    cell_length_m: float = _f(1.0, 1000.0)
    survey_per_km_cny: float = _f(0.0, 1e9)
    trains_per_day: float = _f(0.0, 10000.0)
    passengers_per_train: float = _f(0.0, 10000.0)
    value_of_time_cny_per_h: float = _f(0.0, 1e4)
    train_hour_cny: float = _f(0.0, 1e7)
    train_length_m: float = _f(0.0, 1000.0)
    acceleration_m_s2: float = _f(0.01, 5.0)
    deceleration_m_s2: float = _f(0.01, 5.0)
    days_per_step: float = _f(1.0, 366.0)
    comfort_cost_per_passage_cny: float = _f(0.0, 1e4)
    operating_hours_per_day: float = _f(1.0, 24.0)
    bus_bridge_detour_h: float = _f(0.0, 24.0)
    bus_bridge_cny_per_h: float = _f(0.0, 1e9)
    reward_unit_cny: float = _f(1e-6, 1e12, low_open=True)


@dataclass(frozen=True)
class SafetySpec:
    """Limits of the indices and what a safety incident costs: the risk penalty, a closure of
    the section for ``closure_hours`` (priced by :func:`tunnelgym.costs.closure_cost_per_hour`),
    then, with ``emergency_restriction``, the lowest speed level until works are done there.
    ``terminate_on_incident`` ends the episode instead and charges the months left as a closed line."""

    car_body_acc_limit_m_s2: float = _f(0.0, 100.0, low_open=True)
    wheel_unloading_limit: float = _f(0.0, 1.0, low_open=True)
    derailment_coefficient_limit: float = _f(0.0, 10.0, low_open=True)
    incident_penalty_cny: float = _f(0.0, 1e12)
    closure_hours: float = _f(0.0, 1000.0)
    emergency_restriction: bool = _f(kind=bool)
    terminate_on_incident: bool = _f(kind=bool)


@dataclass(frozen=True)
class Scenario:
    """A whole scenario (see the module docstring); build it with :func:`load_scenario`."""

    name: str
    description: str
    line: LineSpec
    regional: RegionalSpec
    troughs: TroughSpec
    hotspots: HotspotSpec
    events: EventSpec
    feedback: FeedbackSpec
    monitoring: MonitoringSpec
    speeds: SpeedSpec
    works: WorksSpec
    costs: CostSpec
    safety: SafetySpec
    model: dict = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (YAML-serialisable); ``load_scenario(to_dict())`` rebuilds it."""
        out = dataclasses.asdict(self)
        out["speeds"]["levels_kmh"] = list(self.speeds.levels_kmh)
        return out

    def model_params(self) -> ModelParams:
        """The solver's :class:`~solver.params.ModelParams` of this scenario (``model`` section)."""
        return _model_params(yaml.safe_dump(self.model, sort_keys=True))


@lru_cache(maxsize=16)
def _model_params(text: str):
    """``model`` -> ModelParams. ``model.preset: <name>`` starts from a shipped parameter preset
    (:mod:`solver.presets`, e.g. ``published_calibrated``); the sections next to it override it."""
    from solver.params import params_from_dict

    data = yaml.safe_load(text) or {}
    preset = data.pop("preset", None) if isinstance(data, dict) else None
    if preset is not None:
        from solver.presets import preset_dict

        base = preset_dict(preset)
        for sec, vals in data.items():
            base[sec] = {**base[sec], **vals} if isinstance(vals, dict) and isinstance(
                base.get(sec), dict) else vals
        data = base
    return params_from_dict(data, source="scenario: model")


SECTIONS: dict[str, type] = {
    "line": LineSpec, "regional": RegionalSpec, "troughs": TroughSpec, "hotspots": HotspotSpec,
    "events": EventSpec, "feedback": FeedbackSpec, "monitoring": MonitoringSpec,
    "speeds": SpeedSpec, "works": WorksSpec, "costs": CostSpec, "safety": SafetySpec,
}


# ----------------------------------------------------------------------------- checks
def _check_value(path: str, value: Any, meta: dict[str, Any]) -> Any:
    kind = meta["kind"]
    if kind is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{path}={value!r} is invalid: must be true or false")
        return value
    if kind is str:
        if value not in meta["choices"]:
            raise ScenarioError(f"{path}={value!r} is invalid: must be one of {list(meta['choices'])}")
        return value
    if kind is tuple:
        return value  # checked by the section's own rule
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{path}={value!r} is invalid: must be a number")
    if kind is int and int(value) != value:
        raise ScenarioError(f"{path}={value!r} is invalid: must be an integer")
    v = kind(value)
    if isinstance(v, float) and not math.isfinite(v):
        raise ScenarioError(f"{path}={value!r} is out of range: must be finite")
    lo, hi = meta["low"], meta["high"]
    if (lo is not None and (v <= lo if meta["low_open"] else v < lo)) or (hi is not None and v > hi):
        rng = f"{'>' if meta['low_open'] else '>='} {lo:g}" + (f" and <= {hi:g}" if hi is not None else "")
        raise ScenarioError(f"{path}={value!r} is out of range: must be {rng}")
    return v


def _build_section(name: str, cls: type, values: Any, source: str) -> Any:
    if not isinstance(values, dict):
        raise ScenarioError(f"{source}: {name} must be a mapping of fields, got {values!r}")
    names = [f.name for f in fields(cls)]
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise ScenarioError(f"{source}: unknown field(s) {[f'{name}.{u}' for u in unknown]}; "
                            f"allowed in {name}: {names}")
    missing = [n for n in names if n not in values]
    if missing:
        raise ScenarioError(f"{source}: missing field(s) {[f'{name}.{m}' for m in missing]}")
    kw = {f.name: _check_value(f"{name}.{f.name}", values[f.name], f.metadata) for f in fields(cls)}
    return cls(**kw)


def _pair(obj: Any, section: str, lo: str, hi: str) -> None:
    a, b = getattr(obj, lo), getattr(obj, hi)
    if a > b:
        raise ScenarioError(f"{section}.{lo}={a!r} is out of range: must be <= {section}.{hi}={b!r}")


def _cross_checks(sc: Scenario) -> Scenario:
    levels = sc.speeds.levels_kmh
    if (not isinstance(levels, (list, tuple)) or len(levels) < 1 or len(levels) > 8
            or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in levels)):
        raise ScenarioError(f"speeds.levels_kmh={levels!r} is invalid: must be a list of 1-8 speeds (km/h)")
    if any(not (5.0 <= v <= 400.0) for v in levels):
        raise ScenarioError(f"speeds.levels_kmh={levels!r} is out of range: each must be >= 5 and <= 400")
    if any(b >= a for a, b in zip(levels, levels[1:])):
        raise ScenarioError(f"speeds.levels_kmh={levels!r} is invalid: must start at the line speed "
                            "and strictly decrease")
    object.__setattr__(sc.speeds, "levels_kmh", tuple(float(v) for v in levels))
    _pair(sc.troughs, "troughs", "wavelength_min_m", "wavelength_max_m")
    _pair(sc.hotspots, "hotspots", "factor_min", "factor_max")
    w = sc.works
    for lo, hi in (("grout_uplift_min_m", "grout_uplift_max_m"),
                   ("grout_loss_fraction_min", "grout_loss_fraction_max"),
                   ("grout_loss_months_min", "grout_loss_months_max"),
                   ("grout_rate_factor_min", "grout_rate_factor_max"),
                   ("shim_min_reserve_m", "shim_reserve_m")):
        _pair(w, "works", lo, hi)
    ln = sc.line
    n_cells = ln.section_length_m / ln.grid_dx_m
    if abs(n_cells - round(n_cells)) > 1e-9 * n_cells:
        raise ScenarioError(f"line.section_length_m={ln.section_length_m!r} is invalid: must be a "
                            f"whole number of line.grid_dx_m={ln.grid_dx_m!r}")
    pts = ln.section_length_m / sc.monitoring.point_spacing_m
    if abs(pts - round(pts)) > 1e-9 * pts or sc.monitoring.point_spacing_m < ln.grid_dx_m:
        raise ScenarioError(f"monitoring.point_spacing_m={sc.monitoring.point_spacing_m!r} is invalid: "
                            f"must divide line.section_length_m={ln.section_length_m!r} and be >= "
                            f"line.grid_dx_m={ln.grid_dx_m!r}")
    if not isinstance(sc.model, dict):
        raise ScenarioError(f"model={sc.model!r} is invalid: must be a mapping of solver parameter "
                            "sections (vehicle, contact, track, tunnel, simulation)")
    try:
        sc.model_params()
    except ValueError as exc:
        raise ScenarioError(f"model: {exc}") from None
    return sc


def scenario_from_dict(data: dict[str, Any], source: str = "scenario") -> Scenario:
    """Build and check a :class:`Scenario` from a complete nested mapping."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: top level must be a mapping, got {type(data).__name__}")
    allowed = set(SECTIONS) | {"name", "description", "model"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ScenarioError(f"{source}: unknown section(s) {unknown}; allowed: {sorted(allowed)}")
    missing = sorted(set(SECTIONS) - set(data))
    if missing:
        raise ScenarioError(f"{source}: missing section(s) {missing}")
    kw = {n: _build_section(n, cls, data[n], source) for n, cls in SECTIONS.items()}
    for key in ("name", "description"):
        if not isinstance(data.get(key, ""), str):
            raise ScenarioError(f"{source}: {key}={data[key]!r} is invalid: must be a string")
    sc = Scenario(name=data.get("name", "custom"), description=data.get("description", ""),
                  model=copy.deepcopy(data.get("model") or {}), **kw)
    return _cross_checks(sc)


# ----------------------------------------------------------------------------- files
def _read_yaml(text: str, source: str) -> dict[str, Any]:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{source}: not valid YAML: {exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: top level must be a mapping, got {type(data).__name__}")
    return data


@lru_cache(maxsize=None)
def _preset_text(name: str) -> str:
    return resources.files("tunnelgym").joinpath("scenarios", f"{name}.yaml").read_text()


def _merge(base: dict[str, Any], over: dict[str, Any], source: str) -> dict[str, Any]:
    """Overlay ``over`` on ``base`` section by section (a section's fields replace the base's)."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        if key == "base":
            continue
        if key in SECTIONS or key == "model":
            if not isinstance(value, dict):
                raise ScenarioError(f"{source}: {key} must be a mapping of fields, got {value!r}")
            if key == "model":
                merged = out.get("model") or {}
                for sec, vals in value.items():
                    if isinstance(vals, dict) and isinstance(merged.get(sec), dict):
                        merged[sec] = {**merged[sec], **vals}
                    else:
                        merged[sec] = vals
                out["model"] = merged
            else:
                out.setdefault(key, {})
                out[key] = {**out[key], **value}
        else:
            out[key] = value
    return out


def _resolve(data: dict[str, Any], source: str, depth: int = 0) -> dict[str, Any]:
    base_name = data.get("base", None if source == "preset 'default'" else "default")
    if base_name is None:
        return data
    if base_name not in PRESETS:
        raise ScenarioError(f"{source}: base={base_name!r} is invalid: must be one of {list(PRESETS)}")
    if depth > len(PRESETS):
        raise ScenarioError(f"{source}: presets form a cycle through base={base_name!r}")
    parent = _resolve(_read_yaml(_preset_text(base_name), f"preset {base_name!r}"),
                      f"preset {base_name!r}", depth + 1)
    return _merge(parent, data, source)


def load_scenario(scenario: str | os.PathLike | dict | Scenario | None = None,
                  overrides: dict[str, Any] | None = None) -> Scenario:
    """A checked :class:`Scenario` from a preset name, a YAML path, a mapping or a Scenario.

    ``None`` is the ``default`` preset. A path or mapping overrides the preset named by its
    ``base`` key (default: ``default``) field by field; ``overrides`` (a nested mapping) is
    applied last.
    """
    if isinstance(scenario, Scenario) and not overrides:
        return scenario
    if isinstance(scenario, Scenario):
        data, source = scenario.to_dict(), f"scenario {scenario.name!r}"
        data["base"] = None
    elif scenario is None or (isinstance(scenario, str) and scenario in PRESETS):
        name = scenario or "default"
        source = f"preset {name!r}"
        data = _read_yaml(_preset_text(name), source)
    elif isinstance(scenario, dict):
        data, source = copy.deepcopy(scenario), "scenario mapping"
    elif isinstance(scenario, (str, os.PathLike)):
        path = Path(scenario)
        if not path.is_file():
            raise ScenarioError(f"scenario={str(scenario)!r} is invalid: not a preset "
                                f"({', '.join(PRESETS)}) and no such file")
        source = str(path)
        data = _read_yaml(path.read_text(), source)
        data.setdefault("name", path.stem)
    else:
        raise ScenarioError(f"scenario={scenario!r} is invalid: must be a preset name "
                            f"({', '.join(PRESETS)}), a path to a YAML file or a mapping")
    data = _resolve(data, source) if data.get("base", "default") is not None else data
    if overrides:
        data = _merge(data, overrides, "overrides")
    data.pop("base", None)
    return scenario_from_dict(data, source)


def save_scenario(scenario: Scenario, path: str | os.PathLike) -> None:
    """Write a complete scenario as YAML, atomically."""
    from solver.atomic_io import atomic_write_text

    data = scenario.to_dict()
    data["base"] = None
    atomic_write_text(path, yaml.safe_dump(data, sort_keys=False))
