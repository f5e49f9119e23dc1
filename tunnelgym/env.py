"""The maintenance environment: settlement grows month by month, an agent maintains a line of
tunnel sections, the vehicle-track solver judges ride comfort and safety after every step."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from solver import indices as ix

from .costs import cells_touched, comfort_cost_cny, delay_cost_cny
from .scenario import Scenario, load_scenario
from .settlement_process import SettlementProcess
from .works import GroutCampaign, draw_campaign, grout_lift, shim_profile

WORKS_NONE, WORKS_SHIM, WORKS_GROUT = 0, 1, 2
WORKS_NAMES = ("none", "shim", "grout")
EVALUATORS = ("fast", "full")
OBSERVATIONS = ("flat", "dict")

#: per-section observation features, their scale (the value that reads 1.0) and bounds
FEATURES: tuple[tuple[str, str, float, float], ...] = (
    ("depth", "measured peak depth of the rail below its highest point in the section / 50 mm", 0.0, 50.0),
    ("chord_offset", "largest measured 10 m-chord offset / 10 mm", 0.0, 50.0),
    ("growth", "smoothed monthly growth of the measured depth / 2 mm", -50.0, 50.0),
    ("speed_level", "speed level index / (levels - 1): 0 = line speed", 0.0, 1.0),
    ("shim_reserve", "remaining shim reserve / full reserve", 0.0, 1.0),
    ("since_grouting", "months since the last grouting / 120 (1 = never or long ago)", 0.0, 1.0),
    ("car_body_acc", "last peak car-body acceleration / its limit", 0.0, 50.0),
    ("wheel_unloading", "last peak wheel unloading / its limit", 0.0, 50.0),
    ("derailment_coefficient", "last peak Q/P / its limit", 0.0, 50.0),
)
FEATURE_SCALE = {"depth": 0.05, "chord_offset": 0.01, "growth": 0.002}
SINCE_GROUTING_SCALE_MONTHS = 120.0
RAIL_MAP_PAD_M = 20.0


class TunnelMaintenanceEnv(gym.Env):
    """Maintain a metro shield tunnel whose sections settle month by month.

    ## Description
    A line of ``n_sections`` tunnel sections (``line.section_length_m``, 100 m by default).
    Each month the settlement grows (regional drift, gamma-process troughs with power-law mean,
    hotspots, Poisson events; :mod:`tunnelgym.settlement_process`), the agent sets a speed
    limit and may order works in every section, and the solver judges every section at its
    speed limit over its current rail profile: rail-on-fasteners deformation of (settlement
    minus grouting uplift), minus shims, plus the section's random irregularity (German low by
    default, drawn at reset, fixed for the episode).

    Each section is judged over a window that starts ``line.window_lead_m`` before it (80 m:
    the longest trough, more than a car length plus the lead-in the evaluator needs, so the car
    enters the section carrying the motion a trough just before it left) and ends
    ``line.window_trail_m`` after it; the
    peaks count while the car's front wheelset is inside the section. The car thus enters each
    section in the dynamic state the track before it left it in, the judged stretches of
    consecutive sections do not overlap, and a trough across a boundary is judged in full (the
    largest index over the two sections equals that of the same trough inside one section).
    The line's grid extends 20 m beyond the windows so the rail-on-fasteners map has no edge
    inside any window.

    ## Action Space
    ``MultiDiscrete([L, 3] * n_sections)``: per section (in order) the speed level
    (0 = 80 km/h line speed, 1..L-1 the restrictions 60, 45, 25 km/h, ``speeds.levels_kmh``)
    and the works (0 none, 1 fastener shimming, 2 grouting). Speed limits take effect at once.
    :meth:`action_masks` gives the flat boolean mask in sb3-contrib's MultiDiscrete layout
    (``L + 3`` entries per section): shimming is masked when less than
    ``works.shim_min_reserve_m`` of reserve remains (unless the section was grouted since it was
    last shimmed: the fasteners are then readjusted), grouting within
    ``works.grout_min_interval_months`` of the last campaign, and all works when the monthly
    capacity is 0. Choices that still break a constraint are overridden, never silently:
    a masked works choice becomes "none"; beyond the capacity (``works.capacity_per_month``),
    works are kept in order of the measured 10 m-chord offset (largest first, then lower section
    index) and the rest become "none". Every override is listed in ``info["overridden"]``.

    ## Observation Space
    ``observation="flat"`` (default): a float32 ``Box`` of ``9 n_sections + 1`` values, per
    section (in order) the features of :data:`FEATURES` scaled to order one and clipped to
    their bounds, then the fraction of the horizon left. They come from the monthly levelling
    survey (points every ``monitoring.point_spacing_m`` with Gaussian noise
    ``monitoring.levelling_noise_m``) of the rail's settlement-induced profile (the fixed
    irregularity is the survey's as-built baseline and is not part of it), the works history
    and the last indices. ``observation="dict"``: the same values under their names, each of
    shape ``(n_sections,)``, plus ``time_left`` of shape ``(1,)``. The true state is only in
    ``info``.

    ## Rewards
    Per step, in units of ``costs.reward_unit_cny`` (1 M CNY by default), negative:
    ``works`` (shimming per 10 m cell touched, grouting per 10 m cell lifted, at least one cell
    per ordered work, plus the monthly survey of the line), ``delay`` (restriction zones: the
    spec's running-time formula x trains x (passengers x value of time + train-hour cost)),
    ``comfort`` (every passenger passage through a section whose car-body acceleration exceeds
    its limit) and ``safety`` (the incident penalty per section whose wheel unloading or Q/P
    exceeds its limit, or where contact is lost). ``info["reward_parts"]`` holds the four parts,
    which sum to the reward; ``info["costs_cny"]`` the same in CNY. The environment is
    undiscounted.

    ## Starting State
    Settlement zero along the line except what the first month brings; troughs, hotspots,
    the regional drift's phase and the irregularity are drawn from ``self.np_random`` at reset.
    All sections at line speed, full shim reserves, never grouted.

    ## Episode End
    *Termination:* a safety incident when ``safety.terminate_on_incident`` (the line is closed).
    *Truncation:* after ``horizon_months`` steps (also the ``max_episode_steps`` of the
    registered ids: pass ``max_episode_steps`` to ``gymnasium.make`` with a longer horizon).

    ## Arguments
    ``gymnasium.make("tunnelgym/TunnelMaintenance-v0", n_sections=12, horizon_months=120,
    scenario="default", evaluator="fast", workers=1, observation="flat", render_mode=None)``

    | argument | meaning |
    |---|---|
    | ``n_sections`` | number of sections, 1-200 (4 / 12 / 40 for the Small / standard / Large ids) |
    | ``horizon_months`` | episode length, 1-1200 steps of one month |
    | ``scenario`` | a preset (``default``, ``published``, ``soft_clay``, ``stable``), a YAML path, a mapping or a :class:`~tunnelgym.scenario.Scenario` |
    | ``evaluator`` | ``"fast"``: :class:`solver.fast.FastEvaluator` (the linearised model by FFT); ``"full"``: the numba time-domain solver on every section every step |
    | ``workers`` | processes of the ``"full"`` evaluator's pool (1 = in-process) |
    | ``observation`` | ``"flat"`` or ``"dict"`` |
    | ``render_mode`` | ``None``, ``"rgb_array"`` (settlement, rail profile, speed limits, works, indices against their limits) or ``"ansi"`` (a text table) |

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array", "ansi"], "render_fps": 4}

    def __init__(self, n_sections: int = 12, horizon_months: int = 120,
                 scenario: Any = "default", evaluator: str = "fast", workers: int = 1,
                 observation: str = "flat", render_mode: str | None = None) -> None:
        super().__init__()
        self.n_sections = _check_int("n_sections", n_sections, 1, 200)
        self.horizon_months = _check_int("horizon_months", horizon_months, 1, 1200)
        if evaluator not in EVALUATORS:
            raise ValueError(f"evaluator={evaluator!r} is invalid: must be one of {list(EVALUATORS)}")
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation={observation!r} is invalid: must be one of {list(OBSERVATIONS)}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} is invalid: must be None or one of "
                             f"{self.metadata['render_modes']}")
        self.workers = _check_int("workers", workers, 1, 256)
        self.evaluator_name = evaluator
        self.observation_mode = observation
        self.render_mode = render_mode
        self.scenario: Scenario = load_scenario(scenario)
        self.params = self.scenario.model_params()
        sc = self.scenario
        ln = sc.line
        self.levels_kmh = np.asarray(sc.speeds.levels_kmh, float)
        self.n_levels = self.levels_kmh.size
        self.dx_m = ln.grid_dx_m
        self.section_points = int(round(ln.section_length_m / self.dx_m))
        self.line_length_m = self.n_sections * ln.section_length_m
        lead_pts = int(round(ln.window_lead_m / self.dx_m))
        trail_pts = int(round(ln.window_trail_m / self.dx_m))
        pad_pts = int(round(RAIL_MAP_PAD_M / self.dx_m))
        self._lead_m = lead_pts * self.dx_m
        self._first = pad_pts + lead_pts                       # grid index of x = 0
        n_grid = self._first + self.n_sections * self.section_points + trail_pts + pad_pts + 1
        self.x_m = (np.arange(n_grid) - self._first) * self.dx_m
        starts = self._first + self.section_points * np.arange(self.n_sections)
        self._section_start = starts
        self._window_index = (starts[:, None] - lead_pts) + np.arange(
            lead_pts + self.section_points + trail_pts + 1)[None, :]
        self._own_index = starts[:, None] + np.arange(self.section_points)[None, :]
        self._judge = (self._lead_m, self._lead_m + ln.section_length_m)
        # levelling points: every point_spacing_m from one spacing before the line to one after
        step = int(round(sc.monitoring.point_spacing_m / self.dx_m))
        pps = self.section_points // step
        self._survey_index = self._first + step * np.arange(-1, self.n_sections * pps + 2)
        self._survey_section = 1 + pps * np.arange(self.n_sections)[:, None] + np.arange(pps + 1)[None, :]
        self._cell_points = max(1, int(round(sc.costs.cell_length_m / self.dx_m)))
        self._runout_points = int(round(sc.works.shim_runout_m / self.dx_m))
        self._taper_points = int(round(sc.works.grout_taper_m / self.dx_m))
        self._rail_op = None
        self._evaluator = None
        self._executor_stack = None

        self.action_space = spaces.MultiDiscrete(
            np.tile([self.n_levels, len(WORKS_NAMES)], self.n_sections).astype(np.int64))
        lows = np.array([f[2] for f in FEATURES], np.float32)
        highs = np.array([f[3] for f in FEATURES], np.float32)
        self._feature_low, self._feature_high = lows.astype(float), highs.astype(float)
        if observation == "flat":
            self.observation_space = spaces.Box(
                low=np.append(np.tile(lows, self.n_sections), 0.0).astype(np.float32),
                high=np.append(np.tile(highs, self.n_sections), 1.0).astype(np.float32),
                dtype=np.float32)
        else:
            d = {name: spaces.Box(lo, hi, (self.n_sections,), np.float32)
                 for (name, _, lo, hi) in FEATURES}
            d["time_left"] = spaces.Box(0.0, 1.0, (1,), np.float32)
            self.observation_space = spaces.Dict(d)
        self._state_ready = False

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_rail_op"] = None           # rebuilt lazily in the new process
        state["_evaluator"] = None
        state["_executor_stack"] = None
        return state

    # ------------------------------------------------------------------ solver parts
    @property
    def rail_operator(self):
        """The precomputed settlement -> rail map of this line's grid (built once per process)."""
        if self._rail_op is None:
            from solver.rail_operator import RailDeformationOperator

            self._rail_op = RailDeformationOperator(self.params.track, self.dx_m,
                                                    x0_m=float(self.x_m[0]))
        return self._rail_op

    @property
    def evaluator(self):
        """The fast evaluator (cached per process and parameter set) or the full solver."""
        if self._evaluator is None:
            if self.evaluator_name == "fast":
                from solver.fast import evaluator_for

                self._evaluator = evaluator_for(self.params)
            else:
                import contextlib

                from solver.full_evaluator import FullEvaluator
                from solver.parallel import make_executor

                self._executor_stack = contextlib.ExitStack()
                ex = self._executor_stack.enter_context(make_executor(self.workers))
                self._evaluator = FullEvaluator(self.params, executor=ex)
        return self._evaluator

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options:
            raise ValueError(f"options={options!r} is invalid: this environment takes no reset options")
        sc = self.scenario
        rng = self.np_random
        n = self.n_sections
        self.month = 0
        self.process = SettlementProcess(sc, self.x_m, self.line_length_m, rng)
        self._irregularity = self._draw_irregularity(rng)
        self._wheel_profiles = self._irregularity.copy()   # rows 2, 3 (lateral) stay as drawn
        self.uplift_m = np.zeros_like(self.x_m)
        self.shim_m = np.zeros_like(self.x_m)
        self.campaigns: list[GroutCampaign] = []
        self.grout_log: list[dict] = []
        self.speed_level = np.zeros(n, np.int64)
        self.months_since_grouting = np.full(n, np.inf)
        self.grouted_since_shim = np.zeros(n, bool)
        self.works_count = np.zeros((n, 3), np.int64)
        self.last_works = np.zeros(n, np.int64)
        self._growth = np.zeros(n)
        self._update_profiles()
        self._indices = self._judge_sections()
        self._measure(first=True)
        self._state_ready = True
        self._mask = self._compute_mask()
        self._last_overridden: list[dict] = []
        info = self._info(reward_parts={k: 0.0 for k in ("works", "delay", "comfort", "safety")},
                          costs={k: 0.0 for k in ("works", "delay", "comfort", "safety")},
                          overridden=[], incidents=[], delay_s=0.0)
        return self._observation(), info

    def step(self, action):
        if not self._state_ready:
            raise RuntimeError("step() called before reset(): call env.reset(seed=...) first")
        a = self._check_action(action)
        sc, n = self.scenario, self.n_sections
        self.speed_level = a[0::2].copy()
        works, overridden = self._apply_overrides(a[1::2].copy())
        costs = {"works": 0.0, "delay": 0.0, "comfort": 0.0, "safety": 0.0}
        costs["works"] += self._do_works(works)
        costs["works"] += sc.costs.survey_per_km_cny * self.line_length_m / 1000.0
        self._grow()
        self.month += 1
        self.months_since_grouting += 1.0
        self._update_profiles()
        self._indices = self._judge_sections()
        self._measure()
        speeds = self.levels_kmh[self.speed_level]
        delay_s, costs["delay"] = delay_cost_cny(speeds, self.levels_kmh[0], sc.line.section_length_m,
                                                 sc.costs)
        sf = sc.safety
        idx = self._indices
        comfort = idx["car_body_acc"] > sf.car_body_acc_limit_m_s2
        costs["comfort"] = comfort_cost_cny(comfort, sc.costs)
        unsafe = ((idx["wheel_unloading"] > sf.wheel_unloading_limit)
                  | (idx["derailment_coefficient"] > sf.derailment_coefficient_limit)
                  | idx["contact_loss"])
        incidents = np.flatnonzero(unsafe).tolist()
        costs["safety"] = len(incidents) * sf.incident_penalty_cny
        unit = sc.costs.reward_unit_cny
        parts = {k: -v / unit for k, v in costs.items()}
        reward = float(sum(parts.values()))
        terminated = bool(incidents) and sf.terminate_on_incident
        truncated = self.month >= self.horizon_months and not terminated
        self.last_works = works
        self._mask = self._compute_mask()
        self._last_overridden = overridden
        info = self._info(reward_parts=parts, costs=costs, overridden=overridden,
                          incidents=incidents, delay_s=delay_s)
        return self._observation(), reward, terminated, truncated, info

    def action_masks(self) -> np.ndarray:
        """Flat boolean mask, sb3-contrib MultiDiscrete layout: per section L speed entries then
        3 works entries (none, shim, grout), True = allowed."""
        if not self._state_ready:
            raise RuntimeError("action_masks() called before reset()")
        return self._mask.copy()

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'ansi'")
            return None
        if not self._state_ready:
            raise RuntimeError("render() called before reset()")
        from .rendering import render_ansi, render_rgb

        return render_ansi(self) if self.render_mode == "ansi" else render_rgb(self)

    def close(self) -> None:
        if self._executor_stack is not None:
            self._executor_stack.close()
            self._executor_stack = None
            self._evaluator = None
        super().close()

    # ------------------------------------------------------------------ internals
    def _draw_irregularity(self, rng: np.random.Generator) -> np.ndarray:
        """(4, n_grid) vertical left/right, lateral left/right irregularity of the whole line."""
        level = self.scenario.monitoring.irregularity
        if level == "none":
            return np.zeros((4, self.x_m.size))
        from solver.irregularity import sample_german_fft

        length = float(self.x_m[-1] - self.x_m[0])
        prof = sample_german_fft(length, self.dx_m, level.split("-")[1], rng, x0_m=float(self.x_m[0]))
        out = np.stack([prof.left_vertical_m, prof.right_vertical_m, prof.left_lateral_m,
                        prof.right_lateral_m])
        if out.shape[1] != self.x_m.size:  # the series' grid is the line's (same x0, dx)
            out = np.stack([np.interp(self.x_m, prof.x_m, r) for r in out])
        return out

    def _update_profiles(self) -> None:
        """True tunnel settlement net of uplift, the rail's settlement-induced profile, and the
        profiles the wheels meet."""
        self.settlement_m = self.process.settlement_m() - self.uplift_m
        self.rail_settled_m = self.rail_operator.apply(self.settlement_m)
        self.rail_m = self.rail_settled_m - self.shim_m
        wp = self._wheel_profiles
        np.add(self.rail_m, self._irregularity[0], out=wp[0])
        np.add(self.rail_m, self._irregularity[1], out=wp[1])

    def _judge_sections(self) -> dict[str, np.ndarray]:
        """Indices of every section at its speed limit (one evaluator call for the line)."""
        wp = self._wheel_profiles
        first = int(self._window_index[0, 0])
        u = np.lib.stride_tricks.as_strided(                     # (n, 4, n_win) view of the line
            wp[:, first:], shape=(self.n_sections, 4, self._window_index.shape[1]),
            strides=(self.section_points * wp.strides[1], wp.strides[0], wp.strides[1]),
            writeable=False)
        res = self.evaluator.evaluate_rows(self.levels_kmh[self.speed_level], self.dx_m, u,
                                           judge_from_m=self._judge[0], judge_to_m=self._judge[1])
        out = {"car_body_acc": res.car_body_acc_front, "wheel_unloading": res.wheel_unloading,
               "derailment_coefficient": res.derailment_coefficient,
               "contact_loss": np.asarray(res.contact_loss, bool)}
        for k in ("car_body_acc", "wheel_unloading", "derailment_coefficient"):
            if not np.all(np.isfinite(out[k])):
                raise ArithmeticError(f"the {self.evaluator_name} evaluator returned non-finite "
                                      f"{k} at month {self.month}: {out[k]}")
        return out

    def _measure(self, first: bool = False) -> None:
        """The monthly levelling survey: depth, chord offset and smoothed growth per section."""
        sc = self.scenario
        z = self.rail_m[self._survey_index]
        z = z + sc.monitoring.levelling_noise_m * self.np_random.standard_normal(z.size)
        offs = np.abs(z[1:-1] - 0.5 * (z[:-2] + z[2:]))                  # 10 m chord (5 m points)
        offs = np.concatenate(([0.0], offs, [0.0]))
        zs = z[self._survey_section]
        depth = zs.max(axis=1) - zs.min(axis=1)
        chord = offs[self._survey_section].max(axis=1)
        if not first:
            a = sc.monitoring.growth_smoothing
            self._growth = (1.0 - a) * self._growth + a * (depth - self.measured_depth_m)
        self.measured_depth_m = depth
        self.measured_chord_m = chord

    def true_chord_offset_m(self) -> np.ndarray:
        """Largest true 10 m-chord offset of the rail's settlement-induced profile per section."""
        z = self.rail_m
        h = int(round(5.0 / self.dx_m))
        off = np.zeros_like(z)
        off[h:-h] = np.abs(z[h:-h] - 0.5 * (z[:-2 * h] + z[2 * h:]))
        return off[self._own_index].max(axis=1)

    def shim_reserve_m(self) -> np.ndarray:
        """Remaining adjustment reserve per section: full reserve - thickest shim (m)."""
        return self.scenario.works.shim_reserve_m - self.shim_m[self._own_index].max(axis=1)

    def _compute_mask(self) -> np.ndarray:
        sc = self.scenario.works
        n, L = self.n_sections, self.n_levels
        m = np.ones((n, L + 3), bool)
        shim_ok = (self.shim_reserve_m() >= sc.shim_min_reserve_m) | self.grouted_since_shim
        grout_ok = self.months_since_grouting >= sc.grout_min_interval_months
        m[:, L + 1] = shim_ok
        m[:, L + 2] = grout_ok
        if sc.capacity_per_month == 0:
            m[:, L + 1:] = False
        return m.ravel()

    def _check_action(self, action) -> np.ndarray:
        a = np.asarray(action)
        n2 = 2 * self.n_sections
        if a.shape != (n2,):
            raise ValueError(f"action has shape {a.shape}: must be ({n2},) = (speed level, works) "
                             f"for each of the {self.n_sections} sections")
        if not np.issubdtype(a.dtype, np.integer):
            if not (np.issubdtype(a.dtype, np.floating) and np.all(np.isfinite(a)) and np.all(a == np.round(a))):
                raise ValueError(f"action={a.tolist()!r} is invalid: must hold integers")
        a = a.astype(np.int64)
        nvec = self.action_space.nvec
        bad = np.flatnonzero((a < 0) | (a >= nvec))
        if bad.size:
            i = int(bad[0])
            what = "speed level" if i % 2 == 0 else "works"
            raise ValueError(f"action[{i}]={int(a[i])} ({what} of section {i // 2}) is out of range: "
                             f"must be >= 0 and <= {int(nvec[i]) - 1}")
        return a

    def _apply_overrides(self, works: np.ndarray) -> tuple[np.ndarray, list[dict]]:
        L = self.n_levels
        mask = self._mask.reshape(self.n_sections, L + 3)[:, L:]
        overridden = []
        for i in np.flatnonzero(works != WORKS_NONE):
            if not mask[i, works[i]]:
                overridden.append({"section": int(i), "requested": WORKS_NAMES[works[i]],
                                   "applied": "none", "reason": "masked"})
                works[i] = WORKS_NONE
        req = np.flatnonzero(works != WORKS_NONE)
        cap = self.scenario.works.capacity_per_month
        if req.size > cap:
            order = sorted(req.tolist(), key=lambda i: (-self.measured_chord_m[i], i))
            for i in order[cap:]:
                overridden.append({"section": int(i), "requested": WORKS_NAMES[works[i]],
                                   "applied": "none", "reason": "capacity"})
                works[i] = WORKS_NONE
        return works, overridden

    def _do_works(self, works: np.ndarray) -> float:
        sc = self.scenario
        rng = self.np_random
        cost = 0.0
        reg = self.process.regional_m
        for i in np.flatnonzero(works != WORKS_NONE):
            i0 = int(self._section_start[i])
            i1 = i0 + self.section_points
            if works[i] == WORKS_SHIM:
                dev = self.rail_settled_m - reg
                new = shim_profile(dev, self.shim_m, i0, i1, sc.works.shim_reserve_m, self._runout_points)
                cells = cells_touched((new - self.shim_m)[i0:i1], self._cell_points,
                                      sc.works.shim_min_change_m)
                self.shim_m = new
                self.grouted_since_shim[i] = False
                cost += max(1, cells) * sc.costs.shim_per_cell_cny
            else:
                u, f, n_loss, r = draw_campaign(sc.works, rng)
                lo, lift = grout_lift(self.settlement_m - reg, i0, i1, u, self._taper_points)
                self.uplift_m[lo:lo + lift.size] += lift
                self.campaigns.append(GroutCampaign(lo, lift * (f / n_loss), n_loss))
                self.grout_log.append({"month": self.month + 1, "section": int(i), "uplift_m": u,
                                       "lifted_m": float(lift.max()), "loss_fraction": f,
                                       "loss_months": n_loss, "rate_factor": r})
                k = self.process.troughs_in(float(self.x_m[i0]), float(self.x_m[i1]))
                self.process.troughs.multiplier[k] *= r
                self.months_since_grouting[i] = 0.0
                self.grouted_since_shim[i] = True
                cells = cells_touched(lift[i0 - lo:i1 - lo], self._cell_points,
                                      sc.works.shim_min_change_m)
                cost += max(1, cells) * sc.costs.grout_per_cell_cny
            self.works_count[i, works[i]] += 1
        return cost

    def _grow(self) -> None:
        """One month of settlement (with the optional feedback) and of grouting losses."""
        fb = self.scenario.feedback
        factor = None
        if fb.enabled and self.process.troughs.n:
            sec = np.clip((self.process.troughs.centre_m // self.scenario.line.section_length_m)
                          .astype(np.int64), 0, self.n_sections - 1)
            chord_mm = 1000.0 * self.true_chord_offset_m()[sec]
            v = self.levels_kmh[self.speed_level[sec]] / self.levels_kmh[0]
            f = fb.train_induced_fraction
            factor = (1.0 - f) + f * (1.0 + fb.rate_per_mm_chord * chord_mm) * v ** fb.speed_exponent
        self.process.step(factor)
        keep = []
        for c in self.campaigns:
            self.uplift_m[c.i0:c.i0 + c.loss_m.size] -= c.loss_m
            c.months_left -= 1
            if c.months_left > 0:
                keep.append(c)
        self.campaigns = keep

    def _features(self) -> dict[str, np.ndarray]:
        sc = self.scenario
        idx = self._indices
        sf = sc.safety
        since = np.minimum(self.months_since_grouting, SINCE_GROUTING_SCALE_MONTHS) / SINCE_GROUTING_SCALE_MONTHS
        reserve = self.shim_reserve_m() / sc.works.shim_reserve_m if sc.works.shim_reserve_m > 0 else np.zeros(self.n_sections)
        return {
            "depth": self.measured_depth_m / FEATURE_SCALE["depth"],
            "chord_offset": self.measured_chord_m / FEATURE_SCALE["chord_offset"],
            "growth": self._growth / FEATURE_SCALE["growth"],
            "speed_level": self.speed_level / max(1, self.n_levels - 1),
            "shim_reserve": reserve,
            "since_grouting": since,
            "car_body_acc": idx["car_body_acc"] / sf.car_body_acc_limit_m_s2,
            "wheel_unloading": idx["wheel_unloading"] / sf.wheel_unloading_limit,
            "derailment_coefficient": idx["derailment_coefficient"] / sf.derailment_coefficient_limit,
        }

    def _observation(self):
        feats = self._features()
        time_left = min(1.0, max(0.0, 1.0 - self.month / self.horizon_months))
        table = np.stack([feats[name] for (name, *_rest) in FEATURES], axis=1)   # (n, 9)
        np.clip(table, self._feature_low, self._feature_high, out=table)
        if self.observation_mode == "dict":
            out = {name: table[:, k].astype(np.float32) for k, (name, *_rest) in enumerate(FEATURES)}
            out["time_left"] = np.array([time_left], np.float32)
            return out
        obs = np.empty(table.size + 1, np.float32)
        obs[:-1] = table.ravel()
        obs[-1] = time_left
        return obs

    def _info(self, reward_parts, costs, overridden, incidents, delay_s) -> dict[str, Any]:
        idx = self._indices
        own = self._own_index
        return {
            "month": self.month,
            "indices": {k: v.copy() for k, v in idx.items()},
            "reward_parts": dict(reward_parts),
            "costs_cny": dict(costs),
            "settlement": self.settlement_m[own],
            "rail_profile": self.rail_m[own],
            "speed_kmh": self.levels_kmh[self.speed_level],
            "works": np.asarray(self.last_works).copy(),
            "action_mask": self._mask.copy(),
            "overridden": list(overridden),
            "incidents": list(incidents),
            "delay_s_per_train": float(delay_s),
            "shim_reserve_m": self.shim_reserve_m(),
            "events": list(self.process.events),
        }


def _check_int(name: str, value: Any, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}={value!r} is invalid: must be an integer >= {low} and <= {high}")
    if not low <= int(value) <= high:
        raise ValueError(f"{name}={value!r} is out of range: must be >= {low} and <= {high}")
    return int(value)


__all__ = ["TunnelMaintenanceEnv", "FEATURES", "WORKS_NAMES"]
