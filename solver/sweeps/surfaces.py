"""Response surfaces: peak indices over speed x wavelength x depth of a cosine trough.

:func:`compute_surface` simulates every (speed, wavelength, depth) point (one parallel task per
(speed, wavelength) cell, running all its depths; per-cell on-disk cache keyed like the
thresholds) and returns a :class:`ResponseSurface`: the axes plus, per index, an array of shape
(n_speeds, n_wavelengths, n_depths) (NaN where the run diverged), and boolean arrays
``contact_lost`` and ``diverged``. It saves to / loads from ``.npz`` or ``.json``.

The published figures (docs/model.md, 'What the published study reports') are cuts of it:
influence of amplitude (index vs depth, one curve per wavelength), of wavelength (index vs
wavelength, one curve per speed) and of speed (index vs speed, one curve per wavelength); see
:mod:`tunnelgym.plot_sweeps`.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..exceptions import SolverDivergenceError
from ..params import ModelParams, params_to_dict
from ..simulate import cosine_trough, simulate
from ..validation import check_int_range, check_range
from .driver import run_cells, validate_common
from .parallel import blas_threads
from .result_cache import ResultCache, atomic_write_json, atomic_write_npz, load_json, load_npz
from .thresholds import canonical_irregularity

__all__ = ["SURFACE_INDICES", "SurfaceTask", "SurfaceCell", "surface_cell", "ResponseSurface",
           "compute_surface", "CACHE_NAMESPACE"]

CACHE_NAMESPACE = "surfaces-v1"
#: indices stored in a surface (all peaks after the 20 Hz low-pass, docs/model.md, 'Indices and limits')
SURFACE_INDICES = ("car_body_acc_front", "car_body_acc_centre", "car_body_acc_rear",
                   "car_body_lateral_acc", "wheel_unloading", "derailment_coefficient",
                   "wheelset_lateral_force", "wheel_load_max", "wheel_load_min",
                   "sperling_vertical")


@dataclass(frozen=True)
class SurfaceTask:
    speed_kmh: float
    wavelength_m: float
    depths_m: tuple[float, ...]
    irregularity: str
    seed: int | None
    params: ModelParams
    mode: str

    def cache_payload(self) -> dict[str, Any]:
        return {"kind": "surface-cell", "params": params_to_dict(self.params),
                "speed_kmh": self.speed_kmh, "wavelength_m": self.wavelength_m,
                "depths_m": list(self.depths_m), "irregularity": self.irregularity,
                "seed": self.seed, "mode": self.mode, "indices": list(SURFACE_INDICES)}

    def cost(self) -> float:
        return len(self.depths_m) * (self.wavelength_m + 60.0) / self.speed_kmh


@dataclass
class SurfaceCell:
    speed_kmh: float
    wavelength_m: float
    indices: dict[str, list[float]]  # per depth, NaN where diverged
    contact_lost: list[bool]
    diverged: list[bool]

    def to_dict(self) -> dict[str, Any]:
        return {"speed_kmh": self.speed_kmh, "wavelength_m": self.wavelength_m,
                "indices": {k: [None if not np.isfinite(x) else x for x in v]
                            for k, v in self.indices.items()},
                "contact_lost": list(self.contact_lost), "diverged": list(self.diverged)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "SurfaceCell":
        return cls(float(d["speed_kmh"]), float(d["wavelength_m"]),
                   {k: [np.nan if x is None else float(x) for x in v]
                    for k, v in d["indices"].items()},
                   [bool(x) for x in d["contact_lost"]], [bool(x) for x in d["diverged"]])


def surface_cell(task: SurfaceTask) -> SurfaceCell:
    """Every depth of one (speed, wavelength) cell (the parallel task)."""
    with blas_threads(1):  # faster, and bit-identical results whatever the executor
        return _surface_cell(task)


def _surface_cell(task: SurfaceTask) -> SurfaceCell:
    idx: dict[str, list[float]] = {k: [] for k in SURFACE_INDICES}
    lost, div = [], []
    for d in task.depths_m:
        try:
            r = simulate(task.speed_kmh, settlement=cosine_trough(task.wavelength_m, d),
                         irregularity=task.irregularity,
                         seed=task.seed if task.irregularity != "none" else None,
                         params=task.params, mode=task.mode)
        except SolverDivergenceError:
            for k in SURFACE_INDICES:
                idx[k].append(np.nan)
            lost.append(False)
            div.append(True)
            continue
        for k in SURFACE_INDICES:
            idx[k].append(float(r.indices.get(k, np.nan)))
        lost.append(bool(r.contact_lost))
        div.append(False)
    return SurfaceCell(task.speed_kmh, task.wavelength_m, idx, lost, div)


@dataclass
class ResponseSurface:
    """Peak indices on the grid speeds x wavelengths x depths (axis order of every array)."""

    speeds_kmh: np.ndarray
    wavelengths_m: np.ndarray
    depths_m: np.ndarray
    indices: dict[str, np.ndarray]
    contact_lost: np.ndarray
    diverged: np.ndarray
    irregularity: str = "none"
    seed: int | None = None
    mode: str = "full"
    meta: dict[str, Any] = field(default_factory=dict)

    AXES = ("speed_kmh", "wavelength_m", "depth_m")

    def __post_init__(self) -> None:
        self.speeds_kmh = np.asarray(self.speeds_kmh, float)
        self.wavelengths_m = np.asarray(self.wavelengths_m, float)
        self.depths_m = np.asarray(self.depths_m, float)
        shape = self.shape
        self.indices = {k: np.asarray(v, float) for k, v in self.indices.items()}
        self.contact_lost = np.asarray(self.contact_lost, bool)
        self.diverged = np.asarray(self.diverged, bool)
        for k, v in list(self.indices.items()) + [("contact_lost", self.contact_lost),
                                                  ("diverged", self.diverged)]:
            if v.shape != shape:
                raise ValueError(f"ResponseSurface.{k} has shape {v.shape}, expected {shape}")

    @property
    def shape(self) -> tuple[int, int, int]:
        return (self.speeds_kmh.size, self.wavelengths_m.size, self.depths_m.size)

    def index(self, name: str) -> np.ndarray:
        try:
            return self.indices[name]
        except KeyError:
            raise KeyError(f"surface has no index {name!r}; have {sorted(self.indices)}") from None

    def cut(self, name: str, speed_kmh: float | None = None, wavelength_m: float | None = None,
            depth_m: float | None = None) -> np.ndarray:
        """The index with the given axes fixed at their nearest grid values."""
        a = self.index(name)
        sl: list[Any] = [slice(None)] * 3
        for ax, (val, grid) in enumerate(((speed_kmh, self.speeds_kmh),
                                          (wavelength_m, self.wavelengths_m),
                                          (depth_m, self.depths_m))):
            if val is not None:
                sl[ax] = int(np.argmin(np.abs(grid - float(val))))
        return a[tuple(sl)]

    # ---- I/O
    def to_arrays(self) -> dict[str, np.ndarray]:
        out = {"speeds_kmh": self.speeds_kmh, "wavelengths_m": self.wavelengths_m,
               "depths_m": self.depths_m, "contact_lost": self.contact_lost,
               "diverged": self.diverged,
               "meta_json": np.asarray(json.dumps({
                   "irregularity": self.irregularity, "seed": self.seed, "mode": self.mode,
                   "axes": list(self.AXES), "indices": sorted(self.indices),
                   "meta": self.meta}))}
        for k, v in self.indices.items():
            out[f"index__{k}"] = v
        return out

    @classmethod
    def from_arrays(cls, a: dict[str, np.ndarray]) -> "ResponseSurface":
        meta = json.loads(str(a["meta_json"]))
        idx = {k[len("index__"):]: v for k, v in a.items() if k.startswith("index__")}
        return cls(a["speeds_kmh"], a["wavelengths_m"], a["depths_m"], idx, a["contact_lost"],
                   a["diverged"], meta.get("irregularity", "none"), meta.get("seed"),
                   meta.get("mode", "full"), meta.get("meta", {}))

    def to_dict(self) -> dict[str, Any]:
        def lst(x: np.ndarray) -> Any:
            return np.where(np.isfinite(x), x, np.nan).tolist() if x.dtype.kind == "f" else x.tolist()

        def clean(v: Any) -> Any:
            if isinstance(v, list):
                return [clean(u) for u in v]
            return None if isinstance(v, float) and not np.isfinite(v) else v

        return {"axes": list(self.AXES), "speeds_kmh": self.speeds_kmh.tolist(),
                "wavelengths_m": self.wavelengths_m.tolist(), "depths_m": self.depths_m.tolist(),
                "indices": {k: clean(lst(v)) for k, v in self.indices.items()},
                "contact_lost": self.contact_lost.tolist(), "diverged": self.diverged.tolist(),
                "irregularity": self.irregularity, "seed": self.seed, "mode": self.mode,
                "meta": self.meta}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "ResponseSurface":
        def arr(v: Any) -> np.ndarray:
            return np.array(v, dtype=float) if v is not None else v

        idx = {k: np.array([[[np.nan if x is None else x for x in row] for row in plane]
                            for plane in v], dtype=float) for k, v in d["indices"].items()}
        return cls(arr(d["speeds_kmh"]), arr(d["wavelengths_m"]), arr(d["depths_m"]), idx,
                   np.array(d["contact_lost"], bool), np.array(d["diverged"], bool),
                   d.get("irregularity", "none"), d.get("seed"), d.get("mode", "full"),
                   d.get("meta", {}))

    def save(self, path: str | os.PathLike) -> Path:
        """Write to ``.npz`` (arrays) or ``.json`` (nested lists, null = diverged), atomically."""
        p = Path(path)
        if p.suffix.lower() == ".npz":
            return atomic_write_npz(p, self.to_arrays())
        if p.suffix.lower() == ".json":
            return atomic_write_json(p, self.to_dict())
        raise ValueError(f"surface file {str(p)!r} is out of range: its name must end in .npz "
                         "or .json")

    @classmethod
    def load(cls, path: str | os.PathLike) -> "ResponseSurface":
        p = Path(path)
        if not p.is_file():
            raise ValueError(f"surface file {str(p)!r} does not exist")
        if p.suffix.lower() == ".npz":
            return cls.from_arrays(load_npz(p))
        if p.suffix.lower() == ".json":
            return cls.from_dict(load_json(p))
        raise ValueError(f"surface file {str(p)!r} is out of range: its name must end in .npz "
                         "or .json")


def compute_surface(
    speeds_kmh: Sequence[float],
    wavelengths_m: Sequence[float],
    depths_m: Sequence[float],
    *,
    irregularity: str = "none",
    seed: int | None = 0,
    params: ModelParams | None = None,
    mode: str = "full",
    executor: Any = None,
    workers: int | None = None,
    dask_address: Any = None,
    use_cache: bool = True,
    cache_dir: str | os.PathLike | None = None,
    progress: bool = False,
) -> ResponseSurface:
    """Peak indices at every (speed, wavelength, depth); see the module docstring.

    ``seed``: the irregularity sample (one seed for the whole surface; ignored without
    irregularity). Executors and cache as in :func:`solver.sweeps.thresholds.compute_thresholds`.
    """
    t0 = time.perf_counter()
    speeds, waves = validate_common(speeds_kmh, wavelengths_m, mode)
    depths = [check_range(f"depths_m[{i}]", d, 0.0, 10.0, low_inclusive=False)
              for i, d in enumerate(depths_m)]
    if not depths:
        raise ValueError("depths_m is empty: give at least one depth")
    if len(set(depths)) != len(depths):
        raise ValueError(f"depths_m={depths} has duplicate values")
    irregularity = canonical_irregularity(irregularity)
    if irregularity == "none":
        seed = None
    elif seed is not None:
        seed = check_int_range("seed", seed, 0)
    params = params if params is not None else ModelParams()
    tasks = [SurfaceTask(v, s, tuple(depths), irregularity, seed, params, mode)
             for v in speeds for s in waves]
    cache = ResultCache(cache_dir, CACHE_NAMESPACE, enabled=use_cache)
    cells, n_hit, kind = run_cells(
        surface_cell, tasks, cache=cache, executor=executor, workers=workers,
        dask_address=dask_address, progress=progress, desc="surface cells", params=params,
        mode=mode, to_dict=SurfaceCell.to_dict, from_dict=SurfaceCell.from_dict)
    shape = (len(speeds), len(waves), len(depths))
    idx = {k: np.full(shape, np.nan) for k in SURFACE_INDICES}
    lost = np.zeros(shape, bool)
    div = np.zeros(shape, bool)
    for n, c in enumerate(cells):
        i, j = divmod(n, len(waves))
        for k in SURFACE_INDICES:
            idx[k][i, j, :] = c.indices[k]
        lost[i, j, :] = c.contact_lost
        div[i, j, :] = c.diverged
    meta = {"n_cached_cells": n_hit, "n_cells": len(cells), "executor": kind,
            "wall_time_s": time.perf_counter() - t0,
            "params_key": ResultCache(cache_dir, CACHE_NAMESPACE).key_for(
                {"params": params_to_dict(params)})}
    return ResponseSurface(np.array(speeds), np.array(waves), np.array(depths), idx, lost, div,
                           irregularity, seed, mode, meta)
