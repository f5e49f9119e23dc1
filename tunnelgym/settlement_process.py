"""Settlement growth along the line, month by month (docs/environment.md, 'Settlement growth and
monitoring').

S(x, t) = R(x, t) + sum_k D_k(t) phi_k(x) - U(x, t), with

* regional drift R: dR/dt = r (1 + a sin(2 pi x / lambda_r + phase)), phase ~ U[0, 2 pi);
* local troughs k: a fixed shape phi_k (full-wave cosine of wavelength s_k, or a Gaussian with
  the same 2-sigma width, peak 1) and a depth D_k(t), a gamma process with shape function
  eta(t) = (1 / cv^2) g(t) / g(10 yr), g(t) = (t + t0)^b - t0^b, and scale theta_k = mu_k cv^2,
  so E[D_k(10 yr)] = mu_k and CV[D_k(10 yr)] = cv. Monthly increments are
  dD_k = m_k Gamma(eta(t + dt) - eta(t), theta_k), m_k the trough's rate multiplier
  (grouting's resumed-rate factor, events, feedback). A regular trough's 10-year mean is
  mu_k = mu_r exp(sigma Z - sigma^2 / 2) (lognormal, mean mu_r kept), a hotspot's
  mu_k = F_k mu_r (F_k ~ U[factor_min, factor_max]: the factor is the hotspots' spread), and
  ``troughs.mean_depth_10y_m`` is the mean over all the troughs a line starts with, hotspots
  included: mu_r = mean (n_r + n_h) / (n_r + n_h E[F]) (:func:`regular_mean_depth_10y_m`);
* events: Poisson, rate per km per year; each opens a new trough of lognormal depth (then
  growing like a regular trough) or deepens the nearest trough by that depth and multiplies its
  rate by ``speedup_factor``;
* grouting uplift U (kept by :mod:`tunnelgym.works`).

All draws come from the generator passed in (the environment's ``np_random``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from solver.config import jit

from .scenario import Scenario

MONTH_YEARS = 1.0 / 12.0
#: Above this many runs of equal shapes :func:`standard_gamma_runs` makes one array call (measured
#: here: a scalar draw 0.5 us, a scalar-shape call with ``out=`` 1.2-1.8 us, the array call 5.2 us
#: for 15 troughs, 5.8 us for 30: six runs cost about one array call)
ARRAY_DRAW_RUNS = 6


def standard_gamma_runs(rng: np.random.Generator, shape: np.ndarray) -> np.ndarray:
    """``rng.standard_gamma(shape)`` (shape: 1-D float64 array, every entry > 0), drawn run by
    run of equal consecutive shapes: one scalar-shape call per run (``out=`` its slice).

    numpy draws the elements one after another, element i by ``random_standard_gamma(shape[i])``
    on the same bit stream, whether the shape is an array or a scalar with a size: the same
    numbers (tests/test_settlement_process.py). An array-shape call checks its argument with
    Python-level numpy calls (~4 us more than a scalar-shape call); the troughs of one episode
    mostly share their age (those present at the start), so their shapes come in few runs.
    More than :data:`ARRAY_DRAW_RUNS` runs: the array call."""
    vals = shape.tolist()
    n = len(vals)
    if n == 0:
        return np.empty(0)
    if vals.count(vals[0]) == n:                 # one run (no trough appended yet)
        return rng.standard_gamma(vals[0], size=n)
    starts = [0]
    for i in range(1, n):
        if vals[i] != vals[i - 1]:
            starts.append(i)
            if len(starts) > ARRAY_DRAW_RUNS:
                return rng.standard_gamma(shape)
    starts.append(n)
    out = np.empty(n)
    sg = rng.standard_gamma
    for r in range(len(starts) - 1):
        i, j = starts[r], starts[r + 1]
        if j - i == 1:
            out[i] = sg(vals[i])
        else:
            sg(vals[i], out=out[i:j])
    return out


@jit
def _accumulate(out: np.ndarray, starts: np.ndarray, offsets: np.ndarray, values: np.ndarray, weights: np.ndarray):
    """out[starts[k] + j] += weights[k] values[offsets[k] + j] for every trough k (out zeroed first)."""
    out[:] = 0.0
    for k in range(starts.size):
        w = weights[k]
        if w == 0.0:
            continue
        s = starts[k]
        o0 = offsets[k]
        n = offsets[k + 1] - o0
        for j in range(n):
            out[s + j] += w * values[o0 + j]


@jit
def _advance(regional: np.ndarray, regional_step: np.ndarray, local: np.ndarray,
             starts: np.ndarray, offsets: np.ndarray, values: np.ndarray, weights: np.ndarray):
    """regional += regional_step (numpy's in-place add), then local = sum_k weights[k] phi_k
    (:func:`_accumulate`): the month's regional drift and the troughs' sum, in one call."""
    for i in range(regional.shape[0]):
        regional[i] += regional_step[i]
    _accumulate(local, starts, offsets, values, weights)


@jit
def _grow_troughs(depth: np.ndarray, m: np.ndarray, x: np.ndarray, scale: np.ndarray,
                  age: np.ndarray, dt: float, index: np.ndarray):
    """depth += m (x scale), age += dt, index += 1 (if given): one month of the troughs."""
    for k in range(depth.shape[0]):
        depth[k] += m[k] * (x[k] * scale[k])
        age[k] += dt
    for k in range(index.shape[0]):
        index[k] += 1


_SHAPE_TABLES: dict[tuple[float, float, float, float], tuple[np.ndarray, np.ndarray]] = {}


def _shape_table(b: float, t0: float, eta10: float, g10: float, need: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(ages, d): ages[k] = the k-fold sum 0 + dt + ... (dt = MONTH_YEARS), the age of a trough
    after k months, and d[k] = max(eta10 (g(ages[k + 1]) - g(ages[k])) / g10, 1e-300), g =
    :func:`power_law`: the step's arithmetic on the table (kept per process; grown so that
    d has more than ``need`` entries)."""
    key = (b, t0, eta10, g10)
    tab = _SHAPE_TABLES.get(key)
    if tab is None or tab[1].size <= need:
        n = max(2 * need, 1500)
        ages = np.empty(n + 2)
        a = 0.0
        for k in range(n + 2):
            ages[k] = a
            a += MONTH_YEARS
        g = power_law(ages, b, t0)
        d = np.maximum(eta10 * (g[1:] - g[:-1]) / g10, 1e-300)
        tab = _SHAPE_TABLES[key] = (ages, d)
    return tab


def trough_shape(x_m: np.ndarray, centre_m: float | np.ndarray, wavelength_m: float | np.ndarray,
                 shape: str) -> np.ndarray:
    """Unit-depth trough on x: cosine 1/2 (1 + cos(2 pi (x - c) / s)) for |x - c| < s/2, or a
    Gaussian exp(-(x - c)^2 / (2 sigma^2)) with sigma = s/4 cut at 3 sigma (zero elsewhere).
    ``centre_m`` and ``wavelength_m`` may be arrays of x's shape (one trough per point)."""
    u = x_m - centre_m
    if shape == "cosine":
        return np.where(np.abs(u) < 0.5 * wavelength_m,
                        0.5 * (1.0 + np.cos(2.0 * math.pi * u / wavelength_m)), 0.0)
    sigma = 0.25 * wavelength_m
    return np.where(np.abs(u) < 3.0 * sigma, np.exp(-0.5 * (u / sigma) ** 2), 0.0)


def regular_mean_depth_10y_m(scenario: Scenario) -> float:
    """mu_r (m), the regular troughs' mean 10-year depth. ``troughs.mean_depth_10y_m`` is the mean
    over all the troughs a line starts with, hotspots included (a hotspot's mean is F mu_r), so

        mu_r = mean_depth_10y (n_r + n_h) / (n_r + n_h E[F]),

    n_r = troughs.per_km and n_h = 1000 / hotspots.spacing_m the expected counts per km and
    E[F] = (factor_min + factor_max) / 2 the mean of the uniform hotspot factor."""
    tr, hs = scenario.troughs, scenario.hotspots
    n_h = 1000.0 / hs.spacing_m
    f = 0.5 * (hs.factor_min + hs.factor_max)
    return tr.mean_depth_10y_m * (tr.per_km + n_h) / (tr.per_km + n_h * f)


def power_law(t_years: np.ndarray | float, b: float, t0_years: float) -> np.ndarray:
    """g(t) = (t + t0)^b - t0^b."""
    return np.power(np.asarray(t_years, float) + t0_years, b) - t0_years ** b


@dataclass
class TroughState:
    """The troughs of one line as plain arrays (one entry per trough)."""

    centre_m: np.ndarray
    wavelength_m: np.ndarray
    mu10_m: np.ndarray          # E[D(10 yr)] of the trough's own gamma process
    age_years: np.ndarray
    depth_m: np.ndarray
    multiplier: np.ndarray      # growth-rate factor (grouting, events)
    hotspot: np.ndarray         # bool
    starts: np.ndarray          # first grid index of the shape
    offsets: np.ndarray         # shape k is values[offsets[k]:offsets[k+1]]
    values: np.ndarray

    @property
    def n(self) -> int:
        return int(self.centre_m.size)


class SettlementProcess:
    """Regional drift, gamma-process troughs, hotspots and events on the grid ``x_m`` (m).

    Troughs are centred on ``[0, line_length_m]``; the grid may reach beyond it (the lead-in of
    the first section's window). Depths are positive downward.
    """

    def __init__(self, scenario: Scenario, x_m: np.ndarray, line_length_m: float,
                 rng: np.random.Generator) -> None:
        self.sc = scenario
        self.x_m = np.asarray(x_m, float)
        self.dx_m = float(self.x_m[1] - self.x_m[0])
        self.line_length_m = float(line_length_m)
        self.rng = rng
        rg = scenario.regional
        phase = rng.uniform(0.0, 2.0 * math.pi)
        self.regional_rate_m_per_year = rg.rate_m_per_year * (
            1.0 + rg.spatial_variation * np.sin(2.0 * math.pi * self.x_m / rg.variation_wavelength_m + phase))
        self.regional_m = np.zeros_like(self.x_m)
        self.local_m = np.zeros_like(self.x_m)
        self.months = 0
        self.events: list[dict] = []
        tr, hs = scenario.troughs, scenario.hotspots
        km = self.line_length_m / 1000.0
        n_reg = int(rng.poisson(tr.per_km * km))
        n_hot = int(rng.poisson(self.line_length_m / hs.spacing_m))
        centre = rng.uniform(0.0, self.line_length_m, n_reg + n_hot)
        wave = rng.uniform(tr.wavelength_min_m, tr.wavelength_max_m, n_reg + n_hot)
        # regular troughs: mu_r x lognormal; hotspots: mu_r x factor (no lognormal on top)
        mu = np.full(n_reg + n_hot, self.regular_mean_10y_m)
        mu[:n_reg] = self._draw_mu(n_reg)
        factor = np.ones(n_reg + n_hot)
        factor[n_reg:] = rng.uniform(hs.factor_min, hs.factor_max, n_hot)
        hot = np.zeros(n_reg + n_hot, bool)
        hot[n_reg:] = True
        self.troughs = self._make(centre, wave, mu * factor, np.zeros(n_reg + n_hot), hot)
        # the gamma process's constants
        self._eta10 = 1.0 / tr.cv_10y ** 2
        self._g10 = float(power_law(10.0, tr.exponent_b, tr.age_t0_years))

    # ------------------------------------------------------------------ troughs
    @property
    def regular_mean_10y_m(self) -> float:
        """mu_r (m), the regular troughs' mean 10-year depth (:func:`regular_mean_depth_10y_m`)."""
        return regular_mean_depth_10y_m(self.sc)

    def _draw_mu(self, n: int) -> np.ndarray:
        """mu_r exp(sigma Z - sigma^2 / 2), Z ~ N(0, 1): the 10-year means of n regular troughs."""
        tr = self.sc.troughs
        s = tr.depth_log_sigma
        return self.regular_mean_10y_m * np.exp(s * self.rng.standard_normal(n) - 0.5 * s * s)

    def _shape(self, centre: float, wave: float) -> tuple[int, np.ndarray]:
        """(first grid index, unit shape) of one trough on the grid."""
        i0, i1 = self._extent(centre, wave)
        return i0, trough_shape(self.x_m[i0:i1], centre, wave, self.sc.troughs.shape)

    def _extent(self, centre: float, wave: float) -> tuple[int, int]:
        """Grid indices [i0, i1) of a trough's shape (:meth:`_shape`)."""
        half = 0.5 * wave if self.sc.troughs.shape == "cosine" else 0.75 * wave
        i0 = max(0, int(math.floor((centre - half - self.x_m[0]) / self.dx_m)))
        i1 = min(self.x_m.size, int(math.ceil((centre + half - self.x_m[0]) / self.dx_m)) + 1)
        return i0, i1

    def _shapes(self, centre: np.ndarray, wave: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(starts, offsets, values) of the troughs' unit shapes: shape k is
        values[offsets[k]:offsets[k + 1]] on grid points starts[k].., :meth:`_shape` of each
        trough (:func:`trough_shape`, its element-wise arithmetic on all troughs' points at
        once: the same numbers)."""
        ext = [self._extent(c, w) for c, w in zip(centre.tolist(), wave.tolist())]
        starts = np.array([e[0] for e in ext], np.int64)
        sizes = np.array([max(0, e[1] - e[0]) for e in ext], np.int64)
        offsets = np.zeros(len(ext) + 1, np.int64)
        np.cumsum(sizes, out=offsets[1:])
        if offsets[-1] == 0:
            return starts, offsets, np.zeros(0)
        # point j of shape k: grid index starts[k] + j, with that trough's centre and wavelength
        k = np.repeat(np.arange(len(ext)), sizes)
        index = starts[k] + (np.arange(offsets[-1]) - offsets[k])
        return starts, offsets, trough_shape(self.x_m[index], centre[k], wave[k],
                                             self.sc.troughs.shape)

    def _make(self, centre: list | np.ndarray, wave: list | np.ndarray, mu: list | np.ndarray,
              depth: list | np.ndarray, hot: list | np.ndarray) -> TroughState:
        centre, wave = np.asarray(centre, float), np.asarray(wave, float)
        starts, offsets, values = self._shapes(centre, wave)
        return TroughState(
            centre_m=centre, wavelength_m=wave,
            mu10_m=np.asarray(mu, float), age_years=np.zeros(len(centre)),
            depth_m=np.asarray(depth, float), multiplier=np.ones(len(centre)),
            hotspot=np.asarray(hot, bool), starts=starts, offsets=offsets, values=values)

    def _append(self, centre: float, wave: float, mu: float, depth: float) -> None:
        t = self.troughs
        new = self._make([centre], [wave], [mu], [depth], [False])
        self.troughs = TroughState(
            centre_m=np.append(t.centre_m, centre), wavelength_m=np.append(t.wavelength_m, wave),
            mu10_m=np.append(t.mu10_m, mu), age_years=np.append(t.age_years, 0.0),
            depth_m=np.append(t.depth_m, depth), multiplier=np.append(t.multiplier, 1.0),
            hotspot=np.append(t.hotspot, False), starts=np.append(t.starts, new.starts),
            offsets=np.append(t.offsets, t.offsets[-1] + new.offsets[1:]),
            values=np.concatenate((t.values, new.values)))

    def troughs_in(self, lo_m: float, hi_m: float) -> np.ndarray:
        """Indices of the troughs centred in [lo, hi)."""
        c = self.troughs.centre_m
        return ((c >= lo_m) & (c < hi_m)).nonzero()[0]

    # ------------------------------------------------------------------ time
    def step(self, rate_factor: np.ndarray | None = None) -> None:
        """Advance one month. ``rate_factor`` (per trough, optional) multiplies this month's
        increments (the feedback of track roughness and speed)."""
        tr, ev = self.sc.troughs, self.sc.events
        t = self.troughs
        c = self.__dict__.get("_cache")
        if c is None:       # per-episode constants (also after unpickling an older state)
            c = self._cache = {
                "regional_step": self.regional_rate_m_per_year * MONTH_YEARS,
                "event_lam": ev.rate_per_km_year * self.line_length_m / 1000.0 * MONTH_YEARS,
                "mu": None, "scale": None, "age": None, "index": None}
        if t.n:
            d_eta, idx = self._shape_increments(c, t)
            if c["mu"] is not t.mu10_m:
                c["mu"], c["scale"] = t.mu10_m, t.mu10_m * tr.cv_10y ** 2
            # = rng.gamma(d_eta, scale): numpy draws scale x standard_gamma(shape), the same
            # numbers from the same stream (:func:`standard_gamma_runs`)
            x = standard_gamma_runs(self.rng, d_eta)
            m = t.multiplier if rate_factor is None else t.multiplier * rate_factor
            # depth += m (x scale), age += MONTH_YEARS (and its table index + 1)
            _grow_troughs(t.depth_m, m, x, c["scale"], t.age_years, MONTH_YEARS,
                          idx if idx is not None else np.zeros(0, np.int64))
            c["age"], c["index"] = t.age_years, idx
        n_ev = int(self.rng.poisson(c["event_lam"]))
        for _ in range(n_ev):
            self._event()
        self.months += 1
        # R += r dt (nothing above reads R), then the troughs' sum (:meth:`_update_local`)
        t = self.troughs
        _advance(self.regional_m, c["regional_step"], self.local_m, t.starts, t.offsets, t.values,
                 t.depth_m)

    def _shape_increments(self, c: dict, t: TroughState) -> tuple[np.ndarray, np.ndarray | None]:
        """(d_eta, age index): this month's gamma shape increments of every trough,
        max(eta10 (g(age + dt) - g(age)) / g10, 1e-300).

        A trough's age is always the k-fold sum 0 + dt + dt + ... (it starts at 0 and ages by
        MONTH_YEARS), so g(age) = G[k] of a table computed once (:func:`_shape_table`, the same
        numpy arithmetic: np.power gives the same value at any array position); the index k is
        kept while the age array is the one it was derived for, and found again (and checked
        to be exactly on the table) when the array changes (an event appends a trough). Ages
        off the table (set from outside) are computed directly."""
        tr = self.sc.troughs
        idx = c["index"] if c["age"] is t.age_years else None
        if idx is None or idx.size != t.n:
            ages, _d = _shape_table(tr.exponent_b, tr.age_t0_years, self._eta10, self._g10, 0)
            idx = np.searchsorted(ages, t.age_years)
            if not (idx.size and idx.max() < ages.size - 1
                    and np.array_equal(ages[idx], t.age_years)):
                c["top"] = None
                g0 = power_law(t.age_years, tr.exponent_b, tr.age_t0_years)
                g1 = power_law(t.age_years + MONTH_YEARS, tr.exponent_b, tr.age_t0_years)
                return np.maximum(self._eta10 * (g1 - g0) / self._g10, 1e-300), None
            c["top"] = int(idx.max())
        else:
            c["top"] += 1          # every index grew by one last month
        d = c.get("d")
        if d is None or d.size <= c["top"]:
            _ages, d = _shape_table(tr.exponent_b, tr.age_t0_years, self._eta10, self._g10,
                                    c["top"] + 1)
            c["d"] = d
        return d[idx], idx

    def _event(self) -> None:
        ev, tr = self.sc.events, self.sc.troughs
        where = float(self.rng.uniform(0.0, self.line_length_m))
        depth = float(ev.depth_median_m * math.exp(ev.depth_log_sigma * self.rng.standard_normal()))
        new = self.troughs.n == 0 or self.rng.uniform() < ev.new_trough_probability
        if new:
            wave = float(self.rng.uniform(tr.wavelength_min_m, tr.wavelength_max_m))
            self._append(where, wave, float(self._draw_mu(1)[0]), depth)
            kind, k = "new_trough", self.troughs.n - 1
        else:
            k = int(np.argmin(np.abs(self.troughs.centre_m - where)))
            self.troughs.depth_m[k] += depth
            self.troughs.multiplier[k] *= ev.speedup_factor
            kind = "speedup"
        self.events.append({"month": self.months + 1, "kind": kind, "trough": k,
                            "x_m": float(self.troughs.centre_m[k]), "depth_m": depth})

    def _update_local(self) -> None:
        t = self.troughs
        _accumulate(self.local_m, t.starts, t.offsets, t.values, t.depth_m)

    def settlement_m(self) -> np.ndarray:
        """R + sum_k D_k phi_k on the grid (m, downward), before grouting uplift."""
        return self.regional_m + self.local_m
