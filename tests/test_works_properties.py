"""Invariants of the works (tunnelgym/works.py, ``TunnelMaintenanceEnv._do_works``), as properties.

Random settlement fields (a regional drift, random cosine troughs) and random sequences of works
(shimming and grouting of random sections, settlement growth and grouting losses between them)
must leave the shims h

* (a) within [0, H];
* (b) continuous: at every grid step |h[i+1] - h[i]| <= H / R + (the largest step the target
  t = clip(d, 0, H) has had there at any work so far) + eps;
* (c) never above the local dip d = rail map - regional level by more than eps: h <= max(d, 0)
  + eps, exactly (eps = 0) on the samples a work has just set.

The tolerance eps at a sample is C, the rail's own rise there: the falls of d between works,
summed since the start. Settlement only grows between works, so d falls only through the rail
map's negative lobes (-1.2 % of the peak tap at +-3 m): by at most lambda = 0.080 of the growth
(growth on the lobes alone), 1.4 % of the growth of a 10 m cosine trough beside the sample
(:func:`test_the_rail_map_rises_by_at_most_lambda_of_a_growth`). The shims thus lift the rail
above the regional level by no more than the settlement itself lifts it beside a growing
trough. Measured on the standard env (30 episodes of 120 months, random works, 40 and 150 mm
mean trough depth): worst h - max(d, 0) = 0.30 mm. Checked on works.py's functions composed as
the environment composes them, and on the environment itself.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from solver.params import TrackParams
from solver.rail_operator import RailDeformationOperator
from tunnelgym.env import WORKS_GROUT, WORKS_SHIM, TunnelMaintenanceEnv
from tunnelgym.works import grout_apply, rail_map_stretch, readjust_section, shim_section

from reference.works import rail_map_lobe

DX = 0.5
X = np.arange(-100.0, 500.0 + DX / 2, DX)      # 4 sections of 100 m on [0, 400), 100 m either side
N_SEC, SEC_PTS = 4, 200
FIRST = 200                                    # grid index of x = 0
H, RUNOUT, TAPER, CELL, THR = 0.030, 20, 10, 20, 5e-4   # the default scenario's, in samples
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@functools.lru_cache(maxsize=1)
def _op() -> RailDeformationOperator:
    return RailDeformationOperator(TrackParams(), DX, x0_m=float(X[0]))


def _interior(a: np.ndarray, op: RailDeformationOperator) -> np.ndarray:
    """a without the map's edge zones (half-width samples at each end of the grid)."""
    return a[op.half_width:-op.half_width]


class Checker:
    """The invariants (a)-(c) of a shim profile h on the local dip d, with what they allow: the
    target steps of the works so far and the rail's own rise at each sample since the start."""

    def __init__(self, reserve: float, runout: int, n: int) -> None:
        self.H, self.R = reserve, runout
        self.step_max = np.zeros(n - 1)      # largest |step of t| at each grid step at any work
        self.rise = np.zeros(n)              # C: the dip's falls between works, summed (m)
        self.worst_excess = 0.0              # largest h - max(d, 0) seen (m)

    def grew(self, dev_before: np.ndarray, dev_after: np.ndarray) -> None:
        """Settlement growth (no works) took the dip from dev_before to dev_after."""
        self.rise += np.maximum(dev_before - dev_after, 0.0)

    def after_works(self, h_old: np.ndarray, h: np.ndarray, dev: np.ndarray) -> None:
        t = np.clip(dev, 0.0, self.H)
        self.step_max = np.maximum(self.step_max, np.abs(np.diff(t)))
        set_now = h != h_old
        assert np.all(h[set_now] <= np.maximum(dev[set_now], 0.0)), "a work set a shim above the dip"
        self.check(h, dev)

    def check(self, h: np.ndarray, dev: np.ndarray) -> None:
        eps = self.rise + 1e-12
        assert h.min() >= 0.0 and h.max() <= self.H                                      # (a)
        steps = np.abs(np.diff(h))
        bound = self.H / self.R + self.step_max + np.maximum(eps[1:], eps[:-1])
        i = int(np.argmax(steps - bound))
        assert steps[i] <= bound[i], f"shim step {steps[i]:.3e} m > {bound[i]:.3e} m at {i}"   # (b)
        excess = h - np.maximum(dev, 0.0)
        self.worst_excess = max(self.worst_excess, float(excess.max()))
        i = int(np.argmax(excess - eps))
        assert excess[i] <= eps[i], f"shims {excess[i]:.3e} m above the dip > {eps[i]:.3e} m at {i}"  # (c)


# ---------------------------------------------------------------------- works.py's functions
troughs = st.lists(st.tuples(st.floats(-30.0, 430.0), st.floats(10.0, 80.0), st.floats(0.0, 0.08),
                             st.floats(0.0, 0.004)), min_size=1, max_size=8)
month = st.tuples(
    st.integers(0, 12),                                                        # months of growth
    st.dictionaries(st.integers(0, N_SEC - 1), st.sampled_from([WORKS_SHIM, WORKS_GROUT]),
                    max_size=3),                                                # works by section
    st.lists(st.tuples(st.floats(0.002, 0.02), st.floats(0.0, 0.6), st.integers(1, 3)),
             min_size=3, max_size=3))                                           # campaigns


@SETTINGS
@given(troughs=troughs, plan=st.lists(month, min_size=1, max_size=10),
       regional=st.tuples(st.floats(0.0, 0.02), st.floats(0.0, 0.001), st.floats(0.0, 6.3)))
def test_works_functions_keep_the_invariants(troughs, plan, regional):
    op = _op()
    c = np.array([t[0] for t in troughs])
    w = np.array([t[1] for t in troughs])
    depth = np.array([t[2] for t in troughs])
    rate = np.array([t[3] for t in troughs])
    shape = np.where(np.abs(X[None, :] - c[:, None]) < w[:, None] / 2,
                     0.5 * (1.0 + np.cos(2.0 * np.pi * (X[None, :] - c[:, None]) / w[:, None])), 0.0)
    r0, r_rate, phase = regional
    reg_rate = r_rate * (1.0 + 0.3 * np.sin(2.0 * np.pi * X / 2000.0 + phase))
    reg = r0 + 0.0 * X
    uplift, shims = np.zeros_like(X), np.zeros_like(X)
    campaigns: list[list] = []
    multiplier = np.ones(c.size)
    chk = Checker(H, RUNOUT, X.size)
    dev = op.apply(reg + depth @ shape - uplift) - reg
    for n_grow, works, draws in plan:
        for _ in range(n_grow):                 # a month: troughs deepen, regional drift, losses
            depth = depth + rate * multiplier
            reg = reg + reg_rate
            for cp in campaigns:
                if cp[2] > 0:
                    uplift[cp[0]:cp[0] + cp[1].size] -= cp[1]
                    cp[2] -= 1
        settlement = reg + depth @ shape - uplift
        rail = op.apply(settlement)
        chk.grew(dev, rail - reg)
        chk.check(shims, rail - reg)
        old = shims.copy()
        lifted = []
        for k, (s, kind) in enumerate(sorted(works.items())):
            if kind != WORKS_GROUT:
                continue
            i0 = FIRST + s * SEC_PTS
            u, f, n_loss = draws[k]
            lo, lift, loss, _top, _cells = grout_apply(
                settlement, reg, uplift, i0, i0 + SEC_PTS, u, TAPER, f / n_loss, CELL, THR, c,
                s * 100.0, (s + 1) * 100.0, 0.7, multiplier)
            settlement[lo:lo + lift.size] -= lift
            campaigns.append([lo, loss, n_loss])
            lifted.append((i0, lo, lo + lift.size))
        settlement = reg + depth @ shape - uplift
        rail = op.apply(settlement)
        for i0, lo, hi in lifted:
            a, b = lo - op.half_width, hi + op.half_width
            shims, _ = readjust_section(rail, reg, shims, a, b, a - (a - i0) % CELL, CELL, THR)
        for s, kind in sorted(works.items()):
            if kind == WORKS_SHIM:
                i0 = FIRST + s * SEC_PTS
                shims, _ = shim_section(rail, reg, shims, i0, i0 + SEC_PTS, H, RUNOUT, CELL, THR)
        dev = rail - reg
        chk.after_works(old, shims, dev)
        assert np.all(_interior(settlement - reg, op) >= -1e-12)      # grouting never over-lifts


def test_a_neighbours_run_out_is_kept_and_the_run_out_follows_the_dip():
    """Trough A across the boundary of sections 1 and 2 (deeper than H), trough B just inside
    section 2's far end, its wall beyond it; section 1 shimmed, then section 2. Section 2's
    shimming keeps what section 1 laid beyond section 2, its run-out beyond x = 300 m comes down
    with trough B's wall (never above the dip), and no grid step exceeds H / (R + 1) + the
    target's largest step."""
    op = _op()
    local = (np.where(np.abs(X - 200.0) < 40.0, 0.04 * (1.0 + np.cos(np.pi * (X - 200.0) / 40.0)), 0.0)
             + np.where(np.abs(X - 297.0) < 8.0, 0.02 * (1.0 + np.cos(np.pi * (X - 297.0) / 8.0)), 0.0))
    rail = op.apply(local)
    zero = np.zeros_like(X)
    s1, s2 = FIRST + SEC_PTS, FIRST + 2 * SEC_PTS
    h1, _ = shim_section(rail, zero, zero, s1, s2, H, RUNOUT, CELL, THR)
    h2, _ = shim_section(rail, zero, h1, s2, s2 + SEC_PTS, H, RUNOUT, CELL, THR)
    t = np.clip(rail, 0.0, H)
    np.testing.assert_array_equal(h2[s1:s2 + SEC_PTS], t[s1:s2 + SEC_PTS])   # both levelled
    assert np.all(h2[:s1] >= h1[:s1])                    # nothing section 1 laid was taken out
    assert np.all(h2 <= np.maximum(rail, 0.0))           # no shim above the dip
    assert h2[s2 + SEC_PTS + RUNOUT // 2] < 0.5 * h2[s2 + SEC_PTS - 1]   # the run-out came down
    assert np.abs(np.diff(h2)).max() <= H / (RUNOUT + 1) + np.abs(np.diff(t)).max() + 1e-15


# ---------------------------------------------------------------------- the environment
def _spy(env: TunnelMaintenanceEnv, chk: Checker) -> dict:
    """Wrap env._do_works: after the works check the post-work shims on the post-work rail map
    and keep that map's dip (the growth over the rest of the step starts from it)."""
    state = {}
    do = env._do_works

    def spied(works: np.ndarray) -> float:
        old = env.shim_m.copy()
        cost = do(works)
        state["dev"] = env.rail_settled_m - env.process.regional_m
        chk.after_works(old, env.shim_m, state["dev"])
        return cost

    env._do_works = spied
    return state


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), n_months=st.integers(24, 72),
       mean_depth=st.sampled_from([0.04, 0.15]), shim_share=st.floats(0.2, 0.8))
def test_env_works_keep_the_invariants(seed, n_months, mean_depth, shim_share):
    env = TunnelMaintenanceEnv(n_sections=4, scenario={
        "troughs": {"mean_depth_10y_m": mean_depth}, "safety": {"terminate_on_incident": False}})
    env.reset(seed=seed)
    chk = Checker(env.scenario.works.shim_reserve_m, env._runout_points, env.x_m.size)
    state = _spy(env, chk)
    rng = np.random.default_rng(seed)
    n = env.n_sections
    for _ in range(n_months):
        a = np.zeros(2 * n, np.int64)
        a[0::2] = rng.integers(0, env.n_levels, n)
        pick = rng.random(n)
        a[1::2] = np.where(pick < shim_share, WORKS_SHIM, WORKS_GROUT) * (rng.random(n) < 0.5)
        mask = env.action_masks().reshape(n, -1)[:, env.n_levels:]
        a[1::2] *= mask[np.arange(n), a[1::2]]          # masked choices left out
        state["dev"] = env.rail_settled_m - env.process.regional_m
        env.step(a)
        dev = env.rail_settled_m - env.process.regional_m
        chk.grew(state["dev"], dev)
        chk.check(env.shim_m, dev)
    assert env.works_count[:, WORKS_SHIM].sum() + env.works_count[:, WORKS_GROUT].sum() > 0


def test_the_rail_map_rises_by_at_most_lambda_of_a_growth():
    """The rail map's negative lobes: for a growth g >= 0 the dip falls (the rail rises) by at
    most lambda max g anywhere (lambda = :func:`reference.works.rail_map_lobe`, 0.080: growth
    concentrated on the lobes at +-3 m), and beside a 10 m cosine trough (the shortest) by
    1.4 % of its growth."""
    op = _op()
    lam = rail_map_lobe(op)
    assert 0.07 < lam < 0.09
    rng = np.random.default_rng(3)
    inner = slice(op.half_width, X.size - op.half_width)
    for _ in range(50):
        g = rng.random(X.size) * (rng.random(X.size) < rng.random())
        assert -op.apply(g)[inner].min() <= lam * g.max() + 1e-12
    k = np.array([max(-v, 0.0) for v in op.kernels[0]])          # the worst case, one phase
    g = np.zeros(X.size)
    g[600 - op.half_width:600 + op.half_width + 1] = (k > 0)[::-1]
    assert -op.apply(g)[600] > 0.9 * lam
    trough = np.where(np.abs(X - 200.0) < 5.0, 0.5 * (1.0 + np.cos(2.0 * np.pi * (X - 200.0) / 10.0)), 0.0)
    assert -op.apply(trough).min() == pytest.approx(0.014, abs=0.001)


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), lo=st.integers(0, X.size - 1), length=st.integers(1, 800))
def test_the_rail_map_of_a_stretch_is_the_whole_lines(seed, lo, length):
    """rail_map_stretch (the rail map after a grouting, over the lifted stretch only) gives the
    whole line's numbers there, to the bit, and writes nothing else (the grid's ends included)."""
    op = _op()
    rng = np.random.default_rng(seed)
    z = rng.normal(0.0, 0.01, X.size) * (rng.random(X.size) < rng.random())
    hi = min(X.size, lo + length)
    out = np.full(X.size, np.nan)
    rail_map_stretch(z, op.kernel_args, lo, hi, out)
    np.testing.assert_array_equal(out[lo:hi], op.apply(z)[lo:hi])
    assert np.isnan(out[:lo]).all() and np.isnan(out[hi:]).all()
