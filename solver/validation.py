"""Argument checks that raise ValueError naming the parameter, its value and the allowed range."""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any


def check_range(
    name: str,
    value: float,
    low: float | None = None,
    high: float | None = None,
    *,
    low_inclusive: bool = True,
    high_inclusive: bool = True,
) -> float:
    """Return ``value`` as float if ``low <= value <= high`` (bounds optional), else raise ValueError.

    The message has the form ``"name=value is out of range: must be > 0"``.
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} is out of range: must be a finite number") from None
    if not math.isfinite(v):
        raise ValueError(f"{name}={value!r} is out of range: must be finite")
    ok_low = low is None or (v >= low if low_inclusive else v > low)
    ok_high = high is None or (v <= high if high_inclusive else v < high)
    if not (ok_low and ok_high):
        parts = []
        if low is not None:
            parts.append(f"{'>=' if low_inclusive else '>'} {low:g}")
        if high is not None:
            parts.append(f"{'<=' if high_inclusive else '<'} {high:g}")
        raise ValueError(f"{name}={value!r} is out of range: must be {' and '.join(parts)}")
    return v


def check_finite(name: str, value: float) -> float:
    """Raise unless ``value`` is a finite number."""
    return check_range(name, value)


def check_positive(name: str, value: float) -> float:
    """Raise unless ``value > 0``."""
    return check_range(name, value, 0.0, None, low_inclusive=False)


def check_nonnegative(name: str, value: float) -> float:
    """Raise unless ``value >= 0``."""
    return check_range(name, value, 0.0, None)


def check_int_range(name: str, value: int, low: int, high: int | None = None) -> int:
    """Raise unless ``value`` is an integer with ``low <= value (<= high)``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or int(value) != value:
        raise ValueError(f"{name}={value!r} is not an integer")
    v = int(value)
    if v < low or (high is not None and v > high):
        rng = f">= {low}" + (f" and <= {high}" if high is not None else "")
        raise ValueError(f"{name}={value!r} is out of range: must be {rng}")
    return v


def coerce_field(name: str, value: Any, annotation: str) -> Any:
    """A value read from a parameter file, checked against its field's annotation.

    ``float`` / ``int`` fields take numbers (not booleans, lists or mappings); a string that
    reads as a number is converted (YAML 1.1 reads ``2.059e11`` without a dot-sign exponent
    as text); ``... | None`` fields also take null; ``str`` fields take strings. Anything else
    raises ValueError naming the field, the value and the allowed type.
    """
    optional = annotation.replace(" ", "").endswith("|None")
    base = annotation.split("|")[0].strip()
    if value is None:
        if optional:
            return None
        raise ValueError(f"{name}=None is invalid: must be {_kind(base)}")
    if base == "str":
        if not isinstance(value, str):
            raise ValueError(f"{name}={value!r} is invalid: must be a string")
        return value
    if base not in ("float", "int"):
        return value
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            raise ValueError(f"{name}={value!r} is invalid: must be {_kind(base, optional)}") from None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name}={value!r} is invalid: must be {_kind(base, optional)}")
    if base == "int":
        if not math.isfinite(value) or int(value) != value:
            raise ValueError(f"{name}={value!r} is invalid: must be {_kind(base, optional)}")
        return int(value)
    return float(value)



def coerce_fields(cls: type, values: dict[str, Any], source: str) -> dict[str, Any]:
    """``values`` (field name -> value read from a parameter file) checked field by field against
    the annotations of the dataclass ``cls`` (:func:`coerce_field`); ``source`` prefixes the names."""
    types = {f.name: f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
             for f in fields(cls)}
    return {k: coerce_field(f"{source}.{k}", v, types[k]) for k, v in values.items()}

def _kind(base: str, optional: bool = False) -> str:
    k = {"float": "a number", "int": "an integer"}.get(base, base)
    return k + (" or null" if optional else "")
