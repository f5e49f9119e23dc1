"""Policies named on the command line: a heuristic, a tuned heuristic, a saved learnt policy.

``--policy NAME_OR_PATH`` resolves, in this order, to

* a heuristic name of :data:`agents.heuristics.HEURISTICS` (``practice-rules``, ...), optionally
  with parameters after a colon, ``NAME:key=value:key=value`` (``speed-restriction:fraction=0.95``;
  each parameter checked against the heuristic's ranges);
* a shipped policy name of :func:`shipped_policies` (files in ``agents/policies/``);
* a JSON file: an optimised heuristic (:class:`agents.tuned_heuristic.OptimisationResult`, format
  ``tunnelgym-optimised-heuristic/1``) or a saved learnt policy (:mod:`agents.policy_io`, format
  ``tunnelgym-policy``), told apart by its ``format`` field.

A :class:`PolicySpec` is plain data, so it pickles to a worker process (a local pool, a Dask
cluster) where :meth:`PolicySpec.build` makes the policy for that worker's env.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from .heuristics import HEURISTICS, heuristic_data, make_heuristic
from .policy_io import FORMAT as LEARNT_FORMAT
from .policy_io import load_policy
from .tuned_heuristic import FORMAT as OPTIMISED_FORMAT
from .tuned_heuristic import OptimisationResult

KINDS = ("heuristic", "learnt")


@dataclass(frozen=True)
class PolicySpec:
    """``kind`` "heuristic" (``heuristic`` with ``params``) or "learnt" (``path`` of a policy JSON);
    ``name`` is what tables and reports show."""

    kind: str
    name: str
    params: dict[str, float] = field(default_factory=dict)
    path: str | None = None
    heuristic: str | None = None

    def build(self, env: Any) -> Any:
        """The policy for ``env``'s spaces (a learnt policy is checked against them)."""
        if self.kind == "heuristic":
            policy = make_heuristic(self.heuristic or self.name, env, **self.params)
            policy.name = self.name
            return policy
        policy = load_policy(self.path, env=env)
        policy.meta.setdefault("name", self.name)
        return policy


def shipped_policies() -> dict[str, Path]:
    """Name -> JSON path of the learnt policies shipped in ``agents/policies/``."""
    root = resources.files("agents").joinpath("policies")
    out: dict[str, Path] = {}
    if not root.is_dir():
        return out
    for entry in sorted(root.iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".json"):
            out[entry.name[:-5]] = Path(str(entry))
    return out


def policy_spec(name_or_path: str | os.PathLike) -> PolicySpec:
    """Resolve ``--policy NAME_OR_PATH`` (see the module docstring)."""
    text = str(name_or_path)
    if text in HEURISTICS:
        return PolicySpec("heuristic", text)
    head, sep, rest = text.partition(":")
    if sep and head in HEURISTICS:
        return PolicySpec("heuristic", text, _heuristic_params(head, rest), heuristic=head)
    shipped = shipped_policies()
    if text in shipped:
        return _from_file(shipped[text], text)
    p = Path(text)
    if p.suffix == "" and p.with_suffix(".json").is_file():
        p = p.with_suffix(".json")
    if not p.is_file():
        raise ValueError(f"policy={text!r} is neither a heuristic ({sorted(HEURISTICS)}), a shipped policy "
                         f"({sorted(shipped)}) nor an existing policy file")
    return _from_file(p, None)


def _heuristic_params(name: str, text: str) -> dict[str, float]:
    """``key=value:key=value`` -> parameters of heuristic ``name``, checked by the heuristic."""
    params: dict[str, float] = {}
    for item in text.split(":"):
        key, eq, value = item.partition("=")
        key = key.strip()
        try:
            params[key] = float(value)
        except ValueError:
            eq = ""
        if not eq or not key:
            raise ValueError(f"policy={name + ':' + text!r} is invalid: parameters must read key=value "
                             f"(numbers), separated by ':', e.g. {name}:"
                             f"{next(iter(HEURISTICS[name].param_specs()))}=1.0; got {item!r}")
    HEURISTICS[name]._validate(params)        # names the bad parameter and its range
    return params


def _from_file(p: Path, shipped_name: str | None) -> PolicySpec:
    """A tuned heuristic or a saved learnt policy, told apart by the file's ``format``."""
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"policy file {str(p)!r} is not valid JSON: {exc}") from None
    fmt = data.get("format") if isinstance(data, dict) else None
    if fmt == OPTIMISED_FORMAT:
        res = OptimisationResult.from_json(p)
        name = shipped_name or f"{res.heuristic} (tuned: {p.name})"
        return PolicySpec("heuristic", name, dict(res.best_params), str(p), heuristic=res.heuristic)
    if fmt == LEARNT_FORMAT:
        name = shipped_name or (p.stem if p.stem not in ("policy", "best") else f"{p.parent.name}/{p.stem}")
        return PolicySpec("learnt", name, path=str(p))
    raise ValueError(f"policy file {str(p)!r} has format {fmt!r}: must be {OPTIMISED_FORMAT!r} or {LEARNT_FORMAT!r}")


def teacher_spec(name_or_spec: Any) -> dict[str, Any]:
    """``{"heuristic": name, "params": {...}}`` of a residual policy's teacher
    (:mod:`agents.residual_policy`, which takes it in this form) given by name (a heuristic, a tuned
    heuristic shipped or in a file: the ``--policy`` forms) or already as such a dict."""
    if isinstance(name_or_spec, dict):
        return heuristic_data(name_or_spec)
    ps = policy_spec(name_or_spec)
    if ps.kind != "heuristic":
        raise ValueError(f"teacher={name_or_spec!r} is a learnt policy: a residual policy's teacher must be "
                         f"a heuristic or a tuned heuristic ({sorted(HEURISTICS)}, or their tuned files)")
    return heuristic_data({"heuristic": ps.heuristic or ps.name, "params": {k: float(v) for k, v in ps.params.items()}})


__all__ = ["PolicySpec", "policy_spec", "shipped_policies", "teacher_spec", "KINDS"]
