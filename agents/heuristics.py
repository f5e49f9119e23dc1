"""Heuristic maintenance policies for :class:`tunnelgym.env.TunnelMaintenanceEnv`.

Every policy has Stable-Baselines3's interface::

    policy = make_heuristic("practice-rules", env)            # or PracticeRules.for_env(env)
    actions, state = policy.predict(obs, action_masks=env.unwrapped.action_masks())

and sees only what a learnt policy sees: the flat observation (shape ``(9 n + 1,)``, or a batch
``(k, 9 n + 1)``) and, optionally, the flat sb3-contrib action mask (``n (L + 3)`` entries, or a
batch). Features are decoded by name from :data:`tunnelgym.env.FEATURES` and converted to
physical units with :data:`tunnelgym.env.FEATURE_SCALE` (chord offset and depth in mm).

Each policy's parameters are plain floats (``policy.params``; ``type(policy).PARAMS`` gives
their defaults and ranges) so an optimiser can search them. Common to all:

* a masked works choice is never made: a rule that wants grouting but finds it masked falls
  back to shimming if it also wants shimming and shimming is allowed, otherwise "none";
* at most ``capacity`` works (default 2, the default scenario's monthly capacity) are
  requested, ranked by the policy's priority (measured 10 m-chord offset, largest first, then
  lower section index; :class:`PreventiveGrouting` ranks by measured depth, :class:`IndexGuard`
  by the larger of the measured wheel unloading and Q/P ratios). The env still enforces its own
  capacity;
* a masked speed level is replaced by the nearest allowed more restrictive level (else the
  nearest allowed less restrictive one). The env masks every level but the lowest in a section
  under an emergency restriction (after an incident, until works are done there), so there every
  policy asks for the lowest level and the env never overrides its speed.

The six policies here decide in one compiled kernel (:func:`_act_kernel`: ~3 us a ``predict``
for 12 sections, against 30-60 us for the numpy rules); the numpy rules (:meth:`HeuristicPolicy._rule`,
:meth:`HeuristicPolicy._act_one`) remain the reference, the kernel's decisions equal theirs
(tests/test_evaluation_speed.py), and a subclass that overrides a rule, or an observation holding
a NaN, takes the numpy path.

Speed levels are indices (0 = line speed, 1..L-1 the restrictions; 60, 45, 25 km/h in the
default scenario); rules that name a level beyond ``L - 1`` are clipped to ``L - 1``.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces

from solver.config import jit
from tunnelgym.env import FEATURE_SCALE, FEATURES, SINCE_GROUTING_SCALE_MONTHS, WORKS_GROUT, WORKS_NONE, WORKS_SHIM

FEATURE_NAMES: tuple[str, ...] = tuple(f[0] for f in FEATURES)
N_FEATURES = len(FEATURE_NAMES)
N_WORKS = 3
_FEATURE_INDEX = {name: k for k, name in enumerate(FEATURE_NAMES)}

#: parameter name -> (default, low, high, integer-valued)
ParamSpec = dict[str, tuple[float, float, float, bool]]


def _check_reserves(policy: str, p: dict[str, float]) -> None:
    """Grouting is triggered below a reserve that the fastener has: grout_reserve <= shim_reserve."""
    if p["grout_reserve_mm"] > p["shim_reserve_mm"]:
        raise ValueError(f"{policy}: grout_reserve_mm={p['grout_reserve_mm']:g} must be <= "
                         f"shim_reserve_mm={p['shim_reserve_mm']:g}")


def _mm(feature: str, values: np.ndarray) -> np.ndarray:
    """A scaled length feature back in mm."""
    return values * (FEATURE_SCALE[feature] * 1000.0)


class HeuristicPolicy:
    """Base class: parameter validation, observation decoding, masks, ranking, batching.

    Subclasses set :attr:`PARAMS` and implement :meth:`_rule`, which takes the decoded features
    of one observation (``name -> (n,)`` arrays, in the env's scaled units) and the current
    speed levels and returns ``(speed_level, want_shim, want_grout)``.
    """

    name: ClassVar[str] = "heuristic"
    PARAMS: ClassVar[ParamSpec] = {}
    _CAPACITY: ClassVar[ParamSpec] = {"capacity": (2.0, 0.0, 1000.0, True)}

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space, **params: float) -> None:
        if not isinstance(action_space, spaces.MultiDiscrete) or action_space.nvec.ndim != 1 \
                or action_space.nvec.size % 2 or action_space.nvec.size == 0:
            raise ValueError(f"action_space={action_space!r} is invalid: must be MultiDiscrete([L, 3] * n)")
        nvec = np.asarray(action_space.nvec, np.int64)
        n = nvec.size // 2
        levels = nvec[0::2]
        if np.any(levels != levels[0]) or levels[0] < 1 or np.any(nvec[1::2] != N_WORKS):
            raise ValueError(f"action_space={action_space!r} is invalid: must be MultiDiscrete([L, 3] * n)")
        if not isinstance(observation_space, spaces.Box) or observation_space.shape != (N_FEATURES * n + 1,):
            raise ValueError(f"observation_space={observation_space!r} is invalid: must be the flat Box of "
                             f"shape ({N_FEATURES * n + 1},) for {n} sections (make the env with "
                             f"observation='flat')")
        self.observation_space = observation_space
        self.action_space = action_space
        self.n_sections = int(n)
        self.n_levels = int(levels[0])
        self.params = self._validate(params)
        self._fast_kind = self._kernel_kind()

    #: the rule's number in :func:`_act_kernel` (-1: none) and the order of its parameters there
    _KERNEL: ClassVar[tuple[int, tuple[str, ...]]] = (-1, ())

    def _kernel_kind(self) -> int:
        """:attr:`_KERNEL`'s rule number if this class decides as the class that declared it
        (a subclass overriding a rule, the priority, the decoding or the action step gets -1)."""
        kind, _ = type(self)._KERNEL
        if kind < 0:
            return -1
        owner = next(c for c in type(self).__mro__ if "_KERNEL" in c.__dict__)
        for attr in ("_rule", "_priority", "decode", "current_levels", "_act_one"):
            if getattr(type(self), attr) is not getattr(owner, attr):
                return -1
        return kind

    @classmethod
    def for_env(cls, env: Any, **params: float) -> "HeuristicPolicy":
        """Build the policy from an env's (or a wrapped env's) spaces."""
        return cls(env.observation_space, env.action_space, **params)

    @classmethod
    def param_specs(cls) -> ParamSpec:
        return {**cls.PARAMS, **cls._CAPACITY}

    #: parameter -> (low, high) searched by :mod:`agents.optimise` by default: the physically
    #: meaningful part of the valid range (chord offsets and reserves within the fastener's 30 mm
    #: adjustment, depths within the 10-300 mm of docs/environment.md, 'Settlement growth and
    #: monitoring'). Parameters absent here (the full reserve used to decode the observation,
    #: capacity) are not searched unless named.
    SEARCH: ClassVar[dict[str, tuple[float, float]]] = {}

    @classmethod
    def search_space(cls, names: "list[str] | None" = None) -> ParamSpec:
        """``(default, low, high, integer)`` of the searched parameters (``names``, or :attr:`SEARCH`)."""
        specs = cls.param_specs()
        keys = list(cls.SEARCH) if names is None else list(names)
        out: ParamSpec = {}
        for k in keys:
            d, lo, hi, integer = specs[k]
            if k in cls.SEARCH:
                lo, hi = cls.SEARCH[k]
            out[k] = (d, lo, hi, integer)
        return out

    @classmethod
    def _validate(cls, params: dict[str, Any]) -> dict[str, float]:
        specs = cls.param_specs()
        unknown = sorted(set(params) - set(specs))
        if unknown:
            raise ValueError(f"{cls.__name__}: unknown parameter(s) {unknown}: allowed are {sorted(specs)}")
        out: dict[str, float] = {}
        for key, (default, low, high, integer) in specs.items():
            v = params.get(key, default)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise ValueError(f"{cls.__name__}: {key}={v!r} is invalid: must be a number")
            v = float(v)
            if not math.isfinite(v) or not low <= v <= high:
                raise ValueError(f"{cls.__name__}: {key}={v!r} is out of range: must be >= {low} and <= {high}")
            if integer and v != round(v):
                raise ValueError(f"{cls.__name__}: {key}={v!r} is invalid: must be a whole number")
            out[key] = v
        cls._check_params(out)
        return out

    @classmethod
    def _check_params(cls, p: dict[str, float]) -> None:
        """Cross-parameter checks (raise ValueError)."""

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v:g}" for k, v in self.params.items())
        return f"{type(self).__name__}({args})"

    # ------------------------------------------------------------------ SB3 interface
    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True, action_masks: Any = None) -> tuple[np.ndarray, Any]:
        """Actions for one flat observation ``(9 n + 1,)`` or a batch ``(k, 9 n + 1)``.

        ``action_masks``: ``None``, a flat mask ``(n (L + 3),)`` (broadcast over a batch) or a
        batch ``(k, n (L + 3))``. Returns ``(actions, state)`` with actions of shape ``(2 n,)``
        or ``(k, 2 n)`` (int64); the policies are stateless, ``state`` is returned unchanged.
        """
        obs = observation
        if type(obs) is not np.ndarray or obs.dtype not in _KERNEL_DTYPES:
            obs = np.asarray(observation, dtype=float)
        width = N_FEATURES * self.n_sections + 1
        single = obs.ndim == 1
        if obs.ndim not in (1, 2) or obs.shape[-1] != width:
            raise ValueError(f"observation has shape {obs.shape}: must be ({width},) or (k, {width})")
        batch = obs[None, :] if single else obs
        k = batch.shape[0]
        mwidth = self.n_sections * (self.n_levels + N_WORKS)
        if action_masks is None:
            masks = self._all_allowed
        else:
            m = action_masks
            if type(m) is not np.ndarray or m.dtype != np.bool_:
                m = np.asarray(action_masks, dtype=bool)
            if m.shape == (mwidth,):
                masks = m[None, :]                       # one mask for every row
            elif m.shape == (k, mwidth):
                masks = m
            else:
                raise ValueError(f"action_masks has shape {m.shape}: must be ({mwidth},) or ({k}, {mwidth})")
        kind = self.__dict__.get("_fast_kind")
        if kind is None:                  # (an instance made without __init__)
            kind = self._fast_kind = self._kernel_kind()
        if kind >= 0:
            actions = self._act_fast(batch, masks)
            if actions is not None:
                return (actions[0] if single else actions), state
        batch = np.asarray(batch, dtype=float)
        actions = np.stack([self._act_one(batch[i], masks[i if masks.shape[0] > 1 else 0])
                            for i in range(k)])
        return (actions[0] if single else actions), state

    @property
    def _all_allowed(self) -> np.ndarray:
        """The (1, n (L + 3)) mask that allows everything (``action_masks=None``)."""
        m = self.__dict__.get("_ones_mask")
        if m is None:
            m = np.ones((1, self.n_sections * (self.n_levels + N_WORKS)), bool)
            m.setflags(write=False)
            self._ones_mask = m
        return m

    def _act_fast(self, batch: np.ndarray, masks: np.ndarray) -> np.ndarray | None:
        """:meth:`_act_one` of every row in :func:`_act_kernel`; None if a row holds a NaN.
        ``batch`` (k, 9 n + 1) float32 or float64 (float32 is exact as float64 in the kernel),
        ``masks`` (k or 1, n (L + 3)) bool."""
        pvec, capacity = self._kernel_params()
        out = np.empty((batch.shape[0], 2 * self.n_sections), np.int64)
        ok = _act_kernel(self._fast_kind, np.ascontiguousarray(batch), np.ascontiguousarray(masks),
                         self.n_sections, self.n_levels, _FEATURE_COLUMNS, pvec, capacity, out)
        return out if ok else None

    def _kernel_params(self) -> tuple[np.ndarray, int]:
        """(:func:`_act_kernel`'s parameter vector, capacity) of :attr:`params`, kept while the
        parameters are equal to those it was made of (an edited ``params`` is seen)."""
        p = self.params
        kept = self.__dict__.get("_kernel_args")
        if kept is None or kept[0] != p:
            pvec = np.array([_MM_CHORD, _MM_DEPTH, SINCE_GROUTING_SCALE_MONTHS]
                            + [p[key] for key in type(self)._KERNEL[1]], float)
            kept = self._kernel_args = (dict(p), pvec, int(p["capacity"]))
        return kept[1], kept[2]

    def __call__(self, observation: Any, action_masks: Any = None) -> np.ndarray:
        return self.predict(observation, action_masks=action_masks)[0]

    # ------------------------------------------------------------------ internals
    def decode(self, observation: np.ndarray) -> tuple[dict[str, np.ndarray], float]:
        """Features of one flat observation by name (``(n,)`` each) and the time left."""
        table = np.asarray(observation, float)[:-1].reshape(self.n_sections, N_FEATURES)
        return {name: table[:, k] for name, k in _FEATURE_INDEX.items()}, float(observation[-1])

    def current_levels(self, feats: dict[str, np.ndarray]) -> np.ndarray:
        return np.clip(np.rint(feats["speed_level"] * max(1, self.n_levels - 1)), 0,
                       self.n_levels - 1).astype(np.int64)

    def _priority(self, feats: dict[str, np.ndarray]) -> np.ndarray:
        return feats["chord_offset"]

    def _rule(self, feats: dict[str, np.ndarray], time_left: float,
              levels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError

    def _act_one(self, obs: np.ndarray, mask: np.ndarray) -> np.ndarray:
        n, L = self.n_sections, self.n_levels
        feats, time_left = self.decode(obs)
        speed, want_shim, want_grout = self._rule(feats, time_left, self.current_levels(feats))
        speed = np.clip(np.asarray(speed, np.int64), 0, L - 1)
        m = mask.reshape(n, L + N_WORKS)
        speed_ok, shim_ok, grout_ok = m[:, :L], m[:, L + WORKS_SHIM], m[:, L + WORKS_GROUT]
        for i in range(n):
            if not speed_ok[i, speed[i]]:
                allowed = np.flatnonzero(speed_ok[i])
                if allowed.size:
                    up = allowed[allowed > speed[i]]
                    speed[i] = up[0] if up.size else allowed[-1]
        works = np.full(n, WORKS_NONE, np.int64)
        grout = np.asarray(want_grout, bool) & grout_ok
        shim = np.asarray(want_shim, bool) & shim_ok & ~grout
        works[grout] = WORKS_GROUT
        works[shim] = WORKS_SHIM
        req = np.flatnonzero(works != WORKS_NONE)
        cap = int(self.params["capacity"])
        if req.size > cap:
            prio = self._priority(feats)
            order = sorted(req.tolist(), key=lambda i: (-prio[i], i))
            works[order[cap:]] = WORKS_NONE
        out = np.empty(2 * n, np.int64)
        out[0::2] = speed
        out[1::2] = works
        return out


class DoNothing(HeuristicPolicy):
    """Line speed everywhere, no works."""

    name = "do-nothing"
    PARAMS: ClassVar[ParamSpec] = {}
    _KERNEL = (0, ())

    def _rule(self, feats: dict[str, np.ndarray], time_left: float, levels: np.ndarray):
        n = self.n_sections
        return np.zeros(n, np.int64), np.zeros(n, bool), np.zeros(n, bool)


class SpeedRestrictionOnExceedance(HeuristicPolicy):
    """Speed restrictions driven by the last indices, no works.

    Let ``r = max(car_body_acc, wheel_unloading, derailment_coefficient)`` of a section (each
    already divided by its limit, judged at the section's current speed). If ``r > fraction``
    the section is restricted one level further than its current level (one level a month,
    up to ``L - 1``); if ``r < fraction * lift_ratio`` it returns to line speed; in between it
    keeps its level (hysteresis, so a restriction that works is not lifted at once).
    """

    name = "speed-restriction"
    PARAMS: ClassVar[ParamSpec] = {"fraction": (0.8, 1e-6, 50.0, False),
                                   "lift_ratio": (0.8, 0.0, 1.0, False)}
    SEARCH: ClassVar[dict[str, tuple[float, float]]] = {"fraction": (0.2, 1.5), "lift_ratio": (0.2, 1.0)}
    _KERNEL = (1, ("fraction", "lift_ratio"))

    def _rule(self, feats: dict[str, np.ndarray], time_left: float, levels: np.ndarray):
        p = self.params
        r = np.maximum.reduce([feats["car_body_acc"], feats["wheel_unloading"],
                               feats["derailment_coefficient"]])
        speed = levels.copy()
        speed[r > p["fraction"]] = np.minimum(levels[r > p["fraction"]] + 1, self.n_levels - 1)
        speed[r < p["fraction"] * p["lift_ratio"]] = 0
        n = self.n_sections
        return speed, np.zeros(n, bool), np.zeros(n, bool)


class ThresholdMaintenance(HeuristicPolicy):
    """Works on measured thresholds, always line speed.

    Shim where the measured 10 m-chord offset exceeds ``shim_chord_mm``; grout where the
    measured depth exceeds ``grout_depth_mm`` or the shim reserve (``shim_reserve`` feature x
    ``shim_reserve_mm``, the full reserve) is below ``grout_reserve_mm``. Grouting is preferred
    when both are wanted; if it is masked the section is shimmed when that is wanted and allowed.
    """

    name = "threshold-maintenance"
    PARAMS: ClassVar[ParamSpec] = {"shim_chord_mm": (6.0, 0.0, 500.0, False),
                                   "grout_depth_mm": (20.0, 0.0, 2500.0, False),
                                   "grout_reserve_mm": (10.0, 0.0, 1000.0, False),
                                   "shim_reserve_mm": (30.0, 1e-6, 1000.0, False)}
    SEARCH: ClassVar[dict[str, tuple[float, float]]] = {"shim_chord_mm": (1.0, 30.0), "grout_depth_mm": (5.0, 150.0),
                                                        "grout_reserve_mm": (0.0, 30.0)}
    _KERNEL = (2, ("shim_chord_mm", "grout_depth_mm", "grout_reserve_mm", "shim_reserve_mm"))

    @classmethod
    def _check_params(cls, p: dict[str, float]) -> None:
        _check_reserves(cls.__name__, p)

    def _rule(self, feats: dict[str, np.ndarray], time_left: float, levels: np.ndarray):
        p = self.params
        chord = _mm("chord_offset", feats["chord_offset"])
        depth = _mm("depth", feats["depth"])
        reserve = feats["shim_reserve"] * p["shim_reserve_mm"]
        want_shim = chord > p["shim_chord_mm"]
        want_grout = (depth > p["grout_depth_mm"]) | (reserve < p["grout_reserve_mm"])
        return np.zeros(self.n_sections, np.int64), want_shim, want_grout


class PreventiveGrouting(HeuristicPolicy):
    """Grouting on a fixed schedule, always line speed, no shimming.

    A section is due when the months since its last grouting (``since_grouting`` x 120; a
    section never grouted reads 120) reach ``interval_months`` and its measured depth is at
    least ``min_depth_mm`` (so a flat section is not grouted for nothing at the start). Due
    sections are ranked deepest first (measured depth), at most ``capacity`` a month.
    ``interval_months`` is at most 120, the feature's cap.
    """

    name = "preventive-grouting"
    PARAMS: ClassVar[ParamSpec] = {"interval_months": (24.0, 1.0, SINCE_GROUTING_SCALE_MONTHS, False),
                                   "min_depth_mm": (5.0, 0.0, 2500.0, False)}
    SEARCH: ClassVar[dict[str, tuple[float, float]]] = {"interval_months": (3.0, SINCE_GROUTING_SCALE_MONTHS),
                                                        "min_depth_mm": (0.0, 100.0)}
    _KERNEL = (3, ("interval_months", "min_depth_mm"))

    def _priority(self, feats: dict[str, np.ndarray]):
        return feats["depth"]

    def _rule(self, feats: dict[str, np.ndarray], time_left: float, levels: np.ndarray):
        p = self.params
        months = feats["since_grouting"] * SINCE_GROUTING_SCALE_MONTHS
        # the feature is float32: allow for its rounding at the interval
        due = months >= p["interval_months"] - 1e-3
        want_grout = due & (_mm("depth", feats["depth"]) >= p["min_depth_mm"])
        n = self.n_sections
        return np.zeros(n, np.int64), np.zeros(n, bool), want_grout


class PracticeRules(HeuristicPolicy):
    """Maintenance practice: shim at 6 mm measured 10 m-chord offset; restrict to speed level 1 /
    2 / 3 (60 / 45 / 25 km/h in the default scenario) when the chord offset exceeds 12 / 20 /
    24 mm (line speed below 12 mm); grout when the shim reserve (``shim_reserve`` feature x
    ``shim_reserve_mm``) falls below ``grout_reserve_mm`` (10 mm). Grouting is preferred; if it
    is masked, the section is shimmed when that is wanted and allowed.
    """

    name = "practice-rules"
    PARAMS: ClassVar[ParamSpec] = {"shim_chord_mm": (6.0, 0.0, 500.0, False),
                                   "level1_chord_mm": (12.0, 0.0, 500.0, False),
                                   "level2_chord_mm": (20.0, 0.0, 500.0, False),
                                   "level3_chord_mm": (24.0, 0.0, 500.0, False),
                                   "grout_reserve_mm": (10.0, 0.0, 1000.0, False),
                                   "shim_reserve_mm": (30.0, 1e-6, 1000.0, False)}
    SEARCH: ClassVar[dict[str, tuple[float, float]]] = {"shim_chord_mm": (1.0, 30.0), "level1_chord_mm": (4.0, 40.0),
                                                        "level2_chord_mm": (4.0, 40.0), "level3_chord_mm": (4.0, 40.0),
                                                        "grout_reserve_mm": (0.0, 30.0)}
    _KERNEL = (4, ("shim_chord_mm", "level1_chord_mm", "level2_chord_mm", "level3_chord_mm",
                   "grout_reserve_mm", "shim_reserve_mm"))

    @classmethod
    def _check_params(cls, p: dict[str, float]) -> None:
        if not p["level1_chord_mm"] <= p["level2_chord_mm"] <= p["level3_chord_mm"]:
            raise ValueError(f"{cls.__name__}: level1_chord_mm <= level2_chord_mm <= level3_chord_mm "
                             f"must hold (got {p['level1_chord_mm']:g}, {p['level2_chord_mm']:g}, "
                             f"{p['level3_chord_mm']:g})")
        _check_reserves(cls.__name__, p)

    def _rule(self, feats: dict[str, np.ndarray], time_left: float, levels: np.ndarray):
        p = self.params
        chord = _mm("chord_offset", feats["chord_offset"])
        speed = ((chord > p["level1_chord_mm"]).astype(np.int64) + (chord > p["level2_chord_mm"])
                 + (chord > p["level3_chord_mm"]))
        reserve = feats["shim_reserve"] * p["shim_reserve_mm"]
        return speed, chord > p["shim_chord_mm"], reserve < p["grout_reserve_mm"]


class IndexGuard(HeuristicPolicy):
    """Speed restrictions that guard the safety indices; works as the practice rules decide them,
    first where the margin to the limits is smallest.

    Let ``u`` and ``q`` be a section's measured wheel unloading and Q/P (the observation's
    ``wheel_unloading`` and ``derailment_coefficient`` features: last month's indices at the
    section's speed, with the measurement noise, each divided by its limit). If
    ``max(u, q) > fraction`` the section is restricted one level further than its current level
    (up to ``L - 1``); if both are below ``fraction * lift_ratio`` it is lifted one level towards
    line speed; in between it keeps its level (hysteresis). Works as :class:`PracticeRules`:
    shim where the measured 10 m-chord offset exceeds ``shim_chord_mm``, grout where the shim
    reserve (``shim_reserve`` x ``shim_reserve_mm``) is below ``grout_reserve_mm`` (preferred;
    if masked, shim when that is wanted and allowed). Beyond the capacity, works are kept where
    ``max(u, q)`` is largest (the smallest margin), then in lower sections.
    """

    name = "index-guard"
    PARAMS: ClassVar[ParamSpec] = {"fraction": (0.9, 1e-6, 50.0, False),
                                   "lift_ratio": (0.8, 0.0, 1.0, False),
                                   "shim_chord_mm": (6.0, 0.0, 500.0, False),
                                   "grout_reserve_mm": (10.0, 0.0, 1000.0, False),
                                   "shim_reserve_mm": (30.0, 1e-6, 1000.0, False)}
    SEARCH: ClassVar[dict[str, tuple[float, float]]] = {"fraction": (0.3, 1.5), "lift_ratio": (0.2, 1.0),
                                                        "shim_chord_mm": (1.0, 30.0),
                                                        "grout_reserve_mm": (0.0, 30.0)}
    _KERNEL = (5, ("fraction", "lift_ratio", "shim_chord_mm", "grout_reserve_mm", "shim_reserve_mm"))

    @classmethod
    def _check_params(cls, p: dict[str, float]) -> None:
        _check_reserves(cls.__name__, p)

    def _priority(self, feats: dict[str, np.ndarray]) -> np.ndarray:
        return np.maximum(feats["wheel_unloading"], feats["derailment_coefficient"])

    def _rule(self, feats: dict[str, np.ndarray], time_left: float, levels: np.ndarray):
        p = self.params
        u, q = feats["wheel_unloading"], feats["derailment_coefficient"]
        lift_below = p["fraction"] * p["lift_ratio"]
        restrict = np.maximum(u, q) > p["fraction"]
        lift = (u < lift_below) & (q < lift_below) & ~restrict
        speed = levels.copy()
        speed[restrict] = np.minimum(levels[restrict] + 1, self.n_levels - 1)
        speed[lift] = np.maximum(levels[lift] - 1, 0)
        chord = _mm("chord_offset", feats["chord_offset"])
        reserve = feats["shim_reserve"] * p["shim_reserve_mm"]
        return speed, chord > p["shim_chord_mm"], reserve < p["grout_reserve_mm"]


#: columns of depth, chord offset, speed level, shim reserve, since grouting, car-body
#: acceleration, wheel unloading, Q/P in a section's features (as :data:`_act_kernel` reads them)
_FEATURE_COLUMNS = np.array([_FEATURE_INDEX[f] for f in (
    "depth", "chord_offset", "speed_level", "shim_reserve", "since_grouting", "car_body_acc",
    "wheel_unloading", "derailment_coefficient")], np.int64)
_MM_CHORD = FEATURE_SCALE["chord_offset"] * 1000.0     # the factors of :func:`_mm`
_MM_DEPTH = FEATURE_SCALE["depth"] * 1000.0
_KERNEL_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


@jit
def _act_kernel(kind: int, obs: np.ndarray, masks: np.ndarray, n: int, L: int, col: np.ndarray, p: np.ndarray,
                cap: int, out: np.ndarray) -> bool:
    """:meth:`HeuristicPolicy._act_one` of the six policies, for every row of ``obs`` (k, 9 n + 1),
    float32 or float64) with ``masks`` (k or 1, n (L + 3)) into ``out`` (k, 2 n). ``kind``: 0
    do-nothing, 1 speed restriction, 2 threshold maintenance, 3 preventive grouting, 4 practice
    rules, 5 index guard; ``col``: :data:`_FEATURE_COLUMNS`; ``p``: the mm factors of chord offset and depth,
    the since-grouting scale (months), then the rule's parameters in the order of the class's
    ``_KERNEL`` (arguments, not globals: a cached kernel never holds stale constants). Every step as the
    numpy rules compute it (the same operations on the same float64 values, so the same
    decisions); returns False, leaving ``out`` partly written, if a row holds a NaN (the numpy
    rules' NaN behaviour is then the reference)."""
    mm_chord, mm_depth, since_scale = p[0], p[1], p[2]
    p = p[3:]
    nf = (obs.shape[1] - 1) // n
    w = L + 3
    div = float(max(1, L - 1))
    speed = np.empty(n, np.int64)
    shim = np.empty(n, np.bool_)
    grout = np.empty(n, np.bool_)
    prio = np.empty(n)
    req = np.empty(n, np.int64)
    for r in range(obs.shape[0]):
        for j in range(obs.shape[1]):
            if np.isnan(obs[r, j]):
                return False
        mr = r if masks.shape[0] > 1 else 0
        for i in range(n):
            b = nf * i
            depth = np.float64(obs[r, b + col[0]])
            chord = np.float64(obs[r, b + col[1]])
            lv = np.rint(np.float64(obs[r, b + col[2]]) * div)
            if lv < 0.0:
                lv = 0.0
            if lv > L - 1:
                lv = L - 1.0
            level = np.int64(lv)
            s = 0
            want_shim = False
            want_grout = False
            prio[i] = chord
            if kind == 1:
                acc = np.float64(obs[r, b + col[5]])
                unl = np.float64(obs[r, b + col[6]])
                qp = np.float64(obs[r, b + col[7]])
                x = acc if acc >= unl else unl
                x = x if x >= qp else qp
                s = level
                if x > p[0]:
                    s = min(level + 1, L - 1)
                if x < p[0] * p[1]:
                    s = 0
            elif kind == 2:
                reserve = np.float64(obs[r, b + col[3]]) * p[3]
                want_shim = chord * mm_chord > p[0]
                want_grout = (depth * mm_depth > p[1]) or (reserve < p[2])
            elif kind == 3:
                months = np.float64(obs[r, b + col[4]]) * since_scale
                want_grout = (months >= p[0] - 1e-3) and (depth * mm_depth >= p[1])
                prio[i] = depth
            elif kind == 4:
                c = chord * mm_chord
                s = np.int64(c > p[1]) + np.int64(c > p[2]) + np.int64(c > p[3])
                reserve = np.float64(obs[r, b + col[3]]) * p[5]
                want_shim = c > p[0]
                want_grout = reserve < p[4]
            elif kind == 5:
                unl = np.float64(obs[r, b + col[6]])
                qp = np.float64(obs[r, b + col[7]])
                x = unl if unl >= qp else qp
                prio[i] = x
                lift_below = p[0] * p[1]
                s = level
                if x > p[0]:
                    s = min(level + 1, L - 1)
                elif unl < lift_below and qp < lift_below:
                    s = max(level - 1, 0)
                reserve = np.float64(obs[r, b + col[3]]) * p[4]
                want_shim = chord * mm_chord > p[2]
                want_grout = reserve < p[3]
            if s < 0:
                s = 0
            if s > L - 1:
                s = L - 1
            o = w * i
            if not masks[mr, o + s]:
                up = -1
                last = -1
                for j in range(L):
                    if masks[mr, o + j]:
                        last = j
                        if up < 0 and j > s:
                            up = j
                if up >= 0:
                    s = up
                elif last >= 0:
                    s = last
            speed[i] = s
            grout[i] = want_grout and masks[mr, o + L + 2]
            shim[i] = want_shim and masks[mr, o + L + 1] and not grout[i]
        m = 0
        for i in range(n):
            out[r, 2 * i] = speed[i]
            wk = 2 if grout[i] else (1 if shim[i] else 0)
            out[r, 2 * i + 1] = wk
            if wk != 0:
                req[m] = i
                m += 1
        if m > cap:
            for a in range(1, m):          # stable insertion sort, largest priority first
                x = req[a]
                q = a - 1
                while q >= 0 and prio[req[q]] < prio[x]:
                    req[q + 1] = req[q]
                    q -= 1
                req[q + 1] = x
            for a in range(cap, m):
                out[r, 2 * req[a] + 1] = 0
    return True


HEURISTICS: dict[str, type[HeuristicPolicy]] = {
    cls.name: cls for cls in (DoNothing, SpeedRestrictionOnExceedance, ThresholdMaintenance,
                              PreventiveGrouting, PracticeRules, IndexGuard)
}


def make_heuristic(name: str, env: Any, **params: float) -> HeuristicPolicy:
    """The heuristic registered as ``name`` (see :data:`HEURISTICS`) for ``env``'s spaces."""
    try:
        cls = HEURISTICS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown heuristic {name!r}: must be one of {sorted(HEURISTICS)}") from None
    return cls.for_env(env, **params)


def heuristic_data(data: Any, what: str = "teacher") -> dict[str, Any]:
    """``{"heuristic": name, "params": {...}}`` (a fresh copy) of a heuristic given as plain data, the
    form a residual policy keeps its teacher in (``what`` names it in the errors); ``ValueError`` for
    an unknown heuristic, ``TypeError`` for anything but a mapping (a teacher given by name is
    resolved by :func:`agents.policy_spec.teacher_spec`)."""
    if not isinstance(data, dict):
        raise TypeError(f"{what}={data!r} is invalid: must be a mapping {{'heuristic': name, 'params': {{...}}}} "
                        "(a name or file is resolved by agents.policy_spec.teacher_spec)")
    spec = {"heuristic": data.get("heuristic"), "params": dict(data.get("params") or {})}
    if spec["heuristic"] not in HEURISTICS:
        raise ValueError(f"{what} heuristic {spec['heuristic']!r} is unknown: must be one of {sorted(HEURISTICS)}")
    return spec


__all__ = ["HeuristicPolicy", "DoNothing", "SpeedRestrictionOnExceedance", "ThresholdMaintenance",
           "PreventiveGrouting", "PracticeRules", "IndexGuard", "HEURISTICS", "make_heuristic", "heuristic_data",
           "FEATURE_NAMES"]
