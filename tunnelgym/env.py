"""The maintenance environment: settlement grows month by month, an agent maintains a line of
tunnel sections, the vehicle-track solver judges ride comfort and safety after every step."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from solver.config import jit
from solver.rail_operator import RailDeformationOperator, _polyphase_apply

from .costs import (
    DelayTable,
    _zone_delay_sum,
    closed_line_cost_per_step,
    closure_cost_per_hour,
    comfort_cost_of_count,
)
from .scenario import Scenario, load_scenario
from .settlement_process import SettlementProcess
from .works import GroutCampaign, draw_campaign, grout_apply, rail_map_stretch, readjust_section, shim_section

if TYPE_CHECKING:
    from solver.fast import FastEvaluator, FastResult, LineEvaluator
    from solver.full_evaluator import FullEvaluator

WORKS_NONE, WORKS_SHIM, WORKS_GROUT = 0, 1, 2
WORKS_NAMES = ("none", "shim", "grout")
#: the parts of the reward, ``info["reward_parts"]`` (they sum to the reward)
REWARD_PARTS = ("works", "delay", "comfort", "safety")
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
    Works are done at the start of the month, before its settlement growth: the groutings first
    (in section order), each followed in the same possession by a readjustment of the fasteners
    over the lifted stretch (shims taken out where the lifted rail would stand above the
    regional level), then the shimmings, which bring the section's rail to the regional level
    on the lifted rail map (shims clip(d, 0, H), d = rail - regional) and run out over
    ``works.shim_runout_m`` into the shims beyond, never above the dip there
    (:mod:`tunnelgym.works`).
    :meth:`action_masks` gives the flat boolean mask in sb3-contrib's MultiDiscrete layout
    (``L + 3`` entries per section): shimming is masked when less than
    ``works.shim_min_reserve_m`` of reserve remains, grouting within
    ``works.grout_min_interval_months`` of the last campaign, all works when the monthly
    capacity is 0, and every speed level but the lowest in a section under an emergency
    restriction (see Rewards). Choices that still break a constraint are overridden, never
    silently: a speed above an emergency restriction becomes the lowest level (listed in
    ``info["speed_overridden"]``); a masked works choice becomes "none"; beyond the capacity
    (``works.capacity_per_month``), works are kept in order of the measured 10 m-chord offset
    (largest first, then lower section index) and the rest become "none" (listed in
    ``info["overridden"]``). ``info["action_executed"]`` is the action carried out, in the
    action's layout.

    ## Observation Space
    ``observation="flat"`` (default): a float32 ``Box`` of ``9 n_sections + 1`` values, per
    section (in order) the features of :data:`FEATURES` scaled to order one and clipped to
    their bounds, then the fraction of the horizon left. What an operator measures:

    * ``depth``, ``chord_offset``, ``growth``: the monthly levelling survey (points every
      ``monitoring.point_spacing_m`` with Gaussian noise ``monitoring.levelling_noise_m``) of
      the rail's settlement-induced profile (the fixed irregularity is the survey's as-built
      baseline and is not part of it);
    * ``car_body_acc``, ``wheel_unloading``, ``derailment_coefficient``: the last month's
      indices as measured, ``max(0, x (1 + sigma z))`` with z ~ N(0, 1) and the relative noise
      ``monitoring.car_body_acc_noise``, ``wheel_unloading_noise``,
      ``derailment_coefficient_noise`` (0 gives the solver's exact values);
    * exact, from the operator's own records: ``speed_level``, ``shim_reserve``,
      ``since_grouting`` and the time left.

    ``observation="dict"``: the same values under their names, each of shape
    ``(n_sections,)``, plus ``time_left`` of shape ``(1,)``. The true state (settlement, rail
    profile, exact indices) is only in ``info``.

    ## Rewards
    Per step, in units of ``costs.reward_unit_cny`` (1 M CNY by default), negative:
    ``works`` (shimming per 10 m cell touched; grouting per 10 m cell lifted plus, at the
    shimming price, each 10 m cell whose shims the readjustment changed; at least one cell per
    ordered work; plus the monthly survey of the line), ``delay`` (restriction zones: the
    running-time formula of docs/environment.md, 'Reward, costs and incidents', x trains
    x (passengers x value of time + train-hour cost)),
    ``comfort`` (every passenger passage through a section whose car-body acceleration exceeds
    its limit) and ``safety``. A section whose true wheel unloading or Q/P exceeds its limit at
    its running speed, or where contact is lost, has an *incident*, priced as the operator's
    response (:func:`tunnelgym.costs.incident_cost_cny`): the risk penalty
    ``safety.incident_penalty_cny`` plus a closure of the section for inspection
    (``safety.closure_hours`` at the bus bridge's cost per hour,
    :func:`tunnelgym.costs.closure_cost_per_hour`); then (``safety.emergency_restriction``) an
    emergency restriction holds the section at the lowest speed level, which the agent cannot
    lift, until works (shimming or grouting) have been carried out there: it lifts from the
    step after the works. ``info["cost"]`` is the number of incidents of the step (the safety
    signal constrained-RL libraries read), ``info["incidents"]`` their sections.
    ``info["reward_parts"]`` holds the four parts, which sum to the reward; ``info["costs_cny"]``
    the same in CNY, ``info["safety_costs_cny"]`` the safety part's penalty, closure and
    closed-line shares. The environment is undiscounted.

    ## Starting State
    Settlement zero along the line except what the first month brings; troughs, hotspots,
    the regional drift's phase and the irregularity are drawn from ``self.np_random`` at reset.
    All sections at line speed, full shim reserves, never grouted.

    ## Episode End
    *Termination:* after ``horizon_months`` steps: the time left is observed, so the horizon is
    part of the task (Gymnasium's rule; a learner must not bootstrap past it). With
    ``safety.terminate_on_incident`` an incident terminates the episode at once and the months
    left are charged as a closed line (:func:`tunnelgym.costs.closed_line_cost_per_step` each),
    so that ending early is never cheaper than going on.
    *Truncation:* only by a ``max_episode_steps`` given to ``gymnasium.make`` (the registered
    ids set none).

    ## Arguments
    ``gymnasium.make("tunnelgym/TunnelMaintenance-v1", n_sections=12, horizon_months=120,
    scenario="default", evaluator="fast", workers=1, observation="flat", render_mode=None,
    info_profiles=True)``

    | argument | meaning |
    |---|---|
    | ``n_sections`` | number of sections, 1-200 (4 / 12 / 40 for the Small / standard / Large ids) |
    | ``horizon_months`` | episode length, 1-1200 steps of one month |
    | ``scenario`` | a preset (``default``, ``published``, ``soft_clay``, ``stable``), a YAML path, a mapping or a :class:`~tunnelgym.scenario.Scenario` |
    | ``evaluator`` | ``"fast"``: :class:`solver.fast.FastEvaluator` (the linearised model by FFT); ``"full"``: the numba time-domain solver on every section every step |
    | ``workers`` | processes of the ``"full"`` evaluator's pool (1 = in-process) |
    | ``observation`` | ``"flat"`` or ``"dict"`` |
    | ``render_mode`` | ``None``, ``"rgb_array"`` (settlement, rail profile, speed limits, works, indices against their limits) or ``"ansi"`` (a text table) |
    | ``info_profiles`` | ``True``: ``info`` holds ``settlement`` and ``rail_profile`` (``(n_sections, points)`` float64 each, 96 % of a pickled ``info``); ``False`` leaves these two out (for vector envs whose workers pickle every ``info``; the whole line's arrays stay readable as ``env.unwrapped.settlement_m`` / ``rail_m``) |

    The attribute ``lean_info`` (default ``False``; not an argument) is for a harness that steps
    the base env itself and reads nothing of ``info`` but ``month``, ``indices``, ``incidents``,
    ``speed_kmh`` and ``works`` (:mod:`agents.evaluation`): ``True`` makes ``info`` these five
    alone, the arrays the env's own (not copies: read them before the next step, never write
    them); the episode is the same to the bit.

    ## Version History
    * v1: incidents priced as the operator's response (penalty, closure, emergency restriction)
      instead of ending the episode; works that keep the rail continuous and readjust the
      fasteners after grouting; settlement calibrated to the cited lines; the horizon ends the
      episode as terminated; measured (noisy) indices in the observation;
      ``info["cost"]``, ``info["action_executed"]``.
    * v0: initial version (retired).
    """  # noqa: E501 (rows of the markdown table above cannot wrap)

    metadata = {"render_modes": ["rgb_array", "ansi"], "render_fps": 4}
    #: ``info`` of the five entries a harness reads, not copied (see the class docstring)
    lean_info: bool = False

    def __init__(self, n_sections: int = 12, horizon_months: int = 120,
                 scenario: Any = "default", evaluator: str = "fast", workers: int = 1,
                 observation: str = "flat", render_mode: str | None = None,
                 info_profiles: bool = True) -> None:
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
        if not isinstance(info_profiles, (bool, np.bool_)):
            raise ValueError(f"info_profiles={info_profiles!r} is invalid: must be True or False")
        self.info_profiles = bool(info_profiles)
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
        self._pps = pps
        self._n_win = self._window_index.shape[1]
        own0 = int(starts[0])
        self._own_slice = slice(own0, own0 + self.n_sections * self.section_points)
        self._survey_cost_cny = sc.costs.survey_per_km_cny * self.line_length_m / 1000.0
        self._delay = DelayTable(self.levels_kmh, self.n_sections, ln.section_length_m, sc.costs)
        self._speed_div = max(1, self.n_levels - 1)
        self._limits = np.array([sc.safety.car_body_acc_limit_m_s2, sc.safety.wheel_unloading_limit,
                                 sc.safety.derailment_coefficient_limit])
        mo, sf = sc.monitoring, sc.safety
        #: relative noise of the measured car-body acceleration, unloading and Q/P
        self._index_sigma = np.array([mo.car_body_acc_noise, mo.wheel_unloading_noise,
                                      mo.derailment_coefficient_noise])
        #: an incident's closure (CNY) and a month of the line closed for good (CNY)
        self._closure_cny = sf.closure_hours * closure_cost_per_hour(sc.costs)
        self._closed_line_cny = closed_line_cost_per_step(sc.costs)
        self._rail_op = None
        self._rail_args = None
        self._evaluator = None
        self._line_eval = None
        self._executor_stack = None

        self.action_space = spaces.MultiDiscrete(
            np.tile([self.n_levels, len(WORKS_NAMES)], self.n_sections).astype(np.int64))
        lows = np.array([f[2] for f in FEATURES], np.float32)
        highs = np.array([f[3] for f in FEATURES], np.float32)
        self._feature_low, self._feature_high = lows.astype(float), highs.astype(float)
        self._nvec = np.asarray(self.action_space.nvec, np.int64)
        # scratch of the overrides (section, requested works, capacity?), rewritten every step
        self._ov_sec = np.zeros(self.n_sections, np.int64)
        self._ov_req = np.zeros(self.n_sections, np.int64)
        self._ov_why = np.zeros(self.n_sections, np.bool_)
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
        state["_rail_args"] = None
        state["_evaluator"] = None
        state["_line_eval"] = None         # (its kept histories of the irregularity too)
        state["_executor_stack"] = None
        return state

    # ------------------------------------------------------------------ solver parts
    @property
    def rail_operator(self) -> RailDeformationOperator:
        """The precomputed settlement -> rail map of this line's grid (built once per process)."""
        if self._rail_op is None:
            from solver.rail_operator import RailDeformationOperator

            self._rail_op = RailDeformationOperator(self.params.track, self.dx_m,
                                                    x0_m=float(self.x_m[0]))
        return self._rail_op

    @property
    def evaluator(self) -> FastEvaluator | FullEvaluator:
        """The fast evaluator (cached per process and parameter set) or the full solver."""
        if self._evaluator is None:
            if self.evaluator_name == "fast":
                from solver.fast import evaluator_for

                self._evaluator = evaluator_for(self.params)
            else:
                import contextlib

                from solver.full_evaluator import FullEvaluator
                from solver.sweeps.parallel import make_executor

                self._executor_stack = contextlib.ExitStack()
                ex = self._executor_stack.enter_context(make_executor(self.workers))
                self._evaluator = FullEvaluator(self.params, executor=ex)
        return self._evaluator

    @property
    def line_evaluator(self) -> LineEvaluator:
        """The fast evaluator on this line's windows (:class:`solver.fast.LineEvaluator`), the
        episode's irregularity set as the windows' fixed part (rebuilt lazily per process)."""
        if self._line_eval is None:
            from solver.fast import LineEvaluator, evaluator_for

            le = LineEvaluator(evaluator_for(self.params), self.levels_kmh, self.dx_m,
                               self._n_win, self._judge[0], self._judge[1],
                               n_rows=self.n_sections, centre=False)
            if getattr(self, "_irregularity", None) is not None:
                le.set_fixed(self._windows(self._irregularity))
            self._line_eval = le
        return self._line_eval

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None
              ) -> tuple[np.ndarray | dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        if options:
            raise ValueError(f"options={options!r} is invalid: this environment takes no reset options")
        sc = self.scenario
        rng = self.np_random
        n = self.n_sections
        self.month = 0
        self.process = SettlementProcess(sc, self.x_m, self.line_length_m, rng)
        self._state_ready = False
        self._irregularity = self._draw_irregularity(rng)
        self._irregularity.setflags(write=False)   # the windows' fixed part (kept histories)
        if self._line_eval is not None:
            self._line_eval.set_fixed(self._windows(self._irregularity))
        self.uplift_m = np.zeros_like(self.x_m)
        self.shim_m = np.zeros_like(self.x_m)
        self.campaigns: list[GroutCampaign] = []
        self.grout_log: list[dict] = []
        self.speed_level = np.zeros(n, np.int64)
        self.emergency = np.zeros(n, bool)       # sections held at the lowest level after an incident
        self._n_held = 0                          # their number
        self.months_since_grouting = np.full(n, np.inf)
        self.grouted_since_shim = np.zeros(n, bool)
        self.works_count = np.zeros((n, 3), np.int64)
        self.last_works = np.zeros(n, np.int64)
        self._growth = np.zeros(n)
        self._reserve_of = None
        self._update_profiles()
        self._indices = self._judge_sections()
        self._measure(first=True)
        self._measured = np.empty((3, n))
        idx = self._indices
        _measure_indices(idx["car_body_acc"], idx["wheel_unloading"], idx["derailment_coefficient"],
                         self._index_sigma, rng.standard_normal(3 * n), self._measured)
        self._state_ready = True
        self._mask = self._compute_mask()
        self._last_overridden: list[dict] = []
        self._executed = np.zeros(2 * n, np.int64)
        zero = dict.fromkeys(REWARD_PARTS, 0.0)
        info = self._info(zero, dict(zero), [], [], [], 0.0, self.levels_kmh[self.speed_level],
                          self._executed.copy(), (0.0, 0.0, 0.0))
        return self._observation(), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray | dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if not self._state_ready:
            raise RuntimeError("step() called before reset(): call env.reset(seed=...) first")
        sc, n, L = self.scenario, self.n_sections, self.n_levels
        speed, works = np.empty(n, np.int64), np.empty(n, np.int64)
        sec, req, why = self._ov_sec, self._ov_req, self._ov_why
        mask_works = self._mask.reshape(n, L + 3)[:, L:]
        cap = sc.works.capacity_per_month
        a = action
        k = -1
        if type(a) is np.ndarray and a.shape == (2 * n,) and a.dtype.kind in "iu":
            # the action's checks, the split into speeds and works and the overrides: one kernel
            k, n_works = _begin_step(a if a.dtype == np.int64 else a.astype(np.int64), self._nvec,
                                     mask_works, cap, self.measured_chord_m, speed, works, sec,
                                     req, why)
        if k < 0:
            a = self._check_action(action)      # raises, or the checked action
            speed[:], works[:] = a[0::2], a[1::2]
            k = _override_kernel(works, mask_works, cap, self.measured_chord_m, sec, req, why)
            n_works = int(np.count_nonzero(works))
        overridden = _override_list(sec, req, why, k)
        emergency, held = self.emergency, self._n_held
        speed_overridden = self._hold_emergency(speed) if held else []
        self.speed_level = speed
        costs = {"works": 0.0, "delay": 0.0, "comfort": 0.0, "safety": 0.0}
        if n_works:
            costs["works"] += self._do_works(works)
            if held:                     # works in a held section lift its restriction next step
                emergency = emergency & (works == 0)
        costs["works"] += self._survey_cost_cny
        self._grow()
        self.month += 1
        self.months_since_grouting += 1.0
        self._update_profiles()
        self._indices = self._judge_sections()
        # the levelling survey (:meth:`_measure`), the measured indices, delay, exceedances, the
        # emergency restrictions, the next mask and the observation's features: one kernel
        normal = self.np_random.standard_normal(self._survey_index.size + 3 * n)
        depth, chord, growth = np.empty((3, n))
        obs, table = self._new_observation()
        mask = np.empty((n, L + 3), np.bool_)
        unsafe = np.empty(n, np.bool_)
        speed_kmh = np.empty(n)
        measured = np.empty((3, n))
        emergency = emergency.copy()
        idx, dl = self._indices, self._delay
        n_comfort, delay_s, n_unsafe, self._n_held = _finish_step(
            self.rail_m, normal, self._growth, self.measured_depth_m, depth, chord, growth,
            idx["car_body_acc"], idx["wheel_unloading"], idx["derailment_coefficient"],
            idx["contact_loss"], speed, speed_kmh, self._shim_reserve(), emergency,
            self.months_since_grouting, unsafe, mask, table, measured,
            *(self.__dict__.get("_finish_consts") or self._finish_consts_of()))
        self._growth, self.measured_depth_m, self.measured_chord_m = growth, depth, chord
        self._measured, self.emergency = measured, emergency
        costs["delay"] = delay_s * dl.per_second
        sf = sc.safety
        costs["comfort"] = comfort_cost_of_count(n_comfort, sc.costs)
        incidents = unsafe.nonzero()[0].tolist() if n_unsafe else []
        closed = 0.0
        penalty = n_unsafe * sf.incident_penalty_cny
        closure = n_unsafe * self._closure_cny
        if n_unsafe and sf.terminate_on_incident:      # the months left of a line closed for good
            closed = max(0, self.horizon_months - self.month) * self._closed_line_cny
        costs["safety"] = penalty + closure + closed
        unit = sc.costs.reward_unit_cny
        pw, pd = -costs["works"] / unit, -costs["delay"] / unit
        pc, ps = -costs["comfort"] / unit, -costs["safety"] / unit
        parts = {"works": pw, "delay": pd, "comfort": pc, "safety": ps}
        reward = float(0 + pw + pd + pc + ps)        # = sum(parts.values()), the same order
        terminated = self.month >= self.horizon_months or (bool(n_unsafe) and sf.terminate_on_incident)
        self.last_works = works
        executed = np.empty(2 * n, np.int64)
        executed[0::2] = speed
        executed[1::2] = works
        self._executed = executed
        self._mask = mask.reshape(-1)
        self._last_overridden = overridden
        info = self._info(parts, costs, overridden, speed_overridden, incidents, delay_s, speed_kmh,
                          executed, (penalty, closure, closed))
        return self._finish_observation(obs, table), reward, terminated, False, info

    def action_masks(self) -> np.ndarray:
        """Flat boolean mask, sb3-contrib MultiDiscrete layout: per section L speed entries then
        3 works entries (none, shim, grout), True = allowed."""
        if not self._state_ready:
            raise RuntimeError("action_masks() called before reset()")
        return self._mask.copy()

    def render(self) -> np.ndarray | str | None:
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
        """True tunnel settlement net of uplift and the rail's settlement-induced profile (the
        profiles the wheels meet add the fixed irregularity: :attr:`_wheel_profiles`)."""
        p = self.process
        kg, period, set_step, half = self.__dict__.get("_rail_args") or self._rail_kernel_args()
        # three new arrays (rows of one block): settlement = (R + local) - uplift, rail = the
        # rail map of it (RailDeformationOperator.apply's kernel), rail_m = rail - shims
        self.settlement_m, self.rail_settled_m, self.rail_m = np.empty((3, self.uplift_m.size))
        if _profiles(p.regional_m, p.local_m, self.uplift_m, self.shim_m, kg, period, set_step,
                     half, self.settlement_m, self.rail_settled_m, self.rail_m) >= 0:
            self.rail_operator.apply(self.settlement_m)   # raises, naming the bad value

    def _finish_consts_of(self) -> tuple:
        """The arguments of :func:`_finish_step` after ``table``: the scenario's constants,
        kept (the scenario does not change after construction)."""
        sc = self.scenario
        mo, w, dl = sc.monitoring, sc.works, self._delay
        self._finish_consts = (
            self._survey_index, mo.levelling_noise_m, self._pps, mo.growth_smoothing,
            self._limits, self._index_sigma, sc.safety.emergency_restriction,
            self.levels_kmh, dl.table, dl.line_kmh, w.shim_min_reserve_m,
            w.grout_min_interval_months, w.capacity_per_month, float(self._speed_div),
            w.shim_reserve_m, SINCE_GROUTING_SCALE_MONTHS, FEATURE_SCALE["depth"],
            FEATURE_SCALE["chord_offset"], FEATURE_SCALE["growth"], self._feature_low,
            self._feature_high)
        return self._finish_consts

    def _rail_kernel_args(self) -> tuple:
        """:attr:`RailDeformationOperator.kernel_args` of :attr:`rail_operator`, kept."""
        self._rail_args = self.rail_operator.kernel_args
        return self._rail_args

    @property
    def _wheel_profiles(self) -> np.ndarray:
        """(4, n_grid) the profiles the wheels meet: vertical left/right = the rail's
        settlement-induced profile + the irregularity, lateral left/right = the irregularity."""
        wp = self._irregularity.copy()
        wp[0] += self.rail_m
        wp[1] += self.rail_m
        return wp

    def _windows(self, line: np.ndarray) -> np.ndarray:
        """Read-only view (n_sections, ..., n_win) of the sections' windows of a line array
        (n_grid,) or (k, n_grid)."""
        first = int(self._window_index[0, 0])
        a = line[..., first:]
        step = self.section_points * a.strides[-1]
        return np.lib.stride_tricks.as_strided(
            a, shape=(self.n_sections,) + a.shape[:-1] + (self._n_win,),
            strides=(step,) + a.strides, writeable=False)

    def _judge_sections(self) -> dict[str, np.ndarray]:
        """Indices of every section at its speed limit (one evaluator call for the line).

        Fast evaluator: :class:`solver.fast.LineEvaluator` on the windows of the rail's profile
        (the irregularity, fixed for the episode, is its fixed part); the same as
        :meth:`_judge_sections_reference` (``evaluate_rows`` on the wheels' profiles) to float32
        rounding (tests/test_env_speed_invariants.py)."""
        if self.evaluator_name == "fast":
            le = self.line_evaluator
            out = le.peaks_line(self.speed_level, self.rail_m, int(self._window_index[0, 0]),
                                self.section_points)      # = evaluate_line's, one array
            unload = out[2]
            return self._checked_indices({
                "car_body_acc": out[0], "wheel_unloading": unload,
                "derailment_coefficient": out[3],
                "contact_loss": le.fe._contact_lost(unload)})   # FastResult's flag
        return self._indices_of(self._evaluate_rows(self.evaluator))

    def _judge_sections_reference(self) -> dict[str, np.ndarray]:
        """Indices by ``FastEvaluator.evaluate_rows`` on the wheels' profiles (no kept state)."""
        from solver.fast import evaluator_for

        return self._indices_of(self._evaluate_rows(evaluator_for(self.params)))

    def _evaluate_rows(self, evaluator: FastEvaluator):
        return evaluator.evaluate_rows(self.levels_kmh[self.speed_level], self.dx_m,
                                       self._windows(self._wheel_profiles),
                                       judge_from_m=self._judge[0], judge_to_m=self._judge[1])

    def _indices_of(self, res: FastResult) -> dict[str, np.ndarray]:
        return self._checked_indices({
            "car_body_acc": res.car_body_acc_front, "wheel_unloading": res.wheel_unloading,
            "derailment_coefficient": res.derailment_coefficient,
            "contact_loss": np.asarray(res.contact_loss, bool)})

    def _checked_indices(self, out: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """``out``, after checking that its three indices are finite (else ArithmeticError)."""
        if not _all_finite(out["car_body_acc"], out["wheel_unloading"],
                           out["derailment_coefficient"]):
            for k in ("car_body_acc", "wheel_unloading", "derailment_coefficient"):
                if not np.all(np.isfinite(out[k])):
                    raise ArithmeticError(f"the {self.evaluator_name} evaluator returned "
                                          f"non-finite {k} at month {self.month}: {out[k]}")
        return out

    def _measure(self, first: bool = False) -> None:
        """The monthly levelling survey: depth, chord offset and smoothed growth per section."""
        mo = self.scenario.monitoring
        normal = self.np_random.standard_normal(self._survey_index.size)
        n = self.n_sections
        depth, chord = np.empty(n), np.empty(n)
        growth = np.zeros(n) if first else np.empty(n)
        _survey(self.rail_m, self._survey_index, mo.levelling_noise_m, normal, self._pps, depth,
                chord, first, mo.growth_smoothing, self._growth,
                depth if first else self.measured_depth_m, growth)
        if not first:
            self._growth = growth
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
        return self._shim_reserve().copy()

    def _shim_reserve(self) -> np.ndarray:
        """:meth:`shim_reserve_m`, recomputed when ``shim_m`` is a new array (shimming makes
        one)."""
        if self._reserve_of is not self.shim_m:
            # H - the thickest shim of each section (own.max(axis=1): a max is exact)
            self._reserve = np.empty(self.n_sections)
            _reserve_kernel(self.shim_m, int(self._section_start[0]), self.section_points,
                            self.scenario.works.shim_reserve_m, self._reserve)
            self._reserve_of = self.shim_m
        return self._reserve

    def _compute_mask(self) -> np.ndarray:
        sc = self.scenario.works
        n, L = self.n_sections, self.n_levels
        m = np.empty((n, L + 3), np.bool_)
        # speeds (only the lowest under an emergency restriction) and "none" allowed; shimming
        # while enough reserve is left, grouting after the minimum interval; no works at capacity 0
        _mask_kernel(self._shim_reserve(), sc.shim_min_reserve_m, self.emergency,
                     self.months_since_grouting, sc.grout_min_interval_months,
                     sc.capacity_per_month, L, m)
        return m.reshape(-1)

    def _hold_emergency(self, speed: np.ndarray) -> list[dict]:
        """Sections under an emergency restriction asked to run faster than the lowest level:
        set to it in ``speed`` (in place) and listed (``info["speed_overridden"]``)."""
        low = self.n_levels - 1
        held = (self.emergency & (speed < low)).nonzero()[0]
        v = self.levels_kmh
        out = [{"section": int(i), "requested_kmh": float(v[speed[i]]), "applied_kmh": float(v[low]),
                "reason": "emergency restriction"} for i in held.tolist()]
        speed[held] = low
        return out

    def _check_action(self, action: np.ndarray) -> np.ndarray:
        n2 = 2 * self.n_sections
        a = np.asarray(action)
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
        L, n = self.n_levels, self.n_sections
        sec, req, why = self._ov_sec, self._ov_req, self._ov_why
        k = _override_kernel(works, self._mask.reshape(n, L + 3)[:, L:],
                             self.scenario.works.capacity_per_month, self.measured_chord_m,
                             sec, req, why)
        return works, _override_list(sec, req, why, k)

    def _do_works(self, works: np.ndarray) -> float:
        """Carry out the month's works (before its settlement growth); returns their cost (CNY).

        The groutings first, in section order, each on the settlement the earlier ones left
        (:func:`~tunnelgym.works.grout_apply`), then the fasteners readjusted over every
        lifted stretch on the rail map of the lifted line (:meth:`_readjust_fasteners`), then
        the shimmings, in section order, on that rail map and the shims the earlier works left
        (:func:`~tunnelgym.works.shim_section`). ``settlement_m``, ``rail_settled_m`` and
        ``rail_m`` are then those of the line after the works."""
        sc = self.scenario
        w = sc.works
        rng = self.np_random
        cost = 0.0
        p = self.process
        reg = p.regional_m
        bounds = self.__dict__.get("_section_bounds") or self._section_bounds_of()
        kinds = works.tolist()
        if WORKS_GROUT in kinds:
            lifted = []
            for i, kind in enumerate(kinds):
                if kind != WORKS_GROUT:
                    continue
                i0, i1, x0, x1 = bounds[i]
                u, f, n_loss, r = draw_campaign(w, rng)
                # the uplift profile added to uplift_m, its monthly loss, the troughs centred in
                # the section growing at r times their rate, the cells lifted inside it
                t = p.troughs
                lo, lift, loss, top, cells = grout_apply(
                    self.settlement_m, reg, self.uplift_m, i0, i1, u, self._taper_points,
                    f / n_loss, self._cell_points, w.shim_min_change_m, t.centre_m,
                    x0, x1, r, t.multiplier)
                hi = lo + lift.size
                # the next campaign lifts what this one left: S = (R + local) - U, as _profiles
                self.settlement_m[lo:hi] = (reg[lo:hi] + p.local_m[lo:hi]) - self.uplift_m[lo:hi]
                lifted.append((i0, lo, hi))
                self.campaigns.append(GroutCampaign(lo, loss, n_loss))
                self.grout_log.append({"month": self.month + 1, "section": i, "uplift_m": u,
                                       "lifted_m": top, "loss_fraction": f,
                                       "loss_months": n_loss, "rate_factor": r})
                self.months_since_grouting[i] = 0.0
                self.grouted_since_shim[i] = True
                cost += max(1, cells) * sc.costs.grout_per_cell_cny
                self.works_count[i, WORKS_GROUT] += 1
            cost += self._readjust_fasteners(lifted)
        if WORKS_SHIM in kinds:
            for i, kind in enumerate(kinds):
                if kind != WORKS_SHIM:
                    continue
                i0, i1 = bounds[i][:2]
                new, cells = shim_section(self.rail_settled_m, reg, self.shim_m, i0, i1,
                                          w.shim_reserve_m, self._runout_points,
                                          self._cell_points, w.shim_min_change_m)
                self.shim_m = new
                self.grouted_since_shim[i] = False
                cost += max(1, cells) * sc.costs.shim_per_cell_cny
                self.works_count[i, WORKS_SHIM] += 1
        self.rail_m = self.rail_settled_m - self.shim_m
        return cost

    def _readjust_fasteners(self, lifted: list[tuple[int, int, int]]) -> float:
        """The fastener readjustment of the month's groutings: :attr:`rail_settled_m` brought
        to the lifted settlement over each lifted stretch [lo, hi) (the section and its taper)
        widened by the rail map's half-width, beyond which the map does not change
        (:func:`~tunnelgym.works.rail_map_stretch`, the whole line's numbers), then the shims
        taken out there where the rail would stand above the regional level
        (:func:`~tunnelgym.works.readjust_section`). ``lifted``: (section's first index, lo,
        hi) per campaign. Returns the cost (CNY): ``costs.shim_per_cell_cny`` per 10 m cell of
        the sections' cell grid whose shims changed by more than ``works.shim_min_change_m``."""
        sc = self.scenario
        args = self.__dict__.get("_rail_args") or self._rail_kernel_args()
        cp, n, reach = self._cell_points, self.shim_m.size, args[3]
        stretches = [(i0, max(0, lo - reach), min(n, hi + reach)) for i0, lo, hi in lifted]
        for _i0, a, b in stretches:
            rail_map_stretch(self.settlement_m, args, a, b, self.rail_settled_m)
        cells = 0
        for i0, a, b in stretches:
            self.shim_m, c = readjust_section(self.rail_settled_m, self.process.regional_m,
                                              self.shim_m, a, b, a - (a - i0) % cp, cp,
                                              sc.works.shim_min_change_m)
            cells += c
        return cells * sc.costs.shim_per_cell_cny

    def _section_bounds_of(self) -> list[tuple[int, int, float, float]]:
        """(i0, i1, x_m[i0], x_m[i1]) of each section's grid points [i0, i1), kept."""
        b = []
        for i0 in self._section_start.tolist():
            i1 = i0 + self.section_points
            b.append((i0, i1, float(self.x_m[i0]), float(self.x_m[i1])))
        self._section_bounds = b
        return b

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

    def _feature_table(self, out: np.ndarray) -> None:
        """The observation's (n_sections, 9) features (:data:`FEATURES`), scaled and clipped, into
        ``out`` (float32): :meth:`_features` in one kernel, the same numbers."""
        m = self._measured
        H = self.scenario.works.shim_reserve_m
        _feature_kernel(self.measured_depth_m, self.measured_chord_m, self._growth,
                        self.speed_level, float(self._speed_div), self._shim_reserve(), H,
                        self.months_since_grouting, SINCE_GROUTING_SCALE_MONTHS,
                        m[0], m[1], m[2],
                        self._limits, FEATURE_SCALE["depth"], FEATURE_SCALE["chord_offset"],
                        FEATURE_SCALE["growth"], self._feature_low, self._feature_high, out)

    def _features(self) -> dict[str, np.ndarray]:
        """The features by name, unclipped (:meth:`_feature_table` is the same in one kernel)."""
        sc = self.scenario
        m = self._measured
        sf = sc.safety
        since = (np.minimum(self.months_since_grouting, SINCE_GROUTING_SCALE_MONTHS)
                 / SINCE_GROUTING_SCALE_MONTHS)
        reserve = (self._shim_reserve() / sc.works.shim_reserve_m if sc.works.shim_reserve_m > 0
                   else np.zeros(self.n_sections))
        return {
            "depth": self.measured_depth_m / FEATURE_SCALE["depth"],
            "chord_offset": self.measured_chord_m / FEATURE_SCALE["chord_offset"],
            "growth": self._growth / FEATURE_SCALE["growth"],
            "speed_level": self.speed_level / max(1, self.n_levels - 1),
            "shim_reserve": reserve,
            "since_grouting": since,
            "car_body_acc": m[0] / sf.car_body_acc_limit_m_s2,
            "wheel_unloading": m[1] / sf.wheel_unloading_limit,
            "derailment_coefficient": m[2] / sf.derailment_coefficient_limit,
        }

    def _observation(self):
        obs, table = self._new_observation()
        self._feature_table(table)
        return self._finish_observation(obs, table)

    def _new_observation(self) -> tuple[np.ndarray | None, np.ndarray]:
        """(flat observation or None, the (n, 9) float32 feature table to fill: a view of it)."""
        n = self.n_sections
        if self.observation_mode == "dict":
            return None, np.empty((n, len(FEATURES)), np.float32)
        obs = np.empty(n * len(FEATURES) + 1, np.float32)
        return obs, obs[:-1].reshape(n, len(FEATURES))

    def _finish_observation(self, obs: np.ndarray | None, table: np.ndarray):
        """The observation with its features in ``table`` (:meth:`_new_observation`)."""
        time_left = min(1.0, max(0.0, 1.0 - self.month / self.horizon_months))
        if obs is None:
            out = {name: np.ascontiguousarray(table[:, k])
                   for k, (name, *_rest) in enumerate(FEATURES)}
            out["time_left"] = np.array([time_left], np.float32)
            return out
        obs[-1] = time_left
        return obs

    def _info(self, reward_parts: dict[str, float], costs: dict[str, float],
              overridden: list[dict], speed_overridden: list[dict], incidents: list[int],
              delay_s: float, speed_kmh: np.ndarray, executed: np.ndarray,
              safety_parts: tuple[float, float, float]) -> dict[str, Any]:
        """The step's ``info``. ``reward_parts``, ``costs``, ``incidents``, ``speed_kmh``
        (the speed limits, km/h) and ``executed`` are new objects of the caller's, kept as they
        are; the rest is copied from the environment's state. ``safety_parts``: the safety
        cost's (penalty, closure, closed line) in CNY."""
        idx = self._indices
        if self.lean_info:
            return {"month": self.month, "indices": idx, "incidents": incidents,
                    "speed_kmh": speed_kmh, "works": self.last_works}
        m = self._measured
        info = {
            "month": self.month,
            "cost": float(len(incidents)),
            "indices": {k: v.copy() for k, v in idx.items()},
            "measured_indices": {"car_body_acc": m[0].copy(), "wheel_unloading": m[1].copy(),
                                 "derailment_coefficient": m[2].copy()},
            "reward_parts": reward_parts,
            "costs_cny": costs,
            "safety_costs_cny": dict(zip(("penalty", "closure", "closed_line"), safety_parts)),
        }
        if self.info_profiles:
            shape = (self.n_sections, self.section_points)
            own = self._own_slice
            info["settlement"] = self.settlement_m[own].reshape(shape).copy()
            info["rail_profile"] = self.rail_m[own].reshape(shape).copy()
        info["speed_kmh"] = speed_kmh
        info["works"] = np.asarray(self.last_works).copy()
        info["action_executed"] = executed
        info["action_mask"] = self._mask.copy()
        info["overridden"] = list(overridden)
        info["speed_overridden"] = list(speed_overridden)
        info["incidents"] = incidents
        info["emergency"] = self.emergency.copy()
        info["delay_s_per_train"] = float(delay_s)
        info["shim_reserve_m"] = self._shim_reserve().copy()
        info["events"] = list(self.process.events)
        return info


@jit
def _reserve_kernel(shim: np.ndarray, first: int, points: int, full: float, out: np.ndarray):
    """out[s] = full - max(shim[first + s points : first + (s + 1) points]) (the shim reserve)."""
    for s in range(out.shape[0]):
        o = first + s * points
        m = shim[o]
        for j in range(o + 1, o + points):
            if shim[j] > m:
                m = shim[j]
        out[s] = full - m


@jit
def _split_action(a: np.ndarray, nvec: np.ndarray, speed: np.ndarray, works: np.ndarray):
    """speed = a[0::2], works = a[1::2] if every entry is in 0 <= a[i] < nvec[i]; returns
    whether it is (else the caller's checks name the bad entry)."""
    for i in range(a.shape[0]):
        if a[i] < 0 or a[i] >= nvec[i]:
            return False
    for s in range(speed.shape[0]):
        speed[s] = a[2 * s]
        works[s] = a[2 * s + 1]
    return True


@jit
def _mask_kernel(reserve: np.ndarray, min_reserve: float, emergency: np.ndarray,
                 months_since: np.ndarray, min_interval: int,
                 capacity: int, n_levels: int, out: np.ndarray):
    """The action mask (n, L + 3) of :meth:`TunnelMaintenanceEnv._compute_mask`: every speed
    level (only the lowest, L - 1, where ``emergency``), "none", shimming while
    reserve >= min_reserve, grouting from min_interval months after the last campaign; no works
    at capacity 0."""
    for s in range(out.shape[0]):
        for j in range(n_levels + 1):
            out[s, j] = True
        if emergency[s]:
            for j in range(n_levels - 1):
                out[s, j] = False
        out[s, n_levels + 1] = capacity != 0 and reserve[s] >= min_reserve
        out[s, n_levels + 2] = capacity != 0 and months_since[s] >= min_interval


@jit
def _exceedances(acc: np.ndarray, unload: np.ndarray, qp: np.ndarray, contact: np.ndarray,
                 limits: np.ndarray, unsafe: np.ndarray):
    """unsafe[s] = unloading or Q/P over its limit or contact lost; returns the number of
    sections whose car-body acceleration is over its limit (strictly, as the limits read)."""
    n = 0
    for s in range(acc.shape[0]):
        if acc[s] > limits[0]:
            n += 1
        unsafe[s] = unload[s] > limits[1] or qp[s] > limits[2] or contact[s]
    return n


@jit
def _all_finite(a: np.ndarray, b: np.ndarray, c: np.ndarray):
    for i in range(a.shape[0]):
        if not (np.isfinite(a[i]) and np.isfinite(b[i]) and np.isfinite(c[i])):
            return False
    return True


@jit
def _profiles(regional: np.ndarray, local: np.ndarray, uplift: np.ndarray, shim: np.ndarray,
              kg: np.ndarray, period: int, set_step: int, half_width: int, settlement: np.ndarray,
              rail_settled: np.ndarray, rail: np.ndarray):
    """settlement = (regional + local) - uplift (SettlementProcess.settlement_m() net of the
    uplift), rail_settled = the rail map of it (:func:`solver.rail_operator._polyphase_apply`,
    as RailDeformationOperator.apply), rail = rail_settled - shim. Returns the map's flag
    (-1, or 0 when the settlement holds a non-finite value)."""
    for i in range(settlement.shape[0]):
        settlement[i] = (regional[i] + local[i]) - uplift[i]
    n = settlement.shape[0]
    bad = _polyphase_apply(settlement.reshape((1, n)), kg, period, set_step, half_width,
                           rail_settled.reshape((1, n)))
    for i in range(n):
        rail[i] = rail_settled[i] - shim[i]
    return bad


@jit
def _override_kernel(works: np.ndarray, mask: np.ndarray, capacity: int, chord: np.ndarray,
                     sec: np.ndarray, req: np.ndarray, why: np.ndarray):
    """:meth:`TunnelMaintenanceEnv._apply_overrides` on arrays: works (n,) is changed in place,
    mask (n, 3) holds the works entries of the action mask. Writes the overrides, in the
    order they are listed, to sec / req (section, requested works) / why (False = masked,
    True = capacity) and returns their number: first every masked choice in section order,
    then, beyond ``capacity`` works, the requests after the first ``capacity`` in order of
    the measured chord offset (largest first, then lower index: a stable sort of -chord)."""
    n = works.shape[0]
    k = 0
    for i in range(n):
        w = works[i]
        if w != 0 and not mask[i, w]:
            sec[k] = i
            req[k] = w
            why[k] = False
            k += 1
            works[i] = 0
    order = np.empty(n, np.int64)
    m = 0
    for i in range(n):
        if works[i] != 0:
            order[m] = i
            m += 1
    if m > capacity:
        for a in range(1, m):          # stable insertion sort on -chord
            x = order[a]
            key = -chord[x]
            b = a - 1
            while b >= 0 and -chord[order[b]] > key:
                order[b + 1] = order[b]
                b -= 1
            order[b + 1] = x
        for a in range(capacity, m):
            i = order[a]
            sec[k] = i
            req[k] = works[i]
            why[k] = True
            k += 1
            works[i] = 0
    return k


@jit
def _survey(rail: np.ndarray, index: np.ndarray, sigma: float, normal: np.ndarray, pps: int,
            depth: np.ndarray, chord: np.ndarray, first: bool, smoothing: float,
            growth_old: np.ndarray,
            depth_old: np.ndarray, growth: np.ndarray):
    """The levelling survey of :meth:`TunnelMaintenanceEnv._measure` in one pass: points
    z = rail[index] + sigma normal, 10 m-chord offsets |z_i - (z_{i-1} + z_{i+1}) / 2| (0 at the two
    end points), per section (points 1 + pps s .. 1 + pps (s + 1)) depth = max z - min z and
    chord = max offset; unless ``first``, growth = (1 - a) growth_old + a (depth - depth_old)."""
    m = index.shape[0]
    z = np.empty(m)
    for i in range(m):
        z[i] = rail[index[i]] + sigma * normal[i]
    offs = np.zeros(m)
    for i in range(1, m - 1):
        offs[i] = abs(z[i] - 0.5 * (z[i - 1] + z[i + 1]))
    for s in range(depth.shape[0]):
        j0 = 1 + pps * s
        hi = z[j0]
        lo = z[j0]
        c = offs[j0]
        for j in range(j0 + 1, j0 + pps + 1):
            if z[j] > hi:
                hi = z[j]
            if z[j] < lo:
                lo = z[j]
            if offs[j] > c:
                c = offs[j]
        depth[s] = hi - lo
        chord[s] = c
        if not first:
            growth[s] = (1.0 - smoothing) * growth_old[s] + smoothing * (depth[s] - depth_old[s])


@jit
def _feature_kernel(depth: np.ndarray, chord: np.ndarray, growth: np.ndarray, level: np.ndarray,
                    level_div: float, reserve: np.ndarray, reserve_full: float, since: np.ndarray,
                    since_scale: float, acc: np.ndarray, unload: np.ndarray,
                    qp: np.ndarray, limits: np.ndarray, s_depth: float, s_chord: float,
                    s_growth: float, low: np.ndarray, high: np.ndarray,
                    out: np.ndarray):
    """out[s, :] = the 9 features of :data:`FEATURES` of section s, clipped to [low, high]
    (as :meth:`TunnelMaintenanceEnv._features`, then the observation's clip and float32)."""
    for s in range(out.shape[0]):
        v = np.empty(9)
        v[0] = depth[s] / s_depth
        v[1] = chord[s] / s_chord
        v[2] = growth[s] / s_growth
        v[3] = level[s] / level_div
        v[4] = reserve[s] / reserve_full if reserve_full > 0 else 0.0
        v[5] = min(since[s], since_scale) / since_scale
        v[6] = acc[s] / limits[0]
        v[7] = unload[s] / limits[1]
        v[8] = qp[s] / limits[2]
        for k in range(9):
            x = v[k]
            if x < low[k]:
                x = low[k]
            if x > high[k]:
                x = high[k]
            out[s, k] = x


def _override_list(sec: np.ndarray, req: np.ndarray, why: np.ndarray, k: int) -> list[dict]:
    """``info["overridden"]`` from the override kernel's first k entries."""
    if k == 0:
        return []
    return [{"section": i, "requested": WORKS_NAMES[r], "applied": "none",
             "reason": "capacity" if c else "masked"}
            for i, r, c in zip(sec[:k].tolist(), req[:k].tolist(), why[:k].tolist())]


@jit
def _begin_step(a: np.ndarray, nvec: np.ndarray, mask: np.ndarray, capacity: int, chord: np.ndarray,
                speed: np.ndarray, works: np.ndarray, sec: np.ndarray, req: np.ndarray,
                why: np.ndarray):
    """:func:`_split_action` then :func:`_override_kernel`: returns (overrides, works left),
    or (-1, 0) when an entry of the action is out of range (nothing written)."""
    if not _split_action(a, nvec, speed, works):
        return -1, 0
    k = _override_kernel(works, mask, capacity, chord, sec, req, why)
    m = 0
    for i in range(works.shape[0]):
        if works[i] != 0:
            m += 1
    return k, m


@jit
def _measure_indices(acc: np.ndarray, unload: np.ndarray, qp: np.ndarray, sigma: np.ndarray,
                     z: np.ndarray, out: np.ndarray):
    """The indices as measured: out[k, i] = max(0, x_k[i] (1 + sigma[k] z[k n + i])) for
    x = (car-body acceleration, wheel unloading, Q/P), n sections (sigma 0: exact)."""
    n = acc.shape[0]
    for i in range(n):
        out[0, i] = max(0.0, acc[i] * (1.0 + sigma[0] * z[i]))
        out[1, i] = max(0.0, unload[i] * (1.0 + sigma[1] * z[n + i]))
        out[2, i] = max(0.0, qp[i] * (1.0 + sigma[2] * z[2 * n + i]))


@jit
def _finish_step(rail: np.ndarray, normal: np.ndarray, growth_old: np.ndarray,
                 depth_old: np.ndarray, depth: np.ndarray, chord: np.ndarray, growth: np.ndarray,
                 acc: np.ndarray, unload: np.ndarray, qp: np.ndarray, contact: np.ndarray,
                 level: np.ndarray, speed: np.ndarray, reserve: np.ndarray,
                 emergency: np.ndarray, months_since: np.ndarray, unsafe: np.ndarray,
                 mask: np.ndarray, table: np.ndarray, measured: np.ndarray,
                 survey_index: np.ndarray, sigma: float,
                 pps: int, smoothing: float, limits: np.ndarray, index_sigma: np.ndarray,
                 emergency_on: bool, levels_kmh: np.ndarray,
                 delay_table: np.ndarray, line_kmh: float, min_reserve: float, min_interval: int,
                 capacity: int, level_div: float, reserve_full: float, since_scale: float,
                 s_depth: float, s_chord: float, s_growth: float, low: np.ndarray,
                 high: np.ndarray):
    """The end of a step in one kernel: the levelling survey into depth, chord and growth
    (:func:`_survey`, not the first; ``normal[:m]``, m survey points), the measured indices
    (:func:`_measure_indices`, ``normal[m:]``), unsafe flags and the number of comfort
    exceedances (:func:`_exceedances`, on the true indices), emergency[i] |= unsafe[i] (if
    ``emergency_on``), speed[i] = levels_kmh[level[i]] (km/h) and the delay per train
    (:class:`tunnelgym.costs.DelayTable`), the next action mask (:func:`_mask_kernel`) and
    the features (:func:`_feature_kernel`) of the new survey and measured indices. Returns
    (comfort exceedances, delay s, unsafe sections, sections under an emergency restriction).
    The arguments from ``survey_index`` on
    are the scenario's constants (:meth:`TunnelMaintenanceEnv._finish_consts_of`)."""
    _survey(rail, survey_index, sigma, normal, pps, depth, chord, False, smoothing, growth_old,
            depth_old, growth)
    _measure_indices(acc, unload, qp, index_sigma, normal[survey_index.shape[0]:], measured)
    n_comfort = _exceedances(acc, unload, qp, contact, limits, unsafe)
    n_held = 0
    for i in range(unsafe.shape[0]):
        if emergency_on and unsafe[i]:
            emergency[i] = True
        if emergency[i]:
            n_held += 1
    for i in range(level.shape[0]):
        speed[i] = levels_kmh[level[i]]
    dt = _zone_delay_sum(speed, level, delay_table, line_kmh)
    _mask_kernel(reserve, min_reserve, emergency, months_since, min_interval, capacity,
                 levels_kmh.shape[0], mask)
    _feature_kernel(depth, chord, growth, level, level_div, reserve, reserve_full, months_since,
                    since_scale, measured[0], measured[1], measured[2], limits, s_depth, s_chord,
                    s_growth, low, high, table)
    n_unsafe = 0
    for i in range(unsafe.shape[0]):
        if unsafe[i]:
            n_unsafe += 1
    return n_comfort, dt, n_unsafe, n_held


def _check_int(name: str, value: Any, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}={value!r} is invalid: must be an integer >= {low} and <= {high}")
    if not low <= int(value) <= high:
        raise ValueError(f"{name}={value!r} is out of range: must be >= {low} and <= {high}")
    return int(value)


__all__ = ["TunnelMaintenanceEnv", "FEATURES", "WORKS_NAMES"]
