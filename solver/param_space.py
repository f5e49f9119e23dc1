"""Dotted parameter names (``vehicle.secondary_kz_N_m``), their values and checked bounds.

A *physical parameter* is a float field of one of the sections ``vehicle``, ``contact``,
``track`` or ``tunnel`` of :class:`~solver.params.ModelParams` (``tunnel.<name>`` are the
fields of :class:`~solver.tunnel.TunnelSection` plus ``tunnel.box_width_m``). ``simulation.*``
(numerical settings) and integer fields (``vehicle.n_cars``) are not parameters in this sense.

Calibration and sensitivity analysis address parameters by these names; every function here
checks its input and raises ``ValueError`` naming the parameter, the value and the allowed
range (the range is the one the parameter dataclass enforces: a value is valid when the whole
:class:`~solver.params.ModelParams` can be built with it).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import fields
from typing import Iterable, Mapping

from .params import ContactParams, ModelParams, TrackParams, VehicleParams
from .tunnel import TunnelSection

__all__ = ["SECTIONS", "parameter_names", "check_parameter_name", "get_value", "with_values",
           "parse_bound", "check_bounds", "default_bounds", "DEFAULT_BOUND_FACTOR", "unique"]

SECTIONS = ("vehicle", "contact", "track", "tunnel")
#: default bounds of a fitted or varied parameter: value / factor .. value * factor
DEFAULT_BOUND_FACTOR = 10.0


def _float_fields(cls: type) -> list[str]:
    return [f.name for f in fields(cls)
            if (f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")) == "float"]


def _section_fields() -> dict[str, list[str]]:
    return {"vehicle": _float_fields(VehicleParams), "contact": _float_fields(ContactParams),
            "track": _float_fields(TrackParams),
            "tunnel": _float_fields(TunnelSection) + ["box_width_m"]}


def parameter_names(section: str | None = None) -> list[str]:
    """Every physical parameter name (``section.field``), or those of one section."""
    secs = _section_fields()
    if section is not None:
        if section not in secs:
            raise ValueError(f"section={section!r} is out of range: must be one of {list(secs)}")
        return [f"{section}.{n}" for n in secs[section]]
    return [f"{s}.{n}" for s, names in secs.items() for n in names]


def check_parameter_name(name: str, what: str = "parameter") -> str:
    """``name`` stripped if it names a physical parameter, else ValueError with suggestions."""
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"{what} name {name!r} is empty: give section.field, e.g. "
                         "vehicle.secondary_kz_N_m")
    n = name.strip()
    secs = _section_fields()
    sec, _, fld = n.partition(".")
    if sec == "simulation":
        raise ValueError(f"{what} {n!r} is a numerical setting (simulation.*), not a physical "
                         "parameter: set it in a --params file instead")
    if not fld or sec not in secs:
        raise ValueError(f"{what} {n!r} does not exist: write section.field with section one of "
                         f"{list(secs)} (e.g. vehicle.secondary_kz_N_m)")
    if fld not in secs[sec]:
        hint = difflib.get_close_matches(n, parameter_names(sec), n=3, cutoff=0.5)
        extra = f"; did you mean {', '.join(hint)}?" if hint else \
            f"; the float fields of {sec} are: {', '.join(secs[sec])}"
        if sec == "vehicle" and fld == "n_cars":
            extra = " (an integer setting, not a fittable parameter)"
        raise ValueError(f"{what} {n!r} does not exist{extra}")
    return n


def get_value(params: ModelParams, name: str) -> float:
    """The current value of parameter ``name`` in ``params``."""
    n = check_parameter_name(name)
    sec, fld = n.split(".", 1)
    obj = getattr(params, sec)
    if sec == "tunnel" and fld != "box_width_m":
        obj = obj.section
    return float(getattr(obj, fld))


def with_values(params: ModelParams, values: Mapping[str, float]) -> ModelParams:
    """A copy of ``params`` with the named parameters set (validated: ValueError if invalid)."""
    by_sec: dict[str, dict[str, float]] = {}
    for name, v in values.items():
        n = check_parameter_name(name)
        sec, fld = n.split(".", 1)
        by_sec.setdefault(sec, {})[fld] = float(v)
    updates = {}
    for sec, kw in by_sec.items():
        obj = getattr(params, sec)
        if sec == "tunnel":
            sec_kw = {k: v for k, v in kw.items() if k != "box_width_m"}
            if sec_kw:
                obj = dataclasses.replace(obj, section=dataclasses.replace(obj.section, **sec_kw))
            if "box_width_m" in kw:
                obj = dataclasses.replace(obj, box_width_m=kw["box_width_m"])
        else:
            obj = dataclasses.replace(obj, **kw)
        updates[sec] = obj
    return dataclasses.replace(params, **updates) if updates else params


def _valid(params: ModelParams, name: str, value: float) -> str | None:
    """None if ``params`` with ``name = value`` is valid, else the validation message."""
    try:
        with_values(params, {name: value})
    except ValueError as exc:
        return str(exc)
    return None


def parse_bound(text: str, option: str = "--bounds") -> tuple[str, float, float]:
    """``"vehicle.secondary_kz_N_m=0.1e6:1e6"`` -> (name, 1e5, 1e6) (name checked, LO < HI)."""
    if not isinstance(text, str) or "=" not in text or ":" not in text.split("=", 1)[1]:
        raise ValueError(f"{option} {text!r} is not NAME=LO:HI (e.g. "
                         "vehicle.secondary_kz_N_m=1e5:1e6)")
    name, rng = text.split("=", 1)
    name = check_parameter_name(name, f"{option} parameter")
    lo_s, hi_s = rng.split(":", 1)
    vals = []
    for label, s in (("LO", lo_s), ("HI", hi_s)):
        try:
            v = float(s)
        except ValueError:
            raise ValueError(f"{option} {text!r}: {label}={s.strip()!r} is not a number") from None
        if not math.isfinite(v):
            raise ValueError(f"{option} {text!r}: {label}={s.strip()!r} is out of range: must be "
                             "finite")
        vals.append(v)
    lo, hi = vals
    if not lo < hi:
        raise ValueError(f"{option} {text!r}: LO={lo:g} is out of range: must be < HI={hi:g}")
    return name, lo, hi


def check_bounds(params: ModelParams, name: str, low: float, high: float,
                 option: str = "--bounds", positive: bool = True) -> tuple[float, float]:
    """(low, high) if both ends are valid values of ``name`` (the whole parameter set can be
    built with each), ``low < high`` and, with ``positive``, ``low > 0`` (log scale)."""
    n = check_parameter_name(name, f"{option} parameter")
    if not low < high:
        raise ValueError(f"{option} {n}={low:g}:{high:g}: LO is out of range: must be < HI")
    if positive and not low > 0.0:
        raise ValueError(f"{option} {n}={low:g}:{high:g}: LO={low:g} is out of range: must be > 0 "
                         "(parameters are fitted on a log scale)")
    for label, v in (("LO", low), ("HI", high)):
        msg = _valid(params, n, v)
        if msg is not None:
            raise ValueError(f"{option} {n}={low:g}:{high:g}: {label}={v:g} is outside the "
                             f"parameter's valid range ({msg})")
    return float(low), float(high)


def default_bounds(params: ModelParams, name: str,
                   factor: float = DEFAULT_BOUND_FACTOR) -> tuple[float, float]:
    """value / factor .. value * factor, each end moved towards the value (geometrically)
    until it is valid (e.g. ``contact.friction`` stays <= 1). ValueError if the value is 0."""
    v = get_value(params, name)
    if not v > 0.0:
        raise ValueError(f"parameter {name} = {v:g} is out of range: must be > 0 to be fitted or "
                         "varied on a log scale (give it a positive value with --params, or "
                         "explicit bounds)")
    ends = []
    for direction in (-1.0, 1.0):
        f = factor
        for _ in range(60):
            cand = v * f ** direction
            if _valid(params, name, cand) is None:
                break
            f = math.sqrt(f)
            if f < 1.0 + 1e-6:
                cand = v
                break
        ends.append(cand)
    return ends[0], ends[1]


def unique(names: Iterable[str], option: str) -> list[str]:
    """Checked names, no duplicates (ValueError naming the duplicate)."""
    out: list[str] = []
    for n in names:
        c = check_parameter_name(n, f"{option} parameter")
        if c in out:
            raise ValueError(f"{option}: parameter {c!r} is given twice")
        out.append(c)
    if not out:
        raise ValueError(f"{option} is empty: give at least one parameter name")
    return out
