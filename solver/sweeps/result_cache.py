"""On-disk cache of sweep results: content hash keys, atomic JSON / npz writes, safe loads.

A result is stored under ``<cache dir>/<namespace>/<key>.<json|npz>`` where ``key`` is the
sha256 of a canonical JSON rendering of *every* input that affects it (the caller builds that
payload: full parameter dict, grids, limits, tolerances, irregularity, seeds, mode ...) plus a
fingerprint of the solver's source files (:func:`solver_fingerprint`), so editing the solver
invalidates every stored result. A changed input gives a different key: a stale result is never
returned.

Files are written atomically (a temporary file in the same directory, flushed and fsynced, then
``os.replace``): a reader sees either the old file, the complete new one, or none; a failed
write leaves no temporary file behind. A file that cannot be read back (truncated, corrupt,
wrong key) counts as a miss.

Cache directory: ``$TUNNELGYM_CACHE_DIR`` if set, else ``~/.cache/tunnelgym``.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import io
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic_io import atomic_write_bytes, atomic_write_text  # noqa: F401 (re-exported)

__all__ = [
    "CACHE_ENV", "default_cache_dir", "canonical_json", "hash_payload", "tagged_inputs", "solver_fingerprint",
    "atomic_write_bytes", "atomic_write_text", "atomic_write_json", "atomic_write_npz",
    "load_json", "load_npz", "ResultCache",
]

CACHE_ENV = "TUNNELGYM_CACHE_DIR"

#: files of the solver package that make up its fingerprint
_FINGERPRINT_SUFFIXES = (".py", ".yaml", ".yml", ".csv")


def default_cache_dir() -> Path:
    """``$TUNNELGYM_CACHE_DIR`` or ``~/.cache/tunnelgym``."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    return Path.home() / ".cache" / "tunnelgym"


# ----------------------------------------------------------------------------- hashing
def _plain(obj: Any) -> Any:
    """JSON-ready form of ``obj`` (dataclasses, numpy scalars/arrays, tuples, paths)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        if hasattr(obj, "to_dict"):
            return _plain(obj.to_dict())
        return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [_plain(v) for v in obj.tolist()]
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        if math.isnan(v):
            return "NaN"
        if math.isinf(v):
            return "Infinity" if v > 0 else "-Infinity"
        return v
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if obj is None or isinstance(obj, str):
        return obj
    raise TypeError(f"cannot hash a value of type {type(obj).__name__}: {obj!r}")


def tagged_inputs(obj: Any) -> Any:
    """JSON-ready form of an input object for a cache payload: like the canonical form, but every
    dataclass (settlement profile, irregularity profile, target, ...) becomes a dict of its fields
    under ``"__type__"``: its class's qualified name, so two classes with the same fields (or with
    none) never hash alike. Arrays become lists of their exact values."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out = {"__type__": type(obj).__qualname__}
        out.update({f.name: tagged_inputs(getattr(obj, f.name)) for f in dataclasses.fields(obj)})
        return out
    if isinstance(obj, dict):
        return {str(k): tagged_inputs(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [tagged_inputs(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [tagged_inputs(v) for v in obj.tolist()]
    return _plain(obj)


def canonical_json(payload: Any) -> str:
    """Deterministic JSON text of ``payload`` (sorted keys, no spaces, exact float repr)."""
    return json.dumps(_plain(payload), sort_keys=True, separators=(",", ":"), allow_nan=False)


def hash_payload(payload: Any) -> str:
    """sha256 hex digest of :func:`canonical_json` of ``payload``."""
    return hashlib.sha256(canonical_json(payload).encode("utf-8")).hexdigest()


def _package_dir() -> Path:
    """The ``solver`` package (this module's package's parent): its whole tree is
    fingerprinted, not only :mod:`solver.sweeps`."""
    return Path(__file__).resolve().parents[1]


def _fingerprint_files(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*")
                  if p.is_file() and p.suffix in _FINGERPRINT_SUFFIXES
                  and "__pycache__" not in p.parts)


@functools.lru_cache(maxsize=8)
def _fingerprint_cached(root: str, stamp: tuple) -> str:
    h = hashlib.sha256()
    base = Path(root)
    for p in _fingerprint_files(base):
        h.update(p.relative_to(base).as_posix().encode())
        h.update(b"\0")
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def solver_fingerprint(root: str | os.PathLike | None = None) -> str:
    """sha256 over the names and contents of the solver package's source and data files.

    Recomputed whenever a file's size or modification time changes (cheap ``stat`` check), so a
    long-lived process notices edits.
    """
    base = Path(root).resolve() if root is not None else _package_dir()
    stamp = tuple((p.relative_to(base).as_posix(), st.st_size, st.st_mtime_ns)
                  for p in _fingerprint_files(base) for st in (p.stat(),))
    return _fingerprint_cached(str(base), stamp)


# ----------------------------------------------------------------------------- atomic writes
def atomic_write_json(path: str | os.PathLike, obj: Any, indent: int | None = None) -> Path:
    """Serialise first (so a bad object never touches the disk), then write atomically."""
    text = json.dumps(_plain(obj), indent=indent, allow_nan=False, sort_keys=False)
    return atomic_write_text(path, text + "\n")


def atomic_write_npz(path: str | os.PathLike, arrays: dict[str, Any],
                     compressed: bool = True) -> Path:
    """``numpy.savez(_compressed)`` of ``arrays`` into ``path`` (no ``.npz`` appended)."""
    buf = io.BytesIO()
    clean = {k: np.asarray(v) for k, v in arrays.items()}
    (np.savez_compressed if compressed else np.savez)(buf, **clean)
    return atomic_write_bytes(path, buf.getvalue())


def load_json(path: str | os.PathLike) -> Any:
    with open(path, "r", encoding="utf-8") as fh:
        return json.load(fh)


def load_npz(path: str | os.PathLike, allow_pickle: bool = False) -> dict[str, np.ndarray]:
    """All arrays of an npz file, loaded eagerly (the file is closed on return)."""
    with np.load(path, allow_pickle=allow_pickle) as data:
        return {k: data[k] for k in data.files}


# ----------------------------------------------------------------------------- the cache
class ResultCache:
    """Key-value store of JSON documents and npz array sets under one namespace.

    ``key_for(payload)`` adds the solver fingerprint to ``payload`` and hashes it; ``get_*``
    return None on a miss (absent, unreadable, or a stored key that does not match).
    """

    def __init__(self, directory: str | os.PathLike | None = None, namespace: str = "results",
                 enabled: bool = True):
        self.directory = Path(directory) if directory is not None else default_cache_dir()
        self.namespace = namespace
        self.enabled = enabled

    @property
    def root(self) -> Path:
        return self.directory / self.namespace

    def key_for(self, payload: dict[str, Any]) -> str:
        full = dict(payload)
        full.setdefault("solver_fingerprint", solver_fingerprint())
        full.setdefault("namespace", self.namespace)
        return hash_payload(full)

    def path(self, key: str, suffix: str) -> Path:
        return self.root / f"{key}{suffix}"

    # JSON documents -------------------------------------------------------------------------
    def get_json(self, key: str) -> Any | None:
        if not self.enabled:
            return None
        p = self.path(key, ".json")
        try:
            doc = load_json(p)
        except (OSError, ValueError):
            return None
        if not isinstance(doc, dict) or doc.get("key") != key:
            return None
        return doc.get("value")

    def put_json(self, key: str, value: Any, inputs: Any = None) -> Path | None:
        if not self.enabled:
            return None
        doc = {"key": key, "inputs": inputs, "value": value}
        return atomic_write_json(self.path(key, ".json"), doc)

    # npz array sets ---------------------------------------------------------------------------
    def get_npz(self, key: str) -> dict[str, np.ndarray] | None:
        if not self.enabled:
            return None
        p = self.path(key, ".npz")
        try:
            arrays = load_npz(p)
        except (OSError, ValueError, KeyError, EOFError):
            return None
        stored = arrays.pop("__key__", None)
        if stored is None or str(stored) != key:
            return None
        return arrays

    def put_npz(self, key: str, arrays: dict[str, Any]) -> Path | None:
        if not self.enabled:
            return None
        data = dict(arrays)
        data["__key__"] = np.asarray(key)
        return atomic_write_npz(self.path(key, ".npz"), data)
