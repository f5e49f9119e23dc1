"""The kernels of the faster environment step against their reference formulations.

* :func:`solver.fast._reduce_common` (vectorised passes, first maximum by integer keys)
  against the formulation it replaced (kept here: :func:`_reduce_common_reference`, scalar
  loops and :func:`solver.fast._max_first`), to the bit, and against a plain numpy
  re-statement to float rounding;
* :func:`solver.fast._first_max` / :func:`solver.fast._argmax_bits` against
  :func:`solver.fast._max_first` and ``np.argmax`` (ties, signed zeros, infinities);
* :func:`tunnelgym.works.grout_apply` against :func:`~tunnelgym.works.grout_section`, numpy's
  in-place add and product and :func:`~tunnelgym.works.cells_touched_fast`;
* :func:`tunnelgym.works.draw_campaign` against numpy's ``normal`` / ``uniform`` draws;
* :meth:`solver.fast.LineEvaluator.peaks_line` against ``evaluate_line``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from solver import fast as F
from solver.config import jit_fast
from tunnelgym.scenario import load_scenario
from tunnelgym.works import cells_touched_fast, draw_campaign, draw_campaign_reference, grout_apply, grout_section


@jit_fast
def _reduce_common_reference(yF: np.ndarray, lev: np.ndarray, rows: np.ndarray, yb: np.ndarray,
                             src: np.ndarray, ratio: np.ndarray, j0: int, P0: np.ndarray,
                             Q0: np.ndarray, n_wheel: int, min_load: float,
                             centre: bool, scale: float, t: np.ndarray,
                             q: np.ndarray, acc_f: np.ndarray, acc_c: np.ndarray,
                             unload: np.ndarray, qp: np.ndarray):
    """The formulation of :func:`solver.fast._reduce_common` before the vectorised passes."""
    nj = t.shape[0]
    ml32 = np.float32(min_load)
    for i in range(rows.shape[0]):
        r = rows[i]
        l = lev[r]
        for o in range(2):
            if o == 1 and not centre:
                acc_c[r] = np.nan
                continue
            c = ratio[l, o]
            m = src[l, o]
            c32 = np.float32(c)
            for j in range(nj):
                t[j] = abs(yF[l, r, o, j] + c32 * yb[i, m, j0 + j])
            _b, k = F._max_first(t, nj)
            v = abs(F._hist(yF, l, r, o, yb, i, m, j0, c, k))
            if 0 < k < nj - 1:
                v = F._vertex(abs(F._hist(yF, l, r, o, yb, i, m, j0, c, k - 1)), v,
                              abs(F._hist(yF, l, r, o, yb, i, m, j0, c, k + 1)))
            if o == 0:
                acc_f[r] = v * scale
            else:
                acc_c[r] = v * scale
        best_u = -1e300
        best_q = 0.0
        for w in range(n_wheel):
            op = 2 + w
            oq = 2 + n_wheel + w
            cp = ratio[l, op]
            mp = src[l, op]
            cq = ratio[l, oq]
            mq = src[l, oq]
            su = -1.0 / P0[w]
            p0 = P0[w]
            q0 = Q0[w]
            cp32 = np.float32(cp)
            cq32 = np.float32(cq)
            su32 = np.float32(su)
            p032 = np.float32(p0)
            q032 = np.float32(q0)
            for j in range(nj):
                dp = yF[l, r, op, j] + cp32 * yb[i, mp, j0 + j]
                dq = yF[l, r, oq, j] + cq32 * yb[i, mq, j0 + j]
                t[j] = su32 * dp
                q[j] = abs(q032 + dq) / max(p032 + dp, ml32)
            _b, k = F._max_first(t, nj)
            u = su * F._hist(yF, l, r, op, yb, i, mp, j0, cp, k)
            if 0 < k < nj - 1:
                u = F._vertex(su * F._hist(yF, l, r, op, yb, i, mp, j0, cp, k - 1), u,
                              su * F._hist(yF, l, r, op, yb, i, mp, j0, cp, k + 1))
            if u > best_u:
                best_u = u
            _b, k = F._max_first(q, nj)
            v = F._qp_at(yF, l, r, op, oq, yb, i, mp, mq, j0, cp, cq, p0, q0, min_load, k)
            if 0 < k < nj - 1:
                v = F._vertex(F._qp_at(yF, l, r, op, oq, yb, i, mp, mq, j0, cp, cq, p0, q0,
                                       min_load, k - 1), v,
                              F._qp_at(yF, l, r, op, oq, yb, i, mp, mq, j0, cp, cq, p0, q0,
                                       min_load, k + 1))
            if v > best_q:
                best_q = v
        unload[r] = best_u
        qp[r] = best_q


def _vertex_np(y0: float, y1: float, y2: float) -> float:
    den = y0 - 2.0 * y1 + y2
    return y1 if den >= 0.0 else y1 - 0.125 * (y0 - y2) * (y0 - y2) / den


def _reduce_numpy(yF: np.ndarray, lev: np.ndarray, rows: np.ndarray, yb: np.ndarray,
                  src: np.ndarray, ratio: np.ndarray, j0: int, P0: np.ndarray, Q0: np.ndarray,
                  n_wheel: int, min_load: float, centre: bool, scale: float,
                  nj: int):
    """A plain numpy re-statement of the peaks (float64 histories, first maximum by argmax)."""
    ns = yF.shape[1]
    out = np.full((4, ns), np.nan)

    def hist(l: int, r: int, i: int, o: int):
        return (yF[l, r, o].astype(float)
                + ratio[l, o] * yb[i, src[l, o], j0:j0 + nj].astype(float))

    def peak(h: np.ndarray):
        k = int(np.argmax(h))
        return h[k] if not 0 < k < nj - 1 else _vertex_np(h[k - 1], h[k], h[k + 1])

    for i, r in enumerate(rows):
        l = lev[r]
        out[0, r] = peak(np.abs(hist(l, r, i, 0))) * scale
        if centre:
            out[1, r] = peak(np.abs(hist(l, r, i, 1))) * scale
        u, qmax = -1e300, 0.0
        for w in range(n_wheel):
            dp, dq = hist(l, r, i, 2 + w), hist(l, r, i, 2 + n_wheel + w)
            u = max(u, peak(-dp / P0[w]))
            qmax = max(qmax, peak(np.abs(Q0[w] + dq) / np.maximum(P0[w] + dp, min_load)))
        out[2, r], out[3, r] = u, qmax
    return out


def _random_case(rng: np.random.Generator, ns: int = 5, L: int = 3, n_wheel: int = 8,
                 nj: int = 73, j0: int = 11, nb: int = 5, ties: bool = False) -> dict:
    n_ch = 2 + 2 * n_wheel
    yF = rng.standard_normal((L, ns, n_ch, nj)).astype(np.float32)
    yF[:, :, 2:] *= 3000.0
    yb = rng.standard_normal((ns, nb, j0 + nj + 7)).astype(np.float32)
    yb[:, 1:] *= 2000.0
    if ties:        # coarse values: many equal maxima
        yF = np.round(yF / 500.0).astype(np.float32) * 500.0
        yb = np.round(yb / 500.0).astype(np.float32) * 500.0
    src = rng.integers(0, nb, (L, n_ch)).astype(np.int64)
    ratio = rng.uniform(-1.5, 1.5, (L, n_ch))
    P0 = rng.uniform(6e4, 9e4, n_wheel)
    Q0 = rng.uniform(-5e3, 5e3, n_wheel)
    lev = rng.integers(0, L, ns).astype(np.int64)
    rows = np.sort(rng.choice(ns, size=int(rng.integers(1, ns + 1)), replace=False)).astype(np.int64)
    return dict(yF=yF, lev=lev, rows=rows, yb=yb[:rows.size], src=src, ratio=ratio, j0=j0,
                P0=P0, Q0=Q0, n_wheel=n_wheel, min_load=1000.0, centre=bool(rng.integers(2)),
                scale=float(rng.uniform(0.5, 2.0)), nj=nj)


def _run(fn: Callable[..., Any], c: dict) -> np.ndarray:
    out = np.full((4, c["yF"].shape[1]), -7.0)
    t, q = np.zeros(c["nj"], np.float32), np.zeros(c["nj"], np.float32)
    fn(c["yF"], c["lev"], c["rows"], c["yb"], c["src"], c["ratio"], c["j0"], c["P0"], c["Q0"],
       c["n_wheel"], c["min_load"], c["centre"], c["scale"], t, q, *out)
    return out


@pytest.mark.parametrize("seed", range(12))
def test_reduce_common_is_the_reference_formulation(seed: int):
    rng = np.random.default_rng(seed)
    c = _random_case(rng, ties=seed % 3 == 0, nj=int(rng.integers(3, 260)))
    new, ref = _run(F._reduce_common, c), _run(_reduce_common_reference, c)
    np.testing.assert_array_equal(new, ref)        # bit for bit, NaN where NaN
    assert np.all(new[:, np.setdiff1d(np.arange(new.shape[1]), c["rows"])] == -7.0)


@pytest.mark.parametrize("seed", range(6))
def test_reduce_common_matches_a_numpy_restatement(seed: int):
    rng = np.random.default_rng(100 + seed)
    c = _random_case(rng, nj=int(rng.integers(3, 260)))
    new = _run(F._reduce_common, c)
    ref = _reduce_numpy(c["yF"], c["lev"], c["rows"], c["yb"], c["src"], c["ratio"], c["j0"],
                        c["P0"], c["Q0"], c["n_wheel"], c["min_load"], c["centre"], c["scale"],
                        c["nj"])
    rows = c["rows"]
    # float32 search against float64 search: the same sample up to near-ties, so 1e-5
    np.testing.assert_allclose(new[:, rows], ref[:, rows], rtol=1e-5, atol=1e-9)


def _special_arrays(rng: np.random.Generator):
    for trial in range(3000):
        n = int(rng.integers(1, 300))
        t = rng.standard_normal(n).astype(np.float32)
        kind = trial % 8
        if kind == 1:
            t = np.round(t, 1).astype(np.float32)           # ties
        elif kind == 2:
            t[:] = 0.0
            t[rng.random(n) < 0.5] = -0.0                    # +0 and -0 only
        elif kind == 3:
            t = -np.abs(t)                                   # all negative
        elif kind == 4:
            t = (t * np.float32(1e-40)).astype(np.float32)   # subnormal
        elif kind == 5:
            t[rng.random(n) < 0.1] = np.inf
        elif kind == 6:
            t[:] = -np.inf
        elif kind == 7:
            t = np.full(n, np.float32(rng.standard_normal()))  # all equal
        yield t


def test_first_max_is_max_first_and_argmax():
    rng = np.random.default_rng(5)
    for t in _special_arrays(rng):
        k = F._first_max(t, t.size)
        assert k == F._max_first(t, t.size)[1]
        assert k == int(np.argmax(t))


def test_first_max_falls_back_on_nan():
    t = np.array([1.0, np.nan, 3.0, 2.0, 3.0], np.float32)
    assert F._argmax_bits(t.view(np.int32)) == -1
    assert F._first_max(t, t.size) == F._max_first(t, t.size)[1]


@pytest.mark.parametrize("seed", range(8))
def test_grout_apply_is_grout_section_and_numpy(seed: int):
    rng = np.random.default_rng(seed)
    n = 600
    x = (np.arange(n) - 60) * 0.5
    regional = rng.uniform(0.0, 0.01, n)
    settlement = regional + np.clip(rng.normal(0.01, 0.02, n), 0.0, None) * (rng.random(n) < 0.8)
    uplift0 = rng.uniform(0.0, 0.002, n)
    i0 = int(rng.integers(0, 400))
    i1 = i0 + 200
    taper = int(rng.integers(0, 60))
    u, f, n_loss, r = 0.01 * rng.random(), 0.3 * rng.random(), int(rng.integers(1, 4)), rng.random()
    centre = rng.uniform(-30.0, 300.0, 25)
    mult0 = rng.uniform(0.5, 2.0, 25)
    x_lo, x_hi = float(x[i0]), float(x[min(i1, n - 1)])

    up, mult = uplift0.copy(), mult0.copy()
    lo, lift, loss, top, cells = grout_apply(settlement, regional, up, i0, i1, u, taper,
                                             f / n_loss, 20, 0.001, centre, x_lo, x_hi, r, mult)

    lo_r, lift_r, top_r = grout_section(settlement, regional, i0, i1, u, taper)
    up_r = uplift0.copy()
    up_r[lo_r:lo_r + lift_r.size] += lift_r
    mult_r = mult0.copy()
    mult_r[((centre >= x_lo) & (centre < x_hi)).nonzero()[0]] *= r
    assert lo == lo_r and top == top_r
    np.testing.assert_array_equal(lift, lift_r)
    np.testing.assert_array_equal(loss, lift_r * (f / n_loss))
    np.testing.assert_array_equal(up, up_r)
    np.testing.assert_array_equal(mult, mult_r)
    assert cells == cells_touched_fast(lift_r[i0 - lo_r:i1 - lo_r], 20, 0.001)


@pytest.mark.parametrize("preset", ["default", "published", "soft_clay", "stable"])
def test_draw_campaign_is_numpys_draws(preset: str):
    spec = load_scenario(preset).works
    a, b = np.random.default_rng(11), np.random.default_rng(11)
    for _ in range(300):
        new, ref = draw_campaign(spec, a), draw_campaign_reference(spec, b)
        assert new == ref
        assert [type(v) for v in new] == [type(v) for v in ref]
    assert a.random() == b.random()       # the same position in the stream


def test_peaks_line_is_evaluate_line():
    import gymnasium as gym

    import tunnelgym  # noqa: F401

    env = gym.make("tunnelgym/TunnelMaintenanceSmall-v1")
    u = env.unwrapped
    env.reset(seed=3)
    for _ in range(5):
        env.step(env.action_space.sample())
    le = u.line_evaluator
    first, step = int(u._window_index[0, 0]), u.section_points
    for level in (u.speed_level, np.array([0, 1, 2, 3]), np.array([3, 3, 2, 2])):
        out = le.peaks_line(level, u.rail_m, first, step)
        res = le.evaluate_line(level, u.rail_m, first, step)
        np.testing.assert_array_equal(out, np.stack([res.car_body_acc_front,
                                                     res.car_body_acc_centre,
                                                     res.wheel_unloading,
                                                     res.derailment_coefficient]))
    with pytest.raises(ValueError):
        le.peaks_line(np.array([0, 9, 0, 0]), u.rail_m, first, step)


@pytest.mark.parametrize("shape", ["cosine", "gaussian"])
def test_batched_trough_shapes_are_the_per_trough_shapes(shape: str):
    from tunnelgym.settlement_process import SettlementProcess, trough_shape

    sc = load_scenario({"troughs": {"shape": shape}})
    x = (np.arange(2651) - 120) * 0.5
    for seed in range(5):
        proc = SettlementProcess(sc, x, 1200.0, np.random.default_rng(seed))
        t = proc.troughs
        for k in range(t.n):
            i0, v = proc._shape(float(t.centre_m[k]), float(t.wavelength_m[k]))
            assert t.starts[k] == i0
            np.testing.assert_array_equal(t.values[t.offsets[k]:t.offsets[k + 1]], v)
            u = x[i0:i0 + v.size]
            np.testing.assert_array_equal(v, trough_shape(u, float(t.centre_m[k]),
                                                          float(t.wavelength_m[k]), shape))
        empty_s, empty_o, empty_v = proc._shapes(np.zeros(0), np.zeros(0))
        assert empty_s.size == 0 and list(empty_o) == [0] and empty_v.size == 0


@pytest.mark.parametrize("level", ["low", "high"])
def test_band_spectrum_is_numpys_complex_exponential(level: str):
    import math

    from solver import irregularity as I

    spec = I._resolve_spectrum(level)
    rng = np.random.default_rng(1)
    for length, x0 in ((1325.0, -120.0), (225.0, -60.0), (4000.0, 0.0), (600.0, 37.5)):
        g = I._fft_grid(length, 0.5, 1.0, 80.0, x0, spec)
        phases = rng.uniform(0.0, 2.0 * math.pi, size=(4, g.W.size))
        C = np.zeros((4, g.M // 2 + 1), complex)
        I._band_spectrum(g.half_M_amp, phases, g.W_x0, g.k0, C)
        ref = np.zeros_like(C)
        ref[:, g.k0:g.k1 + 1] = g.half_M_amp * np.exp(1j * (phases + g.W_x0))
        np.testing.assert_array_equal(C, ref)


def test_shim_reserve_kernel_is_numpys_max():
    from tunnelgym.env import _reserve_kernel

    rng = np.random.default_rng(2)
    for _ in range(20):
        n, pts, first = int(rng.integers(1, 15)), int(rng.integers(1, 60)), int(rng.integers(0, 30))
        shim = rng.uniform(0.0, 0.03, first + n * pts + 25)
        shim[rng.random(shim.size) < 0.3] = 0.0
        out = np.empty(n)
        _reserve_kernel(shim, first, pts, 0.03, out)
        own = shim[first:first + n * pts].reshape(n, pts)
        np.testing.assert_array_equal(out, 0.03 - own.max(axis=1))


def test_advance_is_numpys_add_and_the_troughs_sum():
    from tunnelgym.settlement_process import _advance

    rng = np.random.default_rng(4)
    n, k = 500, 9
    regional, step = rng.uniform(0.0, 0.01, n), rng.uniform(0.0, 1e-3, n)
    sizes = rng.integers(0, 80, k)
    starts = rng.integers(0, n - 80, k).astype(np.int64)
    offsets = np.concatenate(([0], np.cumsum(sizes))).astype(np.int64)
    values = rng.uniform(0.0, 1.0, offsets[-1])
    weights = rng.uniform(0.0, 0.05, k)
    weights[2] = 0.0
    reg, local = regional.copy(), np.full(n, 7.0)
    _advance(reg, step, local, starts, offsets, values, weights)
    ref_reg = regional.copy()
    ref_reg += step
    ref_local = np.zeros(n)
    for j in range(k):
        ref_local[starts[j]:starts[j] + sizes[j]] += weights[j] * values[offsets[j]:offsets[j + 1]]
    np.testing.assert_array_equal(reg, ref_reg)
    np.testing.assert_array_equal(local, ref_local)
