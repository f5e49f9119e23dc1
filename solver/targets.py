"""Calibration targets: what the model is fitted to, in one format with two forms.

Every target is checked completely when it is read (:func:`load_target`): a missing field, an
unknown index, a value that cannot be compared on a log scale, a file that does not exist...
raises ``ValueError`` naming the file, the entry and the allowed values, before any simulation.

Form 1: a threshold table (JSON or YAML), the shape ``tunnelgym thresholds --json`` prints::

    {"comfort": {"80": {"10": 0.034, "20": 0.057, ..., "70": null}, "100": {...}},
     "safety": {...},                      # optional; at least one of comfort / safety
     "max_depth_m": 0.4,                   # optional: the depth range studied
     "comfort_index": "car_body_acc_front",  # optional (default), or car_body_acc_centre/_rear
     "irregularity": "none",               # optional: none (default), german-low, german-high
     "n_seeds": 1, "base_seed": 0,         # optional, with irregularity: the seeds averaged
     "source": "...", "description": "...", "quantity": "...", "vehicle": "...", "notes": "..."}

Keys of ``comfort`` / ``safety`` are speeds (km/h), their keys trough wavelengths (m), the
values the threshold depth of a full-wave cosine trough (m, > 0) at which the limit is first
exceeded (comfort: car-body vertical acceleration 1.3 m/s^2; safety: wheel unloading 0.6 or
Q/P 0.8, whichever comes first). ``null`` means "not reached below the depth range studied":
below ``max_depth_m`` when the file (or the caller) gives it, otherwise below the deepest depth
the table reports (the study covered at least that depth). A model threshold below that bound
is penalised, one above it is not.

Form 2: observations (YAML/JSON with a list ``observations``, or CSV, one row each)::

    observations:
      - name: run 7                        # optional label
        speed_kmh: 80
        settlement: {wavelength_m: 40, depth_m: 0.05, centre_m: 0}   # cosine trough
        # or: settlement: {file: profile.csv}    (columns x_m, z_m or z_mm: a sampled profile)
        irregularity: none                 # or {level: german-low, seed: 3}
        # or: {level: german-high, seeds: [1, 2, 3]}  (the model value is the mean over seeds)
        # or: {file: measured.csv}          (the `simulate --irregularity-csv` format)
        index: car_body_acc_front           # one of OBSERVABLE_INDICES
        value: 0.62                         # measured peak (SI units, > 0)
        weight: 1.0                         # optional

The CSV form has one observation per row with the columns ``speed_kmh, index, value`` and
either ``wavelength_m, depth_m`` (optional ``centre_m``) or ``settlement_file``; optional
``irregularity`` (none, german-low, german-high or a CSV file name), ``seed`` (``1;2;3`` for
several), ``weight`` and ``name``. Relative file names are relative to the target file.
"""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Union

import numpy as np
import yaml

from .irregularity import read_irregularity_csv
from .settlement import CosineTrough, SampledProfile, SettlementProfile
from .simulate import SPEED_RANGE_KMH
from .sweeps.thresholds import COMFORT_INDICES, FAST_INDICES

__all__ = ["OBSERVABLE_INDICES", "THRESHOLD_GROUPS", "ThresholdCell", "ThresholdTarget",
           "Observation", "ObservationTarget", "Target", "load_target", "target_from_dict",
           "read_observations_csv", "read_settlement_csv", "check_target_mode", "TargetError"]

#: peak indices an observation may name (all of :func:`solver.simulate.simulate`'s indices)
OBSERVABLE_INDICES = ("car_body_acc_front", "car_body_acc_centre", "car_body_acc_rear",
                      "car_body_roll_acc", "car_body_lateral_acc", "wheel_unloading",
                      "derailment_coefficient", "wheelset_lateral_force", "wheel_load_max",
                      "wheel_load_min", "sperling_vertical", "sperling_lateral")
THRESHOLD_GROUPS = ("comfort", "safety")
_IRREGULARITY_LEVELS = ("none", "german-low", "german-high")
_META_KEYS = ("source", "description", "quantity", "vehicle", "notes", "units", "kind")
_THRESHOLD_KEYS = THRESHOLD_GROUPS + ("max_depth_m", "comfort_index", "irregularity", "n_seeds",
                                      "base_seed")
_OBS_KEYS = ("name", "speed_kmh", "settlement", "irregularity", "index", "value", "weight")
_CSV_COLUMNS = ("name", "speed_kmh", "wavelength_m", "depth_m", "centre_m", "settlement_file",
                "irregularity", "seed", "index", "value", "weight")


class TargetError(ValueError):
    """A target file or mapping is malformed (the message names the file and the entry)."""


# ----------------------------------------------------------------------------- data
@dataclass(frozen=True)
class ThresholdCell:
    """One cell of a threshold table: the depth (m) or None ("not reached")."""

    group: str
    speed_kmh: float
    wavelength_m: float
    depth_m: float | None
    speed_label: str
    wavelength_label: str

    @property
    def label(self) -> str:
        return f"{self.group} {self.speed_label} km/h {self.wavelength_label} m"


@dataclass(frozen=True)
class ThresholdTarget:
    """A threshold table to fit (see the module docstring)."""

    cells: tuple[ThresholdCell, ...]
    max_depth_m: float | None = None
    comfort_index: str = "car_body_acc_front"
    irregularity: str = "none"
    n_seeds: int = 1
    base_seed: int = 0
    source: str = "target"
    kind: str = "thresholds"

    @property
    def null_bound_m(self) -> float | None:
        """A null cell means "threshold above this depth": ``max_depth_m`` if given, else the
        deepest depth the table reports (None if every cell is null)."""
        if self.max_depth_m is not None:
            return self.max_depth_m
        vals = [c.depth_m for c in self.cells if c.depth_m is not None]
        return max(vals) if vals else None

    @property
    def groups(self) -> tuple[str, ...]:
        return tuple(g for g in THRESHOLD_GROUPS if any(c.group == g for c in self.cells))

    @property
    def speeds_kmh(self) -> list[float]:
        return sorted({c.speed_kmh for c in self.cells})

    @property
    def wavelengths_m(self) -> list[float]:
        return sorted({c.wavelength_m for c in self.cells})

    @property
    def labels(self) -> list[str]:
        return [c.label for c in self.cells]

    @property
    def values(self) -> np.ndarray:
        """Target depths (NaN where null)."""
        return np.array([np.nan if c.depth_m is None else c.depth_m for c in self.cells])

    def describe(self) -> str:
        n_null = sum(c.depth_m is None for c in self.cells)
        irr = "no irregularity" if self.irregularity == "none" else (
            f"irregularity {self.irregularity}, {self.n_seeds} seed(s) from {self.base_seed}")
        bound = self.null_bound_m
        nulls = "" if not n_null else (
            f", {n_null} null cell(s) = not reached below {bound:g} m"
            + ("" if self.max_depth_m is not None else " (the deepest depth reported)")
            if bound is not None else f", {n_null} null cell(s) (ignored)")
        return (f"threshold table {self.source}: {'/'.join(self.groups)}, "
                f"{len(self.speeds_kmh)} speed(s) x {len(self.wavelengths_m)} wavelength(s), "
                f"{len(self.cells)} cell(s){nulls}; {irr}; comfort index {self.comfort_index}")

    def summary(self, values: Any = None) -> dict[str, Any]:
        """The ``thresholds --json`` shape of this table (or of ``values``, one per cell)."""
        vals = list(self.values) if values is None else list(values)
        out: dict[str, Any] = {}
        for c, v in zip(self.cells, vals):
            v = None if v is None or not np.isfinite(v) else float(v)
            out.setdefault(c.group, {}).setdefault(c.speed_label, {})[c.wavelength_label] = v
        return out


@dataclass(frozen=True, eq=False)
class Observation:
    """One measured peak index: the run it was measured on and the value (SI units)."""

    name: str
    speed_kmh: float
    settlement: SettlementProfile
    settlement_desc: str
    irregularity: Any  # "none" | "german-low" | "german-high" | IrregularityProfile
    irregularity_desc: str
    seeds: tuple
    index: str
    value: float
    weight: float = 1.0

    @property
    def label(self) -> str:
        return self.name


@dataclass(frozen=True, eq=False)
class ObservationTarget:
    """Observations to fit (see the module docstring)."""

    observations: tuple[Observation, ...]
    source: str = "target"
    kind: str = "observations"

    @property
    def labels(self) -> list[str]:
        return [o.name for o in self.observations]

    @property
    def values(self) -> np.ndarray:
        return np.array([o.value for o in self.observations])

    @property
    def indices(self) -> list[str]:
        return sorted({o.index for o in self.observations})

    def describe(self) -> str:
        return (f"{len(self.observations)} observation(s) from {self.source}: indices "
                f"{', '.join(self.indices)}")


Target = Union[ThresholdTarget, ObservationTarget]


# ----------------------------------------------------------------------------- helpers
def _err(source: str, msg: str) -> TargetError:
    return TargetError(f"{source}: {msg}")


def _number(source: str, path: str, value: Any, *, low: float | None = None,
            high: float | None = None, low_open: bool = False) -> float:
    if isinstance(value, bool) or value is None:
        raise _err(source, f"{path}={value!r} is not a number")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise _err(source, f"{path}={value!r} is not a number") from None
    if not math.isfinite(v):
        raise _err(source, f"{path}={value!r} is out of range: must be finite")
    bad_low = low is not None and (v <= low if low_open else v < low)
    if bad_low or (high is not None and v > high):
        parts = ([f"{'>' if low_open else '>='} {low:g}"] if low is not None else []) + (
            [f"<= {high:g}"] if high is not None else [])
        raise _err(source, f"{path}={value!r} is out of range: must be {' and '.join(parts)}")
    return v


def _integer(source: str, path: str, value: Any, low: int = 0, high: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise _err(source, f"{path}={value!r} is not an integer")
    try:
        f = float(value)
    except ValueError:
        raise _err(source, f"{path}={value!r} is not an integer") from None
    if not math.isfinite(f) or int(f) != f:
        raise _err(source, f"{path}={value!r} is not an integer")
    v = int(f)
    if v < low or (high is not None and v > high):
        raise _err(source, f"{path}={value!r} is out of range: must be >= {low}"
                           + (f" and <= {high}" if high is not None else ""))
    return v


def _resolve(base_dir: Path | None, name: str) -> Path:
    p = Path(os.path.expanduser(str(name)))
    if not p.is_absolute() and base_dir is not None:
        p = base_dir / p
    return p


def _speed_range() -> tuple[float, float]:
    return SPEED_RANGE_KMH


def _fmt(v: float) -> str:
    return f"{v:g}"


# ----------------------------------------------------------------------------- threshold form
def _threshold_target(data: dict[str, Any], source: str, max_depth_m: float | None) -> ThresholdTarget:
    unknown = sorted(set(data) - set(_THRESHOLD_KEYS) - set(_META_KEYS))
    if unknown:
        raise _err(source, f"unknown key(s) {unknown} in a threshold table; allowed: "
                           f"{list(_THRESHOLD_KEYS)} and the descriptive keys {list(_META_KEYS)}")
    if max_depth_m is None and data.get("max_depth_m") is not None:
        max_depth_m = _number(source, "max_depth_m", data["max_depth_m"], low=0.0, high=10.0,
                              low_open=True)
    elif max_depth_m is not None:
        max_depth_m = _number(source, "max depth (--max-depth)", max_depth_m, low=0.0, high=10.0,
                              low_open=True)
    comfort_index = data.get("comfort_index", "car_body_acc_front")
    if comfort_index not in COMFORT_INDICES:
        raise _err(source, f"comfort_index={comfort_index!r} is an unknown index: must be one of "
                           f"{list(COMFORT_INDICES)}")
    irregularity = data.get("irregularity", "none")
    if irregularity is None:
        irregularity = "none"
    if irregularity not in _IRREGULARITY_LEVELS:
        raise _err(source, f"irregularity={irregularity!r} is invalid: must be one of "
                           f"{list(_IRREGULARITY_LEVELS)}")
    n_seeds = _integer(source, "n_seeds", data.get("n_seeds", 1), 1, 1000)
    base_seed = _integer(source, "base_seed", data.get("base_seed", 0), 0)
    lo_v, hi_v = _speed_range()
    cells: list[ThresholdCell] = []
    for group in THRESHOLD_GROUPS:
        if group not in data:
            continue
        table = data[group]
        if not isinstance(table, dict) or not table:
            raise _err(source, f"{group} must be a non-empty mapping speed -> {{wavelength: depth}}, "
                               f"got {table!r}")
        seen_speeds: dict[float, str] = {}
        for sk, row in table.items():
            v = _number(source, f"{group}: speed {sk!r}", sk, low=lo_v, high=hi_v)
            if v in seen_speeds:
                raise _err(source, f"{group}: speed {sk!r} is given twice (also as "
                                   f"{seen_speeds[v]!r})")
            seen_speeds[v] = str(sk)
            if not isinstance(row, dict) or not row:
                raise _err(source, f"{group}.{sk} must be a non-empty mapping wavelength -> depth "
                                   f"(m) or null, got {row!r}")
            seen_w: dict[float, str] = {}
            for wk, depth in row.items():
                w = _number(source, f"{group}.{sk}: wavelength {wk!r}", wk, low=0.5, high=2000.0)
                if w in seen_w:
                    raise _err(source, f"{group}.{sk}: wavelength {wk!r} is given twice")
                seen_w[w] = str(wk)
                path = f"{group}.{sk}.{wk}"
                if depth is None:
                    d = None
                else:
                    d = _number(source, path, depth, low=0.0, high=10.0, low_open=True)
                    if max_depth_m is not None and d > max_depth_m:
                        raise _err(source, f"{path}={depth!r} is out of range: must be <= "
                                           f"max_depth_m={max_depth_m:g} (the depth range studied)")
                cells.append(ThresholdCell(group, v, w, d, _label(sk), _label(wk)))
    if not cells:
        raise _err(source, f"a threshold table needs a 'comfort' and/or 'safety' table; found "
                           f"keys {sorted(data)}")
    if all(c.depth_m is None for c in cells) and max_depth_m is None:
        raise _err(source, "every cell is null and no max_depth_m is given: nothing to fit "
                           "(give the depth range studied as max_depth_m)")
    return ThresholdTarget(tuple(cells), max_depth_m, comfort_index, irregularity, n_seeds,
                           base_seed, source)


def _label(key: Any) -> str:
    """A speed or wavelength label as written in the file (``80``, ``"10"``, ``12.5``)."""
    return str(key).strip()


# ----------------------------------------------------------------------------- observations
def read_settlement_csv(path: str | os.PathLike) -> SampledProfile:
    """A sampled settlement profile: CSV with columns ``x_m`` and ``z_m`` (or ``z_mm``)."""
    p = str(path)
    if not os.path.isfile(p):
        raise TargetError(f"{p}: settlement profile file does not exist")
    try:
        with open(p, newline="", encoding="utf-8") as fh:
            rows = [(i, r) for i, r in enumerate(csv.reader(fh), start=1)
                    if any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise TargetError(f"{p}: cannot read settlement profile: {exc}") from None
    if not rows:
        raise TargetError(f"{p}: settlement profile is empty: a header row x_m,z_m is required")
    header = [h.strip().lower() for h in rows[0][1]]
    if "x_m" not in header or not ({"z_m", "z_mm"} & set(header)):
        raise TargetError(f"{p}: line {rows[0][0]}: settlement profile needs columns x_m and z_m "
                          f"(or z_mm), got {header}")
    ix_ = header.index("x_m")
    zkey = "z_m" if "z_m" in header else "z_mm"
    iz, scale = header.index(zkey), (1.0 if zkey == "z_m" else 1e-3)
    xs, zs = [], []
    for ln, r in rows[1:]:
        try:
            xs.append(float(r[ix_]))
            zs.append(float(r[iz]) * scale)
        except (ValueError, IndexError):
            raise TargetError(f"{p}: line {ln}: {r!r} is not two numbers x_m, {zkey}") from None
    try:
        return SampledProfile(np.array(xs), np.array(zs))
    except ValueError as exc:
        raise TargetError(f"{p}: {exc}") from None


def _settlement(source: str, path: str, spec: Any, base_dir: Path | None
                ) -> tuple[SettlementProfile, str]:
    if not isinstance(spec, dict):
        raise _err(source, f"{path}={spec!r} is invalid: must be {{wavelength_m, depth_m[, "
                           "centre_m]}} (cosine trough) or {file: profile.csv}")
    if "file" in spec:
        extra = sorted(set(spec) - {"file"})
        if extra:
            raise _err(source, f"{path}: unknown key(s) {extra} next to 'file'")
        f = _resolve(base_dir, spec["file"])
        try:
            prof = read_settlement_csv(f)
        except TargetError as exc:
            raise TargetError(f"{source}: {path}: {exc}") from None
        return prof, f"sampled profile {f.name}"
    allowed = {"wavelength_m", "depth_m", "centre_m", "shape"}
    extra = sorted(set(spec) - allowed)
    if extra:
        raise _err(source, f"{path}: unknown key(s) {extra}; allowed: {sorted(allowed)} or 'file'")
    if spec.get("shape", "cosine") != "cosine":
        raise _err(source, f"{path}.shape={spec['shape']!r} is invalid: must be 'cosine' (or give "
                           "a sampled profile as file)")
    for k in ("wavelength_m", "depth_m"):
        if k not in spec:
            raise _err(source, f"{path}: missing field {k!r} (a cosine trough needs wavelength_m "
                               "and depth_m)")
    w = _number(source, f"{path}.wavelength_m", spec["wavelength_m"], low=0.5, high=2000.0)
    d = _number(source, f"{path}.depth_m", spec["depth_m"], low=0.0, high=10.0)
    c = _number(source, f"{path}.centre_m", spec.get("centre_m", 0.0), low=-1e6, high=1e6)
    return CosineTrough(w, d, c), f"cosine {w:g} m x {d * 1e3:g} mm"


def _irregularity(source: str, path: str, spec: Any, base_dir: Path | None
                  ) -> tuple[Any, str, tuple]:
    if spec is None or spec == "none":
        return "none", "none", (None,)
    if isinstance(spec, str):
        if spec in ("german-low", "german-high"):
            raise _err(source, f"{path}={spec!r}: a random irregularity needs its seed(s): write "
                               f"{{level: {spec}, seed: N}} or seeds: [..]")
        raise _err(source, f"{path}={spec!r} is invalid: must be none, {{level: german-low|"
                           "german-high, seed(s): ..}} or {file: measured.csv}")
    if not isinstance(spec, dict):
        raise _err(source, f"{path}={spec!r} is invalid: must be none, {{level, seed(s)}} or "
                           "{file}")
    if "file" in spec:
        extra = sorted(set(spec) - {"file"})
        if extra:
            raise _err(source, f"{path}: unknown key(s) {extra} next to 'file'")
        f = _resolve(base_dir, spec["file"])
        try:
            prof = read_irregularity_csv(f)
        except ValueError as exc:
            raise TargetError(f"{source}: {path}: {exc}") from None
        return prof, f"measured {f.name}", (None,)
    extra = sorted(set(spec) - {"level", "seed", "seeds"})
    if extra:
        raise _err(source, f"{path}: unknown key(s) {extra}; allowed: level, seed, seeds, file")
    level = spec.get("level")
    if level not in ("german-low", "german-high", "none"):
        raise _err(source, f"{path}.level={level!r} is invalid: must be german-low, german-high "
                           "or none")
    if level == "none":
        return "none", "none", (None,)
    if ("seed" in spec) == ("seeds" in spec):
        raise _err(source, f"{path}: give exactly one of seed: N or seeds: [N, ...] for {level}")
    raw = [spec["seed"]] if "seed" in spec else spec["seeds"]
    if not isinstance(raw, (list, tuple)) or not raw:
        raise _err(source, f"{path}.seeds={raw!r} is invalid: must be a non-empty list of integers")
    seeds = tuple(_integer(source, f"{path}.seed", s, 0) for s in raw)
    if len(set(seeds)) != len(seeds):
        raise _err(source, f"{path}.seeds={list(seeds)} has duplicates")
    return level, f"{level} seed(s) {','.join(map(str, seeds))}", seeds


def _observation(source: str, i: int, entry: Any, base_dir: Path | None,
                 names: set[str]) -> Observation:
    path = f"observations[{i}]"
    if not isinstance(entry, dict):
        raise _err(source, f"{path}={entry!r} is invalid: must be a mapping with fields "
                           f"{list(_OBS_KEYS)}")
    unknown = sorted(set(entry) - set(_OBS_KEYS))
    if unknown:
        raise _err(source, f"{path}: unknown field(s) {unknown}; allowed: {list(_OBS_KEYS)}")
    for k in ("speed_kmh", "settlement", "index", "value"):
        if k not in entry:
            raise _err(source, f"{path}: missing field {k!r}")
    lo_v, hi_v = _speed_range()
    speed = _number(source, f"{path}.speed_kmh", entry["speed_kmh"], low=lo_v, high=hi_v)
    index = entry["index"]
    if index not in OBSERVABLE_INDICES:
        raise _err(source, f"{path}.index={index!r} is an unknown index: must be one of "
                           f"{list(OBSERVABLE_INDICES)}")
    value = _number(source, f"{path}.value", entry["value"], low=0.0, low_open=True)
    weight = _number(source, f"{path}.weight", entry.get("weight", 1.0), low=0.0, low_open=True)
    settle, sdesc = _settlement(source, f"{path}.settlement", entry["settlement"], base_dir)
    irr, idesc, seeds = _irregularity(source, f"{path}.irregularity",
                                      entry.get("irregularity", "none"), base_dir)
    if settle.is_zero() and isinstance(irr, str) and irr == "none":
        raise _err(source, f"{path}: no settlement (depth 0) and no irregularity: the track is "
                           "smooth and every index is zero")
    name = entry.get("name")
    name = str(name) if name is not None else f"#{i + 1} {index} {speed:g} km/h {sdesc}"
    if name in names:
        raise _err(source, f"{path}.name={name!r} is given twice: names must be unique")
    names.add(name)
    return Observation(name, speed, settle, sdesc, irr, idesc, seeds, index, value, weight)


def _observation_target(data: dict[str, Any], source: str, base_dir: Path | None
                        ) -> ObservationTarget:
    unknown = sorted(set(data) - {"observations"} - set(_META_KEYS))
    if unknown:
        raise _err(source, f"unknown key(s) {unknown} next to 'observations'; allowed: "
                           f"observations and the descriptive keys {list(_META_KEYS)}")
    obs = data["observations"]
    if not isinstance(obs, list) or not obs:
        raise _err(source, f"observations={obs!r} is invalid: must be a non-empty list")
    names: set[str] = set()
    return ObservationTarget(tuple(_observation(source, i, e, base_dir, names)
                                   for i, e in enumerate(obs)), source)


def read_observations_csv(path: str | os.PathLike) -> ObservationTarget:
    """Observations from a CSV file (one per row; see the module docstring)."""
    p = Path(path)
    src = str(p)
    try:
        with open(p, newline="", encoding="utf-8") as fh:
            lines = [(i, r) for i, r in enumerate(csv.reader(fh), start=1)
                     if any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise TargetError(f"{src}: cannot read: {exc}") from None
    if not lines:
        raise TargetError(f"{src}: file is empty: a header row is required (columns "
                          f"{list(_CSV_COLUMNS)})")
    hl, header = lines[0]
    cols = [h.strip().lower() for h in header]
    bad = [c for c in cols if c not in _CSV_COLUMNS]
    if bad:
        raise TargetError(f"{src}: line {hl}: unknown column(s) {bad}; allowed: "
                          f"{list(_CSV_COLUMNS)}")
    if len(set(cols)) != len(cols):
        raise TargetError(f"{src}: line {hl}: a column is given twice in {cols}")
    for c in ("speed_kmh", "index", "value"):
        if c not in cols:
            raise TargetError(f"{src}: line {hl}: missing column {c!r}")
    if "settlement_file" not in cols and not {"wavelength_m", "depth_m"} <= set(cols):
        raise TargetError(f"{src}: line {hl}: missing column(s): give wavelength_m and depth_m "
                          "(cosine trough) or settlement_file")
    entries = []
    for ln, r in lines[1:]:
        if len(r) != len(cols):
            raise TargetError(f"{src}: line {ln}: {len(r)} value(s), the header has {len(cols)}")
        row = {c: v.strip() for c, v in zip(cols, r)}
        e: dict[str, Any] = {"speed_kmh": row["speed_kmh"], "index": row["index"],
                             "value": row["value"]}
        if row.get("name"):
            e["name"] = row["name"]
        if row.get("weight"):
            e["weight"] = row["weight"]
        if row.get("settlement_file"):
            e["settlement"] = {"file": row["settlement_file"]}
        else:
            e["settlement"] = {k: row[k] for k in ("wavelength_m", "depth_m", "centre_m")
                               if row.get(k)}
        irr = row.get("irregularity") or "none"
        if irr in ("german-low", "german-high"):
            seeds = [s for s in (row.get("seed") or "").split(";") if s.strip()]
            e["irregularity"] = {"level": irr, "seeds": seeds} if seeds else irr
        elif irr == "none":
            e["irregularity"] = "none"
        else:
            e["irregularity"] = {"file": irr}
        entries.append((ln, e))
    if not entries:
        raise TargetError(f"{src}: no observation rows below the header")
    names: set[str] = set()
    obs = []
    for i, (ln, e) in enumerate(entries):
        try:
            obs.append(_observation(f"{src}: line {ln}", i, e, p.parent, names))
        except TargetError as exc:
            raise TargetError(str(exc).replace(f"observations[{i}]", "row")) from None
    return ObservationTarget(tuple(obs), src)


# ----------------------------------------------------------------------------- entry points
def target_from_dict(data: Any, source: str = "target", base_dir: str | os.PathLike | None = None,
                     max_depth_m: float | None = None) -> Target:
    """A checked target from a mapping (either form; see the module docstring)."""
    if not isinstance(data, dict):
        raise _err(source, f"top level must be a mapping, got {type(data).__name__}")
    bd = Path(base_dir) if base_dir is not None else None
    kind = data.get("kind")
    has_obs = "observations" in data
    has_tab = any(g in data for g in THRESHOLD_GROUPS)
    if kind is not None and kind not in ("thresholds", "observations"):
        raise _err(source, f"kind={kind!r} is invalid: must be 'thresholds' or 'observations'")
    if has_obs and has_tab:
        raise _err(source, "both 'observations' and a threshold table ('comfort'/'safety'): give "
                           "one form per file")
    if kind == "observations" or (kind is None and has_obs):
        if not has_obs:
            raise _err(source, "kind is 'observations' but there is no 'observations' list")
        if max_depth_m is not None:
            raise _err(source, "a max depth applies to threshold tables, not to observations")
        return _observation_target(data, source, bd)
    if kind == "thresholds" or has_tab:
        return _threshold_target(data, source, max_depth_m)
    raise _err(source, f"not a target: needs 'comfort'/'safety' (a threshold table) or "
                       f"'observations'; found keys {sorted(data)}")


def load_target(path: str | os.PathLike, max_depth_m: float | None = None) -> Target:
    """Read and check a target file: ``.json``, ``.yaml``/``.yml`` (either form) or ``.csv``
    (observations). ``max_depth_m`` sets (or overrides) a threshold table's depth range."""
    p = Path(path)
    src = str(p)
    if not p.is_file():
        raise TargetError(f"target file {src!r} does not exist")
    suffix = p.suffix.lower()
    if suffix == ".csv":
        if max_depth_m is not None:
            raise TargetError(f"{src}: a max depth applies to threshold tables, not to "
                              "observations")
        return read_observations_csv(p)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise TargetError(f"{src}: cannot read: {exc}") from None
    if suffix == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise TargetError(f"{src}: not valid JSON: {exc}") from None
    elif suffix in (".yaml", ".yml"):
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise TargetError(f"{src}: not valid YAML: {exc}") from None
    else:
        raise TargetError(f"target file {src!r}: unknown format: the name must end in .json, "
                          ".yaml, .yml or .csv")
    return target_from_dict(data, src, p.parent, max_depth_m)


def check_target_mode(target: Target, mode: str) -> None:
    """ValueError if the fast evaluator cannot compute what ``target`` holds (``mode='fast'``)."""
    if mode not in ("fast", "full"):
        raise ValueError(f"mode={mode!r} is out of range: must be 'fast' or 'full'")
    if mode != "fast":
        return
    if isinstance(target, ThresholdTarget):
        if target.comfort_index not in FAST_INDICES:
            raise ValueError(f"{target.source}: comfort_index={target.comfort_index!r} is not "
                             f"computed by the fast evaluator (it has "
                             f"{[k for k in FAST_INDICES if k.startswith('car_body')]}): use "
                             "--mode full")
        return
    bad = sorted({o.index for o in target.observations if o.index not in FAST_INDICES})
    if bad:
        raise ValueError(f"{target.source}: index(es) {bad} are not computed by the fast "
                         f"evaluator (it has {list(FAST_INDICES)}): use --mode full")
