"""One call: a car at a speed over a settlement profile plus irregularity -> histories and indices.

Pipeline (docs/model.md, 'Pipeline of one evaluation'): the run's excitation
(:mod:`solver.excitation`: settlement Z(x) -> rail profile by the rail-on-fasteners model -> +
random or measured irregularity, left and right rail, tapered in) -> time-domain simulation on
the cyclic ring (:mod:`solver.kernel`; :func:`prepare_run`, :func:`run`) -> indices
(:mod:`solver.indices`; :func:`compute_indices`).

Run geometry (:func:`solver.excitation.run_geometry`): the front wheelset starts
``lead_in_m`` before the settled region and the run ends when the rear wheelset is
``lead_out_m`` past it. Irregularity starts under the front wheelset and is tapered in (raised
cosine over ``taper_m``), so the run starts from the exact static equilibrium on a smooth track.

:func:`simulate_arrays` runs the same solver on rail profiles given as arrays (the input of
the environments and of :class:`solver.full_evaluator.FullEvaluator`): no settlement model, the
front wheelset from the first sample to the last, indices over a judged range of its position;
:func:`simulate_arrays_ranges` judges one such run over several ranges (the histories filtered
once, :func:`compute_range_indices`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from . import indices as ix
from . import kernel as K
from .exceptions import SolverDivergenceError
from .excitation import Excitation, build_excitation, checked_profiles, profile_excitation, run_geometry
from .fast import judged_range
from .irregularity import IrregularityProfile
from .model import (
    DEFAULT_DT_S,
    MODES,
    CoupledModel,
    build_model,
    resolve_dt,
    static_equilibrium,
    track_arrays,
    vehicle_arrays,
)
from .params import ModelParams
from .settlement import CosineTrough, NoSettlement, SettlementProfile
from .track import ModalTrack, static_modal_deflection, static_modal_velocity
from .validation import check_range

SPEED_RANGE_KMH = (5.0, 400.0)


@dataclass(frozen=True)
class ContactLossEvent:
    """Where and when contact was first lost in a run's judged samples: the first recorded
    sample at which a wheel's low-passed load is below
    :data:`solver.indices.CONTACT_LOSS_LOAD_N` (:func:`solver.indices.contact_lost`).

    ``time_s``: time of that sample (s); ``position_m``: the position of that wheel along the
    line (m, the coordinate of ``SimulationResult.position_m``: front-wheelset position plus
    the wheelset's offset ``wheelset_x_m``); ``front_position_m``: the front wheelset's
    position then (m); ``wheelset``: index of the wheelset (0 = the front one of car 0) and
    ``side``: ``"left"`` or ``"right"`` (the first such wheel if several lose contact at that
    sample).
    """

    time_s: float
    position_m: float
    front_position_m: float
    wheelset: int
    side: str


@dataclass
class SimulationResult:
    """Time histories (recorded every ``record_every`` steps) and the indices of one run.

    Histories of car 0: ``car_body_acc_front`` (vertical, above the front bogie, m/s^2),
    ``car_body_acc_centre``, ``car_body_acc_rear``, ``car_body_roll_acc`` (rad/s^2),
    ``car_body_lateral_acc`` (m/s^2); ``wheel_load_N`` and ``lateral_force_N`` of every wheel,
    shape (n, n_wheelsets, 2), side 0 = left. ``indices``: peaks after the 20 Hz low-pass
    (docs/model.md, 'Indices and limits') plus Sperling, keyed by :data:`solver.indices.INDEX_NAMES` in that
    order; ``raw_indices``: the same peaks without filtering
    (:data:`solver.indices.PEAK_INDEX_NAMES`).

    Contact loss (:func:`solver.indices.contact_lost`: a low-passed wheel load below
    :data:`solver.indices.CONTACT_LOSS_LOAD_N` in the judged samples): ``contact_lost`` is
    True, ``first_contact_loss`` says when and where (:class:`ContactLossEvent`), and in both
    ``indices`` and ``raw_indices`` the wheel unloading is 1 (the wheel carries nothing; by
    definition never more), the smallest wheel load 0 and the derailment coefficient Q/P
    NaN: undefined (:data:`solver.indices.UNDEFINED_WHEN_CONTACT_LOST`; ``None`` in
    :meth:`summary`), not a number to compare with its limit. A lost contact is a
    running-safety exceedance.
    """

    speed_kmh: float
    mode: str
    time_s: np.ndarray
    position_m: np.ndarray
    body: np.ndarray  # (n, n_cars, 5)
    wheel_load_N: np.ndarray
    lateral_force_N: np.ndarray
    excitation_under_front_m: np.ndarray  # (n, 4) vertical L/R, lateral L/R
    rail_deflection_front_m: np.ndarray  # (n, 2)
    static_wheel_load_N: np.ndarray
    excitation: Excitation
    indices: dict[str, float] = field(default_factory=dict)
    raw_indices: dict[str, float] = field(default_factory=dict)
    simulated_time_s: float = 0.0
    wall_time_s: float = 0.0
    contact_lost: bool = False
    #: recorded samples the indices and ``contact_lost`` were taken over (None = all)
    judged_mask: np.ndarray | None = None
    #: wheel-steps of the integration (every wheel at every time step, not only the recorded
    #: ones): ``wheel_steps`` in all, ``no_contact`` with P = 0, ``creep_saturated`` with the
    #: creep force at the friction limit (Shen–Hedrick–Elkins eps >= 3). ``no_contact``
    #: counts the raw Hertz loads that are exactly zero; it may be > 0 for a loss too brief
    #: to take the low-passed load below the contact-loss load (``contact_lost`` False)
    contact_counts: dict[str, int] = field(default_factory=dict)
    #: the first loss of contact in the judged samples (None: contact kept throughout)
    first_contact_loss: ContactLossEvent | None = None
    #: wheelset positions relative to the front wheelset (m, <= 0), index w = wheelset w
    wheelset_x_m: np.ndarray | None = None

    @property
    def car_body_acc_front(self) -> np.ndarray:
        return self.body[:, 0, K.REC_ACC_FRONT]

    @property
    def car_body_acc_centre(self) -> np.ndarray:
        return self.body[:, 0, K.REC_ACC_CENTRE]

    @property
    def car_body_acc_rear(self) -> np.ndarray:
        return self.body[:, 0, K.REC_ACC_REAR]

    @property
    def car_body_roll_acc(self) -> np.ndarray:
        return self.body[:, 0, K.REC_ROLL_ACC]

    @property
    def car_body_lateral_acc(self) -> np.ndarray:
        return self.body[:, 0, K.REC_LAT_ACC]

    @property
    def sample_rate_hz(self) -> float:
        return 1.0 / float(self.time_s[1] - self.time_s[0])

    def summary(self) -> dict[str, Any]:
        """Indices plus run facts, JSON-serialisable (SI units): the indices by name
        (:data:`solver.indices.INDEX_NAMES`; an undefined one, e.g. Q/P where contact is
        lost, is None), ``raw`` the unfiltered peaks, then ``speed_kmh``, ``mode``,
        ``contact_lost`` (bool) with ``contact_lost_time_s``, ``contact_lost_position_m``,
        ``contact_lost_wheelset`` and ``contact_lost_side`` of the first loss
        (:class:`ContactLossEvent`; all None when contact is kept), ``simulated_time_s``,
        ``wall_time_s``."""
        out: dict[str, Any] = {k: _defined(v) for k, v in self.indices.items()}
        out["raw"] = {k: _defined(v) for k, v in self.raw_indices.items()}
        ev = self.first_contact_loss
        out.update(speed_kmh=self.speed_kmh, mode=self.mode,
                   contact_lost=bool(self.contact_lost),
                   contact_lost_time_s=None if ev is None else ev.time_s,
                   contact_lost_position_m=None if ev is None else ev.position_m,
                   contact_lost_wheelset=None if ev is None else ev.wheelset,
                   contact_lost_side=None if ev is None else ev.side,
                   simulated_time_s=self.simulated_time_s, wall_time_s=self.wall_time_s)
        return out


def _defined(v: float) -> float | None:
    """v as a float, None where it is undefined (NaN) or infinite (strict JSON)."""
    f = float(v)
    return f if math.isfinite(f) else None


def simulate(
    speed_kmh: float,
    settlement: SettlementProfile | None = None,
    irregularity: str | IrregularityProfile | None = None,
    seed: int | None = None,
    params: ModelParams | None = None,
    mode: str = "full",
    distance_m: float | None = None,
    x_start_m: float | None = None,
    rail_deformation: bool = True,
) -> SimulationResult:
    """Simulate one car (or ``params.vehicle.n_cars``) over settlement + irregularity.

    Parameters
    ----------
    speed_kmh : running speed, 5–400 km/h.
    settlement : tunnel settlement profile (e.g. ``CosineTrough(40, 0.15)``); None = none.
    irregularity : ``"german-low"``, ``"german-high"``, ``"none"``/None, or a measured
        :class:`~solver.irregularity.IrregularityProfile` (e.g. from ``read_irregularity_csv``).
    seed : seed of the irregularity sample (same seed, same sample).
    params : model parameters (defaults: :class:`~solver.params.ModelParams`).
    mode : ``"full"`` (vertical + lateral, flexible track–tunnel), ``"vertical"``
        (vertical-plane DOFs only, flexible track) or ``"rigid"`` (full vehicle on a rigid
        track with Hertz contact).
    distance_m, x_start_m : override the run geometry (distance travelled by the front wheelset
        and its start position, m).
    rail_deformation : map settlement through the rail-on-fasteners model (default) or apply
        it to the rail directly.
    """
    speed_kmh = check_range("speed_kmh", speed_kmh, *SPEED_RANGE_KMH)
    if mode not in MODES:
        raise ValueError(f"mode={mode!r} is out of range: must be one of {MODES}")
    if isinstance(irregularity, str) and irregularity not in ("none", "german-low", "german-high",
                                                                "low", "high"):
        raise ValueError(f"irregularity={irregularity!r} is out of range: must be one of "
                         "'none', 'german-low', 'german-high' or an IrregularityProfile")
    params = params or ModelParams()
    settlement = settlement or NoSettlement()
    model = build_model(params)
    v = speed_kmh / 3.6
    dt = resolve_dt(model, mode, v)
    irr_profile = irregularity if isinstance(irregularity, IrregularityProfile) else None
    x0, dist = run_geometry(model, settlement, irr_profile, distance_m, x_start_m)
    exc = build_excitation(model, settlement, irregularity, seed, x0, dist, rail_deformation)
    return run(model, exc, v, x0, dist, mode, dt_s=dt)


def check_profile_length(model: CoupledModel, n_x: int, dx_m: float) -> float:
    """Profile length L = (n_x - 1) dx_m (m); raise unless L >= the car's wheel span."""
    span = float(-model.wheelset_x_m.min())
    length = (n_x - 1) * dx_m
    if n_x < 2 or length < span:
        raise ValueError(f"profile length (n_x - 1) dx_m = {length:g} m (n_x={n_x}) is out of "
                         f"range: must be >= the car's wheel span {span:g} m")
    return length


def simulate_arrays(
    speed_kmh: float,
    dx_m: float,
    vertical_left_m: np.ndarray,
    vertical_right_m: np.ndarray,
    lateral_left_m: np.ndarray | None = None,
    lateral_right_m: np.ndarray | None = None,
    *,
    params: ModelParams | None = None,
    mode: str = "full",
    judge_from_m: float | None = None,
    judge_to_m: float | None = None,
) -> SimulationResult:
    """The full time-domain solver on rail profiles given as arrays (the wheels' input).

    Profiles: 1-D, n_x samples every ``dx_m`` (m; vertical positive downward, lateral
    positive to the right), already the rail profile the wheels meet (no rail-deformation map
    applied), each referred to the chord between its end values
    (:func:`solver.excitation.chord_referenced`, exactly as the fast evaluator does). The front
    wheelset starts at the first sample (X = 0) in static equilibrium and runs to the last,
    X = L = (n_x - 1) dx_m (wheels behind it meet a zero profile until they reach X = 0); L
    must be >= the car's wheel span.

    Indices (filtered and raw) and ``contact_lost`` are taken over the recorded samples with
    the front wheelset at judge_from_m <= X <= judge_to_m (0 <= from < to <= L; None = 0 and
    L), after filtering the whole history (:func:`compute_indices`). ``position_m`` of the
    result is X; ``excitation`` holds the chord-referred profiles.
    """
    model, exc, v, length, dt, (lo, hi) = _arrays_setup(
        speed_kmh, dx_m, vertical_left_m, vertical_right_m, lateral_left_m, lateral_right_m,
        params, mode, lambda length: judged_range(judge_from_m, judge_to_m, length))
    return run(model, exc, v, 0.0, length, mode, dt_s=dt, judged_m=(lo, hi))


@dataclass
class JudgedIndices:
    """The indices of one judged range of a run (:func:`simulate_arrays_ranges`): as
    ``SimulationResult.indices``, ``raw_indices`` and ``contact_lost`` of
    :func:`simulate_arrays` with ``judge_from_m=x_from_m, judge_to_m=x_to_m``; ``mask`` is
    the recorded samples judged (:func:`judged_sample_mask`)."""

    x_from_m: float
    x_to_m: float
    indices: dict[str, float]
    raw_indices: dict[str, float]
    contact_lost: bool
    mask: np.ndarray
    first_contact_loss: ContactLossEvent | None = None


def checked_judge_ranges(judge_ranges_m: Any, length_m: float,
                         name: str = "judge_ranges_m") -> np.ndarray:
    """``judge_ranges_m`` as a (k, 2) float array of rows [from, to], k >= 1, each a judged
    range of :func:`solver.fast.judged_range` on a profile of length ``length_m`` (0 <= from
    < to <= length_m); ValueError naming ``name`` (and the row) otherwise."""
    try:
        jr = np.asarray(judge_ranges_m, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={judge_ranges_m!r} could not be converted to a float array: "
                         "must be (k, 2) rows [from, to] (m)") from None
    if jr.ndim != 2 or jr.shape[1] != 2 or jr.shape[0] < 1:
        raise ValueError(f"{name} has shape {jr.shape}: must be (k, 2) with k >= 1 rows "
                         "[from, to] (m of front-wheelset travel past the first sample)")
    for i in range(jr.shape[0]):
        lo, hi = float(jr[i, 0]), float(jr[i, 1])
        try:
            judged_range(lo, hi, length_m)
        except ValueError as e:
            raise ValueError(f"{name}[{i}] = [{lo!r}, {hi!r}] (profile length "
                             f"{length_m:g} m): {e}") from None
    return jr


def simulate_arrays_ranges(
    speed_kmh: float,
    dx_m: float,
    vertical_left_m: np.ndarray,
    vertical_right_m: np.ndarray,
    lateral_left_m: np.ndarray | None = None,
    lateral_right_m: np.ndarray | None = None,
    *,
    judge_ranges_m: Any,
    params: ModelParams | None = None,
    mode: str = "full",
) -> tuple[SimulationResult, list[JudgedIndices]]:
    """:func:`simulate_arrays` judged over several ranges from ONE integration.

    ``judge_ranges_m`` (k, 2): rows [from, to] of front-wheelset position X past the first
    sample, each as ``judge_from_m``, ``judge_to_m`` of :func:`simulate_arrays` (0 <= from <
    to <= L). The histories are filtered once (:func:`compute_range_indices`); entry i of the
    returned list holds range i's indices, equal to those of :func:`simulate_arrays` judged
    over that range (the same run: the integration does not depend on the judged range). The
    result's own ``indices`` are judged over the whole run [0, L], as simulate_arrays'
    default.
    """
    model, exc, v, length, dt, jr = _arrays_setup(
        speed_kmh, dx_m, vertical_left_m, vertical_right_m, lateral_left_m, lateral_right_m,
        params, mode, lambda length: checked_judge_ranges(judge_ranges_m, length))
    res = _integrate(model, exc, v, 0.0, length, mode, dt_s=dt)
    ranges = [(0.0, length)] + [(float(a), float(b)) for a, b in jr]
    judged = compute_range_indices(res, ranges)
    whole = judged[0]
    res.indices.update(whole.indices)
    res.raw_indices.update(whole.raw_indices)
    res.contact_lost = whole.contact_lost
    res.first_contact_loss = whole.first_contact_loss
    res.judged_mask = whole.mask
    return res, judged[1:]


def _arrays_setup(speed_kmh: float, dx_m: float, vertical_left_m: np.ndarray, vertical_right_m: np.ndarray,
                  lateral_left_m: np.ndarray | None, lateral_right_m: np.ndarray | None,
                  params: ModelParams | None, mode: str, check_judged: Callable[[float], Any]) -> tuple:
    """Checks and excitation of :func:`simulate_arrays`: (model, exc, v, L, dt,
    check_judged(L)), the judged range(s) checked right after the profile length."""
    speed_kmh = check_range("speed_kmh", speed_kmh, *SPEED_RANGE_KMH)
    dx_m = check_range("dx_m", dx_m, 1e-3, 2.0)
    if mode not in MODES:
        raise ValueError(f"mode={mode!r} is out of range: must be one of {MODES}")
    zl, zr, yl, yr = checked_profiles(vertical_left_m, vertical_right_m, lateral_left_m,
                                      lateral_right_m)
    params = params or ModelParams()
    model = build_model(params)
    length = check_profile_length(model, zl.size, dx_m)
    judged = check_judged(length)
    exc = profile_excitation(dx_m, zl, zr, yl, yr)
    v = speed_kmh / 3.6
    dt = resolve_dt(model, mode, v)
    return model, exc, v, length, dt, judged


def run(model: CoupledModel, exc: Excitation, speed_m_s: float, x_start_m: float,
        distance_m: float, mode: str, track: ModalTrack | None = None,
        track_offset_m: float = 0.0, dt_s: float | None = None, *,
        judged_m: tuple[float, float] | None = None) -> SimulationResult:
    """Integrate the prepared excitation and compute the indices.

    ``track`` replaces the model's ring, e.g. a long straight sine-basis track from
    :func:`solver.model.track_for` (then line position x sits at track position
    x - ``track_offset_m``). ``dt_s`` overrides the time step (default: the parameter's, or
    1e-4 s when it is None); no stability check here (see :func:`solver.model.resolve_dt`).
    ``judged_m = (x_from, x_to)``: take the indices only over recorded samples with the front
    wheelset at line position x_from <= x <= x_to (see :func:`judged_sample_mask`; None = all).
    """
    res = _integrate(model, exc, speed_m_s, x_start_m, distance_m, mode, track,
                     track_offset_m, dt_s)
    mask = None if judged_m is None else judged_sample_mask(res.position_m, *judged_m)
    compute_indices(res, mask)
    return res


@dataclass
class KernelRun:
    """The prepared input of one :func:`solver.kernel.simulate_kernel` call (see
    :func:`prepare_run`): the seven argument groups plus the run facts the result needs."""

    vehicle: K.VehicleArrays
    cpar: np.ndarray
    track: K.TrackArrays
    excitation: K.ExcitationArrays
    control: K.RunControl
    state: K.KernelState
    recorder: K.Recorder
    static_wheel_load_N: np.ndarray
    n_valid: int  # rows of the recorder a complete run fills

    def kernel_args(self) -> tuple:
        return (self.vehicle, self.cpar, self.track, self.excitation, self.control, self.state,
                self.recorder)


def excitation_arrays(exc: Excitation) -> K.ExcitationArrays:
    """The excitation group of the kernel."""
    return K.pack(K.ExcitationArrays, x0=exc.x0_m, dx=exc.dx_m, eta_zl=exc.vertical_left_m,
                  eta_zr=exc.vertical_right_m, eta_yl=exc.lateral_left_m,
                  eta_yr=exc.lateral_right_m)


def new_recorder(n_rec: int, n_cars: int, n_ws: int) -> K.Recorder:
    """Zeroed outputs for ``n_rec`` recorded rows."""
    return K.pack(K.Recorder, t=np.zeros(n_rec), x=np.zeros(n_rec),
                  body=np.zeros((n_rec, n_cars, K.N_REC_BODY)),
                  P=np.zeros((n_rec, n_ws, 2)), Q=np.zeros((n_rec, n_ws, 2)),
                  eta=np.zeros((n_rec, 4)), zrail=np.zeros((n_rec, 2)),
                  counts=np.zeros(K.N_COUNTS, dtype=np.int64))


def prepare_run(model: CoupledModel, exc: Excitation, speed_m_s: float, x_start_m: float,
                distance_m: float, mode: str, track: ModalTrack | None = None,
                track_offset_m: float = 0.0, dt_s: float | None = None) -> KernelRun:
    """Everything :func:`solver.kernel.simulate_kernel` needs for the run of :func:`run`
    (same arguments): the initial state is the static equilibrium at ``x_start_m``, with the
    track's modal rates of loads moving at ``speed_m_s``."""
    p = model.params
    sim = p.simulation
    dt = dt_s if dt_s is not None else (sim.dt_s if sim.dt_s is not None else DEFAULT_DT_S)
    vm = model.vehicle
    n_steps = int(np.ceil(distance_m / (speed_m_s * dt)))
    n_rec = n_steps // sim.record_every + 1
    n_ws = vm.wheelset_dof.shape[0]
    flexible = mode != "rigid"
    lateral = mode != "vertical"
    trk = model.track if track is None else track
    static_P = model.static_wheel_load_N
    static_xv = model.static_xv if flexible else model.static_xv_rigid
    if track is not None and flexible:
        static_xv, static_P, _ = static_equilibrium(vm, trk, model.cpar, x_start_m - track_offset_m)
    nm = trk.n_modes
    x_loads = np.repeat(x_start_m - track_offset_m + vm.wheelset_x_m, 2)
    layers = np.tile([0, 1], n_ws)
    if flexible:
        qz = static_modal_deflection(trk, static_P.ravel(), x_loads, layers)
        vqz = static_modal_velocity(trk, static_P.ravel(), x_loads, layers, speed_m_s)
    else:
        qz = np.zeros((nm, trk.nz))
        vqz = np.zeros((nm, trk.nz))
    qy, vqy, qt, vqt = (np.zeros((nm, 2)) for _ in range(4))
    state = K.pack(K.KernelState, xv=np.array(static_xv, dtype=np.float64),
                   vv=np.zeros(vm.n_dof), qz=np.ascontiguousarray(qz, dtype=np.float64),
                   vqz=np.ascontiguousarray(vqz, dtype=np.float64), qy=qy, vqy=vqy, qt=qt,
                   vqt=vqt)
    control = K.pack(K.RunControl, speed=speed_m_s, dt=dt, n_steps=n_steps, x_front0=x_start_m,
                     record_every=sim.record_every, flexible=flexible, lateral=lateral,
                     track_offset=track_offset_m)
    return KernelRun(
        vehicle=vehicle_arrays(model, lateral), cpar=np.ascontiguousarray(model.cpar, np.float64),
        track=track_arrays(trk), excitation=excitation_arrays(exc), control=control,
        state=state, recorder=new_recorder(n_rec, vm.n_cars, n_ws),
        static_wheel_load_N=static_P,
        n_valid=min(n_rec, (n_steps - 1) // sim.record_every + 1))


def _integrate(model: CoupledModel, exc: Excitation, speed_m_s: float, x_start_m: float,
               distance_m: float, mode: str, track: ModalTrack | None = None,
               track_offset_m: float = 0.0, dt_s: float | None = None) -> SimulationResult:
    """The integration of :func:`run`: the result with its histories, indices not yet
    computed."""
    kr = prepare_run(model, exc, speed_m_s, x_start_m, distance_m, mode, track,
                     track_offset_m, dt_s)
    dt, n_steps = kr.control.dt, kr.control.n_steps
    t0 = time.perf_counter()
    status, done = K.simulate_kernel(*kr.kernel_args())
    wall = time.perf_counter() - t0
    if status != 0:
        t_fail = done * dt
        raise SolverDivergenceError(
            f"integration diverged at t={t_fail:.4f} s (front wheelset at "
            f"x={x_start_m + speed_m_s * t_fail:.2f} m, speed {speed_m_s * 3.6:g} km/h, "
            f"mode {mode!r}): the state became non-finite or ran away (|x| >= 10 m or rad, |v| >= 100 m/s); reduce "
            f"SimulationParams.dt_s (now {dt:g} s) or check the excitation amplitude")
    n_ok = kr.n_valid
    rec = kr.recorder
    counts = rec.counts
    res = SimulationResult(
        speed_kmh=speed_m_s * 3.6, mode=mode, time_s=rec.t[:n_ok], position_m=rec.x[:n_ok],
        body=rec.body[:n_ok], wheel_load_N=rec.P[:n_ok], lateral_force_N=rec.Q[:n_ok],
        excitation_under_front_m=rec.eta[:n_ok], rail_deflection_front_m=rec.zrail[:n_ok],
        static_wheel_load_N=kr.static_wheel_load_N, excitation=exc,
        simulated_time_s=n_steps * dt, wall_time_s=wall,
        wheelset_x_m=np.array(model.vehicle.wheelset_x_m, dtype=float),
        contact_counts={"wheel_steps": int(n_steps * 2 * model.vehicle.wheelset_dof.shape[0]),
                        "no_contact": int(counts[K.COUNT_NO_CONTACT]),
                        "creep_saturated": int(counts[K.COUNT_CREEP_SATURATED])})
    return res


def judged_sample_mask(position_m: np.ndarray, x_from_m: float, x_to_m: float,
                       tol_m: float = 1e-9) -> np.ndarray:
    """Samples with x_from_m <= position_m <= x_to_m (within ``tol_m``); if none, the first
    sample at or after x_from_m (the last sample when there is none)."""
    x = np.asarray(position_m, float)
    mask = (x >= x_from_m - tol_m) & (x <= x_to_m + tol_m)
    if x.size and not mask.any():
        mask[min(int(np.searchsorted(x, x_from_m - tol_m)), x.size - 1)] = True
    return mask


def compute_indices(res: SimulationResult, mask: np.ndarray | None = None) -> None:
    """Fill ``res.indices`` (20 Hz low-passed peaks, docs/model.md, 'Indices and limits') and ``res.raw_indices``.

    ``mask`` (bool, one per recorded sample; None = all): the histories are filtered whole,
    then the peaks, ``res.contact_lost`` and the Sperling indices (of the unfiltered
    histories) are taken over the masked samples only; it is stored as ``res.judged_mask``.
    """
    n = res.time_s.size
    sel = slice(None) if mask is None else _checked_mask(mask, n)
    res.judged_mask = None if mask is None else sel
    hist = _index_histories(res)
    indices, raw, lost, first = _indices_over(res, hist, sel, mask is None)
    res.indices.update(indices)
    res.raw_indices.update(raw)
    res.contact_lost = lost
    res.first_contact_loss = first


def compute_range_indices(res: SimulationResult,
                          ranges_m: list[tuple[float, float]]) -> list[JudgedIndices]:
    """The indices of :func:`compute_indices` for several judged ranges of one run: the
    histories are filtered once, then for range i = (x_from, x_to) the peaks, contact_lost
    and Sperling indices are taken over :func:`judged_sample_mask` (position_m, x_from,
    x_to), exactly as ``compute_indices(res, that mask)`` takes them (``res`` is not
    changed)."""
    hist = _index_histories(res)
    out = []
    for x_from, x_to in ranges_m:
        sel = judged_sample_mask(res.position_m, x_from, x_to)
        indices, raw, lost, first = _indices_over(res, hist, sel, False)
        out.append(JudgedIndices(float(x_from), float(x_to), indices, raw, lost, sel, first))
    return out


def _checked_mask(mask: np.ndarray, n: int) -> np.ndarray:
    sel = np.asarray(mask, dtype=bool)
    if sel.shape != (n,):
        raise ValueError(f"mask has shape {sel.shape}: must be ({n},), one per recorded sample")
    if not sel.any():
        raise ValueError("mask selects no recorded sample: must select at least one")
    return sel


def _index_histories(res: SimulationResult, raw: bool = True) -> dict[bool, tuple[np.ndarray, ...]]:
    """{filtered: (body (cars, 5, n), P (n, n_ws, 2), Q (n, n_ws, 2))}: the whole histories
    the indices are taken from, 20 Hz low-passed (True) and raw (False; left out when
    ``raw`` is False)."""
    fs = res.sample_rate_hz
    out = {}
    for filtered in ((True, False) if raw else (True,)):
        def f(sig: np.ndarray, cutoff: float, filtered: bool = filtered):
            return ix.lowpass(sig, fs, cutoff) if filtered else sig
        body = np.moveaxis(res.body, 0, -1)  # (cars, 5, n)
        body = f(body, ix.CAR_BODY_FILTER_HZ)
        P = f(np.moveaxis(res.wheel_load_N, 0, -1), ix.WHEEL_FORCE_FILTER_HZ)
        Q = f(np.moveaxis(res.lateral_force_N, 0, -1), ix.WHEEL_FORCE_FILTER_HZ)
        out[filtered] = (body, np.moveaxis(P, -1, 0), np.moveaxis(Q, -1, 0))
    return out


def _indices_over(res: SimulationResult, hist: dict[bool, tuple[np.ndarray, ...]],
                  sel: slice | np.ndarray, whole: bool
                  ) -> tuple[dict[str, float], dict[str, float], bool, ContactLossEvent | None]:
    """(indices, raw_indices, contact_lost, first contact loss) over the samples ``sel`` of
    the histories ``hist`` (:func:`_index_histories`); ``whole``: sel selects everything (no
    mask).

    Contact is lost where a low-passed wheel load is below the contact-loss load
    (:func:`solver.indices.contact_lost`); then, in both the filtered and the raw peaks, the
    unloading rate is 1 and the smallest wheel load 0 (the wheel carries nothing: the
    low-passed load may undershoot zero, which is no load the wheel ever had) and Q/P is NaN
    (undefined). Otherwise the unloading peak is max (P0 - P)/P0 (never above 1)."""
    fs = res.sample_rate_hz
    P0 = res.static_wheel_load_N[None, :, :]
    indices: dict[str, float] = {}
    raw: dict[str, float] = {}
    lost = False
    first = None
    for filtered, target in ((True, indices), (False, raw)):
        body, P, Q = hist[filtered]
        body = body[..., sel]
        P = P[sel]
        Q = Q[sel]
        if filtered:
            lost_at = np.asarray(ix.contact_lost(P))            # (n_sel, n_ws, 2)
            lost = bool(lost_at.any())
            if lost:
                first = _first_contact_loss(res, sel, lost_at)
        target["car_body_acc_front"] = float(np.max(np.abs(body[:, K.REC_ACC_FRONT])))
        target["car_body_acc_centre"] = float(np.max(np.abs(body[:, K.REC_ACC_CENTRE])))
        target["car_body_acc_rear"] = float(np.max(np.abs(body[:, K.REC_ACC_REAR])))
        target["car_body_roll_acc"] = float(np.max(np.abs(body[:, K.REC_ROLL_ACC])))
        target["car_body_lateral_acc"] = float(np.max(np.abs(body[:, K.REC_LAT_ACC])))
        if lost:
            target["wheel_unloading"] = 1.0
            target["derailment_coefficient"] = math.nan
        else:
            target["wheel_unloading"] = min(float(np.max(ix.wheel_unloading_rate(P, P0))), 1.0)
            target["derailment_coefficient"] = float(np.max(ix.derailment_coefficient(Q, P).ratio))
        target["wheelset_lateral_force"] = float(np.max(np.abs(Q.sum(axis=2))))
        target["wheel_load_max"] = float(np.max(P))
        target["wheel_load_min"] = 0.0 if lost else float(np.min(P))
    centre, lateral = res.car_body_acc_centre[sel], res.car_body_lateral_acc[sel]
    if whole or centre.size >= 2:
        indices["sperling_vertical"] = float(ix.sperling_index(centre, fs, "vertical"))
        indices["sperling_lateral"] = float(ix.sperling_index(lateral, fs, "lateral"))
    else:  # a single judged sample has no spectrum
        indices["sperling_vertical"] = indices["sperling_lateral"] = float("nan")
    return ({k: indices[k] for k in ix.INDEX_NAMES}, {k: raw[k] for k in ix.PEAK_INDEX_NAMES},
            lost, first)


def bounded_derailment_coefficient(res: SimulationResult, mask: np.ndarray | None = None) -> float:
    """Peak of |Q| / max(P, CONTACT_LOSS_LOAD_N) of the low-passed wheel forces over the
    recorded samples ``mask`` (None = all): the bounded ratio the fast evaluator reports as
    its Q/P array where contact is lost (:class:`solver.fast.FastResult`). Where contact is
    lost it is no derailment coefficient (``res.indices`` holds NaN there); equal to
    ``res.indices["derailment_coefficient"]`` where contact is kept."""
    _body, P, Q = _index_histories(res, raw=False)[True]
    sel = slice(None) if mask is None else _checked_mask(mask, res.time_s.size)
    return float(np.max(ix.derailment_coefficient(Q[sel], P[sel]).ratio))


def _first_contact_loss(res: SimulationResult, sel: slice | np.ndarray, lost_at: np.ndarray) -> ContactLossEvent:
    """The :class:`ContactLossEvent` of the first judged sample with a lost wheel
    (``lost_at`` (n_sel, n_ws, 2): the judged samples' contact-loss mask)."""
    flat = lost_at.reshape(lost_at.shape[0], -1)
    i = int(np.argmax(flat.any(axis=1)))
    w, side = divmod(int(np.argmax(flat[i])), 2)
    t = res.time_s[sel][i]
    x = float(res.position_m[sel][i])
    offset = 0.0 if res.wheelset_x_m is None else float(res.wheelset_x_m[w])
    return ContactLossEvent(time_s=float(t), position_m=x + offset, front_position_m=x,
                            wheelset=w, side=("left", "right")[side])


def cosine_trough(wavelength_m: float, depth_m: float, centre_m: float = 0.0) -> CosineTrough:
    """The standard settlement shape (docs/model.md, 'Pipeline of one evaluation')."""
    return CosineTrough(wavelength_m=wavelength_m, depth_m=depth_m, centre_m=centre_m)
