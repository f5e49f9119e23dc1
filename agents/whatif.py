"""What-if plans: run a maintenance environment month by month along a written plan.

::

    plan = load_plan("tunnelgym/plans/example.yaml")        # validated against the env
    result = run_whatif(plan, seed=0, out_dir="outputs/whatif")
    result.rows[0]["cost_total"], result.summary["overridden"]

A plan (YAML file or mapping) has these keys (all optional except ``actions`` entries' own keys):

``env``
    registered environment id (default ``tunnelgym/TunnelMaintenanceSmall-v1``).
``n_sections``, ``horizon_months``
    override the id's number of sections and episode length (months).
``scenario``
    preset name, scenario YAML path (a relative path is read from the plan file's folder) or an
    inline mapping of scenario fields (over the ``default`` preset, as
    :func:`tunnelgym.scenario.load_scenario` reads it); ``run_whatif(..., scenario=...)`` and
    ``tunnelgym whatif --scenario`` replace it.
``rest``
    who decides where the plan is silent: a heuristic of :data:`agents.heuristics.HEURISTICS`
    (``do-nothing``, ``practice-rules``, ...) or the path of a saved policy
    (:func:`agents.policy_io.load_policy`; relative to the plan file's folder). Without ``rest``:
    no works and line speed, except what the plan sets.
``description``
    free text, copied to the summary.
``actions``
    a list of entries ``{month: M, section: I or [I, ...], works: none|shim|grout,
    speed_kmh: V}`` (``works`` and/or ``speed_kmh``).

Conventions:

* **months count from 1**: month ``M`` is the ``M``-th step of the episode, the one whose
  ``info["month"]`` is ``M``; allowed ``1 .. horizon_months``;
* **sections count from 0** like the env's arrays: allowed ``0 .. n_sections - 1``;
* ``speed_kmh`` is a speed in km/h that must be one of the scenario's ``speeds.levels_kmh``
  (``[80, 60, 45, 25]`` by default; the first is the line speed), or ``rest``: hand the
  section's speed back to the rest policy (line speed without one);
* **speed limits persist**: a planned speed holds from its month until the plan sets another
  one for that section; the rest policy does not change it meanwhile;
* **works are one-off**: they are ordered in the month named only. ``works: none`` forbids the
  rest policy's works in that section and month;
* planned works take precedence over the rest policy's: when both together exceed the monthly
  capacity (``works.capacity_per_month``), the rest policy's works are dropped first (lowest
  measured chord offset first) and reported with reason ``"displaced by the plan"``.

Every check (keys, types, sections, months, works names, speeds, the rest policy, the output
folder) runs before the environment is reset: a bad plan raises :class:`PlanError` (a
``ValueError``) naming the entry, the key, its value and what is allowed. The env may still
override planned works when they are masked (shim reserve exhausted, grouting too soon after
the last campaign) or exceed the capacity, and planned speeds above an emergency restriction
(after an incident, the lowest speed until works are done in the section); every override is
kept in
``result.summary["overridden"]`` and announced by a :class:`WhatIfWarning`, never dropped.

Outputs (``out_dir``, each file written to a temporary file and renamed into place):
``months.csv`` (one row per month, per-section columns ``s<i>_...``), ``sections.csv`` (one row
per month and section), ``summary.json``, and the figures ``settlement.png`` (largest
settlement per section and the speed limits, month by month, works marked), ``indices.png``
(car-body acceleration, wheel unloading and Q/P per section against the scenario's limits) and
``cost.png`` (cumulative cost by part). Costs are in the scenario's reward unit
(``costs.reward_unit_cny``, 1 M CNY by default) and positive; lengths in m, accelerations in
m/s^2, speeds in km/h. The only random draws are the env's, from ``env.reset(seed=seed)``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tunnelgym.env import REWARD_PARTS, WORKS_NAMES, WORKS_NONE
from tunnelgym.json_output import json_safe as _json_safe

from .whatif_plots import plot_whatif

DEFAULT_ENV = "tunnelgym/TunnelMaintenanceSmall-v1"
WORKS_CHOICES = WORKS_NAMES          # ("none", "shim", "grout"): works codes 0, 1, 2
REST_SPEED = "rest"
PARTS = REWARD_PARTS                 # the cost parts: the reward's, negated
PLAN_KEYS = ("env", "n_sections", "horizon_months", "scenario", "rest", "description", "actions")
ACTION_KEYS = ("month", "section", "works", "speed_kmh")
FIGURES = ("settlement.png", "indices.png", "cost.png")
DISPLACED = "displaced by the plan"
MAPPING = "plan mapping"


class PlanError(ValueError):
    """A what-if plan that cannot run (the message names the entry, key, value and allowed values)."""


class WhatIfWarning(UserWarning):
    """Planned works the env overrode, or plan entries never reached (the episode ended early)."""


@dataclass(frozen=True)
class PlanAction:
    """One plan entry: in ``month`` (1-based), for each of ``sections`` (0-based), set the works
    (``none|shim|grout``) and/or the speed limit (km/h, one of the scenario's levels, or ``rest``)."""

    month: Any
    sections: Any
    works: Any = None
    speed_kmh: Any = None


@dataclass(frozen=True)
class WhatIfPlan:
    """A what-if plan (see the module docstring); build it with :func:`load_plan` or directly."""

    actions: tuple = ()
    env: str = DEFAULT_ENV
    n_sections: Any = None
    horizon_months: Any = None
    scenario: Any = None
    rest: Any = None
    description: str = ""
    source: str = MAPPING   # or the plan file's path


@dataclass(frozen=True)
class Schedule:
    """A plan resolved against an env: ``speed[m - 1, i]`` the planned speed level in month m
    (-1: not planned, the rest policy's / line speed), ``works[m - 1, i]`` the planned works code
    (-1: not planned); ``rest_kind`` is ``None``, ``"heuristic"`` or ``"saved"``."""

    speed: np.ndarray
    works: np.ndarray
    rest: str | None
    rest_kind: str | None


@dataclass
class WhatIfResult:
    """The run: ``rows`` (one dict per month, the columns of ``months.csv``), ``section_rows``
    (one dict per month and section, ``sections.csv``), ``overridden`` (planned or rest-policy
    works the env or the plan's precedence replaced, each with ``month``, ``section``,
    ``requested``, ``applied``, ``reason``, ``origin``), ``summary`` (``summary.json``) and
    ``files`` (name -> path; empty without ``out_dir``)."""

    plan: WhatIfPlan
    seed: int
    rows: list[dict[str, Any]]
    section_rows: list[dict[str, Any]]
    overridden: list[dict[str, Any]]
    summary: dict[str, Any]
    files: dict[str, Path] = field(default_factory=dict)


# ----------------------------------------------------------------------------- loading
def load_plan(source: str | os.PathLike | dict | WhatIfPlan, scenario: Any = None) -> WhatIfPlan:
    """A :class:`WhatIfPlan` from a YAML path or a mapping, checked against its env.

    ``scenario`` (a preset name, path or mapping) replaces the plan's. Raises :class:`PlanError`
    for any problem (see the module docstring); nothing is stepped.
    """
    plan = source if isinstance(source, WhatIfPlan) else _parse(source)
    env, plan = _make_env(plan, scenario)
    try:
        check_plan(plan, env)
    finally:
        env.close()
    return plan


def _parse(source: Any) -> WhatIfPlan:
    import yaml

    base_dir = None
    if isinstance(source, dict):
        data, where = source, MAPPING
    elif isinstance(source, (str, os.PathLike)):
        path = Path(source)
        if not path.is_file():
            raise PlanError(f"plan={str(source)!r} is invalid: no such file")
        where, base_dir = str(path), str(path.parent)
        pre = _where(where)
        try:
            data = yaml.safe_load(path.read_text())
        except yaml.YAMLError as exc:
            raise PlanError(f"{pre} is not valid YAML: {exc}") from None
        data = {} if data is None else data
        if not isinstance(data, dict):
            raise PlanError(f"{pre}: top level must be a mapping of {list(PLAN_KEYS)}, "
                            f"got {type(data).__name__}")
    else:
        raise PlanError(f"plan={source!r} is invalid: must be a YAML file path, a mapping or a WhatIfPlan")
    pre = _where(where)
    unknown = sorted(set(map(str, data)) - set(PLAN_KEYS))
    if unknown:
        raise PlanError(f"{pre}: unknown key(s) {unknown}: allowed are {list(PLAN_KEYS)}")
    actions = data.get("actions") or []
    if not isinstance(actions, list):
        raise PlanError(f"{pre}: actions={actions!r} is invalid: must be a list of entries "
                        f"{{month, section, works and/or speed_kmh}}")
    parsed = []
    for k, a in enumerate(actions):
        if not isinstance(a, dict):
            raise PlanError(f"{pre}: actions[{k}]={a!r} is invalid: must be a mapping with "
                            f"keys {list(ACTION_KEYS)}")
        bad = sorted(set(map(str, a)) - set(ACTION_KEYS))
        if bad:
            raise PlanError(f"{pre}: actions[{k}]: unknown key(s) {bad}: allowed are "
                            f"{list(ACTION_KEYS)}")
        for key in ("month", "section"):
            if key not in a:
                raise PlanError(f"{pre}: actions[{k}] has no {key!r}: every entry needs "
                                f"month (1-based) and section (0-based)")
        parsed.append(PlanAction(month=a["month"], sections=a["section"], works=a.get("works"),
                                 speed_kmh=a.get("speed_kmh")))
    desc = data.get("description") or ""
    if not isinstance(desc, str):
        raise PlanError(f"{pre}: description={desc!r} is invalid: must be text")
    scenario, rest = data.get("scenario"), data.get("rest")
    if base_dir is not None:
        from tunnelgym.scenario import PRESETS

        from .heuristics import HEURISTICS

        scenario = _from_folder(scenario, base_dir, PRESETS)
        rest = _from_folder(rest, base_dir, HEURISTICS)
    return WhatIfPlan(actions=tuple(parsed), env=data.get("env", DEFAULT_ENV),
                      n_sections=data.get("n_sections"), horizon_months=data.get("horizon_months"),
                      scenario=scenario, rest=rest, description=desc, source=where)


def _where(source: str) -> str:
    """How errors name the plan: ``plan 'file.yaml'``, or ``plan`` for a mapping."""
    return "plan" if source == MAPPING else f"plan {source!r}"


def _from_folder(value: Any, folder: str, names: Any) -> Any:
    """A relative path in a plan file, read from the plan file's folder (names are kept)."""
    if not isinstance(value, str) or value in names or os.path.isabs(value):
        return value
    return str(Path(folder) / value)


def _make_env(plan: WhatIfPlan, scenario: Any = None):
    """The plan's env (it ends at its horizon) and the plan with ``scenario`` (if given) in
    place of its own."""
    import dataclasses

    import gymnasium as gym

    import tunnelgym  # noqa: F401  (registers the ids)
    from tunnelgym.env import TunnelMaintenanceEnv

    where = _where(plan.source)
    if not isinstance(plan.env, str) or plan.env not in gym.registry:
        ids = sorted(i for i in gym.registry if i.startswith("tunnelgym/"))
        raise PlanError(f"{where}: env={plan.env!r} is not a registered id: must be one of {ids}")
    if scenario is not None:
        plan = dataclasses.replace(plan, scenario=scenario)
    kw: dict[str, Any] = {}
    for key in ("n_sections", "horizon_months"):
        value = getattr(plan, key)
        if value is not None:
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise PlanError(f"{where}: {key}={value!r} is invalid: must be an integer")
            kw[key] = int(value)
    if plan.scenario is not None:
        kw["scenario"] = plan.scenario
    try:
        env = gym.make(plan.env, **kw)
    except ValueError as exc:
        raise PlanError(f"{where}: {exc}") from None
    if not isinstance(env.unwrapped, TunnelMaintenanceEnv):
        env.close()
        raise PlanError(f"{where}: env={plan.env!r} is not a tunnelgym maintenance environment")
    return env, plan


# ----------------------------------------------------------------------------- checks
def _int_in(where: str, value: Any, low: int, high: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise PlanError(f"{where}={value!r} is invalid: must be an integer >= {low} and <= {high} ({what})")
    if not low <= int(value) <= high:
        raise PlanError(f"{where}={value!r} is out of range: must be >= {low} and <= {high} ({what})")
    return int(value)


def _speed_level(where: str, value: Any, levels: np.ndarray) -> int:
    """Level index of a planned speed (km/h), -1 for ``rest``."""
    allowed = [float(v) for v in levels]
    text = (f"must be one of the scenario's speed levels ({', '.join(f'{v:g}' for v in allowed)} km/h) "
            f"or 'rest'")
    if isinstance(value, str) and value == REST_SPEED:
        return -1
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not math.isfinite(float(value)):
        raise PlanError(f"{where}={value!r} is invalid: {text}")
    hit = [k for k, v in enumerate(allowed) if abs(float(value) - v) <= 1e-9 * max(1.0, v)]
    if not hit:
        raise PlanError(f"{where}={value!r} is invalid: {text}")
    return hit[0]


def check_plan(plan: WhatIfPlan, env: Any) -> Schedule:
    """Check ``plan`` against ``env`` (a tunnelgym env, wrapped or not) and resolve it month by month.

    Raises :class:`PlanError` naming the entry (``actions[k]``), the key and value and the
    allowed values; touches neither the env's state nor its random generator.
    """
    base = env.unwrapped
    n, horizon = base.n_sections, base.horizon_months
    where0 = _where(plan.source)
    speed_set = np.full((horizon, n), -2, np.int64)      # -2: no entry this month
    works = np.full((horizon, n), -1, np.int64)
    first: dict[tuple[str, int, int], int] = {}
    if not isinstance(plan.actions, (list, tuple)):
        raise PlanError(f"{where0}: actions={plan.actions!r} is invalid: must be a list of entries")
    for k, a in enumerate(plan.actions):
        where = f"{where0}: actions[{k}]"
        if not isinstance(a, PlanAction):
            raise PlanError(f"{where}={a!r} is invalid: must be a PlanAction")
        m = _int_in(f"{where}.month", a.month, 1, horizon,
                    f"months count from 1, the first month of the episode, to horizon_months={horizon}")
        secs = a.sections if isinstance(a.sections, (list, tuple)) else [a.sections]
        if not secs:
            raise PlanError(f"{where}.section=[] is invalid: name at least one section")
        secs = [_int_in(f"{where}.section", s, 0, n - 1,
                        f"sections count from 0; the env has n_sections={n}") for s in secs]
        if a.works is None and a.speed_kmh is None:
            raise PlanError(f"{where} sets nothing: give works ({'|'.join(WORKS_CHOICES)}) and/or speed_kmh")
        w = None
        if a.works is not None:
            if not isinstance(a.works, str) or a.works not in WORKS_CHOICES:
                raise PlanError(f"{where}.works={a.works!r} is invalid: must be one of {list(WORKS_CHOICES)}")
            w = WORKS_CHOICES.index(a.works)
        lvl = None if a.speed_kmh is None else _speed_level(f"{where}.speed_kmh", a.speed_kmh, base.levels_kmh)
        for s in secs:
            for key, val, table in (("works", w, works), ("speed_kmh", lvl, speed_set)):
                if val is None:
                    continue
                prev = first.setdefault((key, m, s), k)
                if prev != k:
                    raise PlanError(f"{where0}: actions[{prev}] and actions[{k}] both set {key} of "
                                    f"section {s} in month {m}: keep one")
                table[m - 1, s] = val
    speed = np.full((horizon, n), -1, np.int64)
    current = np.full(n, -1, np.int64)
    for m in range(horizon):                              # planned speeds persist
        hit = speed_set[m] != -2
        current[hit] = speed_set[m, hit]
        speed[m] = current
    rest, kind = _check_rest(plan)
    return Schedule(speed=speed, works=works, rest=rest, rest_kind=kind)


def _check_rest(plan: WhatIfPlan) -> tuple[str | None, str | None]:
    from .heuristics import HEURISTICS

    rest = plan.rest
    if rest is None:
        return None, None
    where = f"{_where(plan.source)}: rest={rest!r}"
    if not isinstance(rest, (str, os.PathLike)):
        raise PlanError(f"{where} is invalid: must be a heuristic {sorted(HEURISTICS)} or the path "
                        f"of a saved policy")
    if isinstance(rest, str) and rest in HEURISTICS:
        return rest, "heuristic"
    path = os.fspath(rest)
    if not (Path(path).is_file() or Path(f"{path}.json").is_file()):
        raise PlanError(f"{where} is invalid: not a heuristic {sorted(HEURISTICS)} and no saved "
                        f"policy file {str(path)!r} (or {str(path)!r} + '.json')")
    try:
        from . import policy_io  # noqa: F401
    except ImportError as exc:
        raise PlanError(f"{where}: saved policies need agents.policy_io, which cannot be imported "
                        f"({exc}); use a heuristic {sorted(HEURISTICS)}") from None
    return str(path), "saved"


def _rest_policy(schedule: Schedule, env: Any):
    """The rest policy (``predict`` interface), or None."""
    if schedule.rest_kind is None:
        return None
    if schedule.rest_kind == "heuristic":
        from .heuristics import make_heuristic

        return make_heuristic(schedule.rest, env)
    from .policy_io import load_policy

    try:
        return load_policy(schedule.rest, env=env)
    except ImportError as exc:
        raise PlanError(f"rest={schedule.rest!r}: loading a saved policy needs the rl extra "
                        f"(torch, stable-baselines3): {exc}") from None
    except (OSError, ValueError) as exc:
        raise PlanError(f"rest={schedule.rest!r}: cannot load the saved policy: {exc}") from None


def _check_out_dir(out_dir: Any) -> Path | None:
    if out_dir is None:
        return None
    from tunnelgym.plotting import check_plot_path

    p = Path(out_dir)
    if p.exists() and not p.is_dir():
        raise PlanError(f"out_dir={str(p)!r} is invalid: it is a file, not a folder")
    for name in FIGURES:
        check_plot_path(p / name)
    return p


# ----------------------------------------------------------------------------- running
def run_whatif(plan: str | os.PathLike | dict | WhatIfPlan, seed: int, out_dir: Any = None,
               scenario: Any = None) -> WhatIfResult:
    """Run ``plan`` once with reset seed ``seed``; write the outputs to ``out_dir`` if given.

    ``plan``: a :class:`WhatIfPlan` or what :func:`load_plan` takes; ``scenario`` replaces the
    plan's. Every check runs before the env is reset. Returns a :class:`WhatIfResult`.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise PlanError(f"seed={seed!r} is invalid: must be an integer >= 0")
    plan = plan if isinstance(plan, WhatIfPlan) else _parse(plan)
    out = _check_out_dir(out_dir)
    env, plan = _make_env(plan, scenario)
    try:
        schedule = check_plan(plan, env)
        policy = _rest_policy(schedule, env)
        rows, srows, overridden, ended = _run(env, schedule, policy, int(seed))
        summary = _summary(plan, env, schedule, int(seed), rows, srows, overridden, ended)
    finally:
        env.close()
    result = WhatIfResult(plan=plan, seed=int(seed), rows=rows, section_rows=srows,
                          overridden=overridden, summary=summary)
    _warn(result)
    if out is not None:
        result.files = write_outputs(result, out)
    return result


def _accepts_masks(policy: Any) -> bool:
    from .evaluation import _accepts_action_masks

    return _accepts_action_masks(policy.predict)


def _make_room(action: np.ndarray, planned: np.ndarray, base: Any, month: int) -> list[dict]:
    """Drop the rest policy's works (lowest measured chord offset first) that would push the
    plan's allowed works beyond the monthly capacity."""
    L, n = base.n_levels, base.n_sections
    mask = base.action_masks().reshape(n, L + 3)[:, L:]
    works = action[1::2]
    ok = [i for i in range(n) if works[i] != WORKS_NONE and mask[i, works[i]]]
    mine = [i for i in ok if planned[i] >= 0]
    theirs = [i for i in ok if planned[i] < 0]
    excess = len(ok) - base.scenario.works.capacity_per_month
    if excess <= 0 or not mine or not theirs:
        return []
    chord = base.measured_chord_m
    drop = sorted(theirs, key=lambda i: (chord[i], -i))[:excess]
    out = []
    for i in sorted(drop):
        out.append({"month": month, "section": i, "requested": WORKS_NAMES[works[i]], "applied": "none",
                    "reason": DISPLACED, "origin": "rest"})
        action[2 * i + 1] = WORKS_NONE
    return out


def _run(env: Any, schedule: Schedule, policy: Any, seed: int):
    """Step the env month by month: the rest policy's action (or line speed, no works) with the
    schedule overlaid. Returns (rows, section rows, overrides, month of termination or None)."""
    base = env.unwrapped
    n, horizon = base.n_sections, base.horizon_months
    use_masks = policy is not None and _accepts_masks(policy)
    obs, _ = env.reset(seed=seed)
    state, start = None, np.ones(1, bool)
    rows, srows, overridden = [], [], []
    cumulative = 0.0
    ended = None
    for month in range(1, horizon + 1):
        if policy is None:
            action = np.zeros(2 * n, np.int64)
        else:
            kw = {"action_masks": base.action_masks()} if use_masks else {}
            action, state = policy.predict(obs, state=state, episode_start=start, deterministic=True, **kw)
            start = np.zeros(1, bool)
            action = np.asarray(action, np.int64).reshape(-1)[:2 * n].copy()
        sp, wk = schedule.speed[month - 1], schedule.works[month - 1]
        action[0::2] = np.where(sp >= 0, sp, action[0::2])
        action[1::2] = np.where(wk >= 0, wk, action[1::2])
        moved = _make_room(action, wk, base, month)
        obs, reward, terminated, truncated, info = env.step(action)
        over = moved + [{**o, "month": month, "origin": "plan" if wk[o["section"]] >= 0 else "rest"}
                        for o in info["overridden"]]
        over += [{"section": o["section"], "requested": f"{o['requested_kmh']:g} km/h",
                  "applied": f"{o['applied_kmh']:g} km/h", "reason": o["reason"], "month": month,
                  "origin": "plan" if sp[o["section"]] >= 0 else "rest"} for o in info["speed_overridden"]]
        overridden.extend(over)
        costs = {p: 0.0 - float(info["reward_parts"][p]) for p in PARTS}
        total = 0.0 - float(reward)
        cumulative += total
        idx = info["indices"]
        incidents = sorted(int(i) for i in info["incidents"])
        applied = np.asarray(info["works"])
        row: dict[str, Any] = {"month": int(info["month"]), **{f"cost_{p}": costs[p] for p in PARTS},
                               "cost_total": total, "cost_cumulative": cumulative,
                               "incidents": len(incidents),
                               "incident_sections": ";".join(map(str, incidents)),
                               "works_done": int(np.count_nonzero(applied)),
                               "overridden": len(over),
                               "delay_s_per_train": float(info["delay_s_per_train"])}
        settle = np.asarray(info["settlement"]).max(axis=1)
        for i in range(n):
            s = {"speed_kmh": float(info["speed_kmh"][i]),
                 "planned_speed_kmh": float(base.levels_kmh[sp[i]]) if sp[i] >= 0 else None,
                 "works": WORKS_NAMES[int(applied[i])],
                 "planned_works": WORKS_NAMES[int(wk[i])] if wk[i] >= 0 else None,
                 "car_body_acc_m_s2": float(idx["car_body_acc"][i]),
                 "wheel_unloading": float(idx["wheel_unloading"][i]),
                 "derailment_coefficient": float(idx["derailment_coefficient"][i]),
                 "contact_loss": int(bool(idx["contact_loss"][i])),
                 "settlement_max_m": float(settle[i]),
                 "shim_reserve_m": float(info["shim_reserve_m"][i]),
                 "incident": int(i in incidents)}
            srows.append({"month": row["month"], "section": i, **s})
            row.update({f"s{i}_{k}": v for k, v in s.items()})
        rows.append(row)
        if terminated or truncated:
            if terminated and month < horizon:      # ended early: an incident that closes the line
                ended = month
            break
    return rows, srows, overridden, ended


# ----------------------------------------------------------------------------- summary
def _summary(plan: WhatIfPlan, env: Any, schedule: Schedule, seed: int, rows: list, srows: list,
             overridden: list, ended: int | None) -> dict[str, Any]:
    base = env.unwrapped
    sc = base.scenario
    unit = sc.costs.reward_unit_cny
    line = float(base.levels_kmh[0])
    works = {"plan": {"shim": 0, "grout": 0}, "rest": {"shim": 0, "grout": 0}}
    for r in srows:
        if r["works"] != "none":
            works["plan" if r["planned_works"] is not None else "rest"][r["works"]] += 1
    cost = {p: float(sum(r[f"cost_{p}"] for r in rows)) for p in PARTS}
    cost["total"] = float(sum(r["cost_total"] for r in rows))
    months_run = len(rows)
    not_applied = [{"entry": k, "month": int(a.month)} for k, a in enumerate(plan.actions)
                   if int(a.month) > months_run]
    return {
        "plan": plan.source, "description": plan.description, "env": plan.env,
        "n_sections": int(base.n_sections), "horizon_months": int(base.horizon_months),
        "scenario": sc.name, "seed": seed, "rest": schedule.rest, "rest_kind": schedule.rest_kind,
        "levels_kmh": [float(v) for v in base.levels_kmh],
        "limits": {"car_body_acc_m_s2": float(sc.safety.car_body_acc_limit_m_s2),
                   "wheel_unloading": float(sc.safety.wheel_unloading_limit),
                   "derailment_coefficient": float(sc.safety.derailment_coefficient_limit)},
        "months_run": months_run, "terminated_month": ended,
        "cost_unit_cny": float(unit), "cost": cost,
        "cost_cny": {k: v * unit for k, v in cost.items()},
        "incidents": [{"month": r["month"], "section": r["section"]} for r in srows if r["incident"]],
        "comfort_exceedances": sum(r["car_body_acc_m_s2"] > sc.safety.car_body_acc_limit_m_s2 for r in srows),
        "restricted_section_months": sum(r["speed_kmh"] < line for r in srows),
        "works": {k: works["plan"][k] + works["rest"][k] for k in ("shim", "grout")},
        "works_by_origin": works,
        "planned_entries": len(plan.actions),
        "overridden": overridden,
        "overridden_planned": sum(o["origin"] == "plan" for o in overridden),
        "overridden_rest": sum(o["origin"] == "rest" for o in overridden),
        "not_applied": not_applied,
    }


def describe_override(o: dict[str, Any]) -> str:
    """One line for an overridden works order or speed (an emergency restriction holds a section
    at the lowest speed after an incident until works are done there)."""
    who = "planned" if o["origin"] == "plan" else "rest-policy"
    return (f"month {o['month']}, section {o['section']}: {who} {o['requested']} became "
            f"{o['applied']} ({o['reason']})")


def _warn(result: WhatIfResult) -> None:
    s = result.summary
    planned = [o for o in result.overridden if o["origin"] == "plan"]
    if planned:
        warnings.warn(f"{len(planned)} planned entries were overridden by the env: "
                      + "; ".join(describe_override(o) for o in planned), WhatIfWarning, stacklevel=3)
    if s["not_applied"]:
        warnings.warn(f"the episode ended by a safety incident in month {s['terminated_month']}: "
                      f"{len(s['not_applied'])} plan entries later than that were not applied",
                      WhatIfWarning, stacklevel=3)


# ----------------------------------------------------------------------------- outputs
def _csv_text(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    return buf.getvalue()




def write_outputs(result: WhatIfResult, out_dir: str | os.PathLike) -> dict[str, Path]:
    """Write ``months.csv``, ``sections.csv``, ``summary.json`` and the figures to ``out_dir``
    (each atomically); returns name -> path."""
    from solver.atomic_io import atomic_write_text

    out = Path(out_dir)
    files = {name: out / name for name in ("months.csv", "sections.csv", "summary.json", *FIGURES)}
    atomic_write_text(files["months.csv"], _csv_text(result.rows))
    atomic_write_text(files["sections.csv"], _csv_text(result.section_rows))
    result.summary["files"] = {k: str(v) for k, v in files.items()}
    atomic_write_text(files["summary.json"],
                      json.dumps(_json_safe(result.summary), indent=1, allow_nan=False) + "\n")
    plot_whatif(result, out)
    return files


__all__ = ["PlanAction", "WhatIfPlan", "WhatIfResult", "Schedule", "PlanError", "WhatIfWarning",
           "load_plan", "check_plan", "run_whatif", "write_outputs",
           "describe_override", "DEFAULT_ENV"]
