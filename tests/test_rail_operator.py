"""The precomputed polyphase rail operator (solver.rail_operator) against the exact
rail-on-fasteners solver (solver.rail_deformation.rail_profile_from_settlement), closed forms
(uniform settlement, a long cosine through the smeared-stack transfer function), batching, the
compiled kernel against the same code interpreted, and every ValueError path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver.params import TrackParams
from solver.rail_deformation import rail_profile_from_settlement
from solver.rail_operator import RailDeformationOperator, _polyphase_apply, grid_period

#: Measured: interior <= 7e-11 of max|z| on grids up to 100 m (the solver's own rounding);
#: ends (the first/last L samples, where the finite rail's simply supported ends, 9.6 m beyond
#: the grid, and the zero settlement beyond the grid enter) <= 2e-10.
INTERIOR_TOL = 1e-9
ENDS_TOL = 1e-9


@pytest.fixture(scope="module")
def op() -> RailDeformationOperator:
    return RailDeformationOperator(TrackParams(), 0.5)


@pytest.fixture(scope="module")
def op_shifted() -> RailDeformationOperator:
    # a grid starting off the fasteners, fasteners not at the origin either
    return RailDeformationOperator(TrackParams(), 0.5, x0_m=3.7, fastener_offset_m=0.25)


def _profiles(x: np.ndarray, seed: int = 0) -> dict[str, np.ndarray]:
    """Smooth and rough settlement profiles (m) on the grid x."""
    rng = np.random.default_rng(seed)
    c = 0.5 * (x[0] + x[-1]) + 0.13
    out = {}
    for s in (5.0, 10.0, 20.0, 40.0, 80.0):
        u = x - c
        out[f"cosine {s:g} m"] = np.where(np.abs(u) < s / 2, 0.05 * (1 + np.cos(2 * np.pi * u / s)) / 2, 0.0)
    out["gaussian"] = 0.03 * np.exp(-0.5 * ((x - c) / 7.0) ** 2)
    out["random walk"] = np.cumsum(rng.normal(scale=1e-3, size=x.size))
    out["white noise"] = rng.normal(scale=1e-3, size=x.size)
    out["step"] = np.where(x > c, 0.02, 0.0)
    return out


def _errors(op: RailDeformationOperator, n: int, seed: int = 0) -> tuple[float, float]:
    """max over the profiles of |op - solver| / max|z| in the interior and within L of the ends."""
    x = op.grid(n)
    half = op.half_width
    e_int, e_end = 0.0, 0.0
    for z in _profiles(x, seed).values():
        ref = rail_profile_from_settlement(x, z, **op.reference_kwargs).rail_z_m
        e = np.abs(op.apply(z) - ref) / np.abs(z).max()
        e_end = max(e_end, float(e[:half].max()), float(e[-half:].max()))
        if n > 2 * half:
            e_int = max(e_int, float(e[half:-half].max()))
    return e_int, e_end


# --------------------------------------------------------------------------- period, kernels
def test_period_and_kernel_length(op):
    assert grid_period(0.5, 0.6) == 6
    assert grid_period(0.6, 0.6) == 1
    assert grid_period(0.25, 0.6) == 12
    assert grid_period(0.7, 0.6) == 6  # 4.2 m = 7 fasteners
    assert grid_period(1.2, 0.6) == 1
    assert op.period == 6
    # cut where the envelope falls below 1e-12 of the peak: 26.5 m each side for the defaults
    assert op.half_width == 53 and op.kernel_length == 107
    assert op.kernels.shape == (6, 107)
    k = np.abs(op.kernels)
    peak = k.max()
    assert 0.2 < peak < 0.25
    # the outer taps are at the solver's rounding (~2e-11 of the peak), the cut well past 1e-9
    assert k[:, :3].max() < 1e-10 * peak and k[:, -3:].max() < 1e-10 * peak
    assert k[:, 53 - 35 : 53 + 36].max(axis=0).min() > 1e-9 * peak
    assert op.truncated_tail < 1e-10
    assert not op.kernels.flags.writeable


def test_kernels_mirror_symmetric(op):
    """x0 = fastener_offset = 0: phase r sits at r dx mod l_f, its mirror at the phase p - r, so
    K_{p-r}[d] = K_r[-d] (a check of the kernels' phase bookkeeping)."""
    k = op.kernels
    p = op.period
    for r in range(p):
        np.testing.assert_allclose(k[(p - r) % p], k[r][::-1], rtol=0, atol=1e-11)


# --------------------------------------------------------------------------- the exact solver
@pytest.mark.parametrize("n", [41, 120, 200])
def test_agrees_with_solver(op, n):
    e_int, e_end = _errors(op, n)
    assert e_end <= ENDS_TOL, e_end
    assert e_int <= INTERIOR_TOL, e_int


def test_agrees_with_solver_off_fastener_grid(op_shifted):
    """x0 and the fastener offset both non-zero: the phase convention of the grid."""
    e_int, e_end = _errors(op_shifted, 200, seed=3)
    assert e_end <= ENDS_TOL and e_int <= INTERIOR_TOL, (e_int, e_end)
    # the wrong phase (an operator for fasteners on the grid) is visibly different
    wrong = RailDeformationOperator(TrackParams(), 0.5, x0_m=3.7, fastener_offset_m=0.0)
    x = op_shifted.grid(200)
    z = _profiles(x)["cosine 5 m"]
    ref = rail_profile_from_settlement(x, z, **op_shifted.reference_kwargs).rail_z_m
    assert np.abs(wrong.apply(z) - ref).max() > 1e3 * INTERIOR_TOL * np.abs(z).max()


def test_other_grid_spacing():
    """dx = 0.6 m: one phase (p = 1), a plain convolution."""
    op6 = RailDeformationOperator(TrackParams(), 0.6, fastener_offset_m=0.1)
    assert op6.period == 1
    e_int, e_end = _errors(op6, 170)
    assert e_end <= ENDS_TOL and e_int <= INTERIOR_TOL, (e_int, e_end)


@pytest.mark.parametrize(
    "track, period",
    [
        (TrackParams(fastener_kz_N_m=20e6, layer_k_N_m2=3e8), 6),  # soft: beta_min 0.77 /m, 143 taps
        (TrackParams(fastener_spacing_m=0.625, slab_thickness_m=0.4), 5),  # 2.5 m = 4 fasteners
    ],
)
def test_other_stacks(track, period):
    o = RailDeformationOperator(track, 0.5, x0_m=-12.3, fastener_offset_m=0.2)
    assert o.period == period
    e_int, e_end = _errors(o, 200, seed=7)
    assert e_end <= ENDS_TOL and e_int <= INTERIOR_TOL, (e_int, e_end)


def test_long_line_within_solver_rounding(op):
    """500 m: the solver's own rounding (it grows with the rail length, ~l^4) dominates the
    difference; measured 1.1e-8 of max|z|, while the solver with a 12 m instead of 9.6 m rail
    margin (same physics to 1e-9 at the ends) differs from itself by 1.5e-8."""
    x = op.grid(1000)
    z = np.random.default_rng(1).normal(scale=1e-3, size=x.size)
    ref = rail_profile_from_settlement(x, z, **op.reference_kwargs).rail_z_m
    ref12 = rail_profile_from_settlement(x, z, margin_m=12.0, **op.reference_kwargs).rail_z_m
    scale = np.abs(z).max()
    d_op = np.abs(op.apply(z) - ref).max() / scale
    d_self = np.abs(ref12 - ref).max() / scale
    assert d_op <= 1e-6
    assert d_op <= 10.0 * d_self + 1e-10, (d_op, d_self)


# --------------------------------------------------------------------------- closed forms
def test_uniform_settlement_is_followed(op):
    """A uniform settlement moves slab and rail rigidly: rail = z away from the ends."""
    z = np.full((2, 2000), 0.01)
    z[1] = -0.37
    r = op.apply(z)
    inner = slice(op.half_width, -op.half_width)
    np.testing.assert_allclose(r[:, inner], z[:, inner], rtol=1e-10, atol=0)


def _smeared_transfer(op: RailDeformationOperator, k: float) -> float:
    """rail / settlement for Z = cos(k x) with the fasteners smeared (k_f / l_f per m), n = 2:
    slab (E_s I_s k^4 + k_m + n k) w - n k r = k_m Z, rail (E_r I_r k^4 + k) r = k w."""
    s = op.stack
    kf = s.fastener_stiffness_N_m / s.fastener_spacing_m
    n = s.rails_per_slab
    ar = s.rail_EI_Nm2 * k**4 + kf
    aw = s.slab_EI_Nm2 * k**4 + s.mortar_modulus_N_m2 + n * kf
    return s.mortar_modulus_N_m2 * kf / (aw * ar - n * kf * kf)


def test_long_cosine_closed_form(op):
    """An 80 m cosine: the samples' linear interpolant has the amplitude sinc^2(k dx/2) at k
    (aliases at k + 2 pi j/dx are filtered away by the track, < 1e-10), the stack multiplies it
    by its smeared transfer function H(k) = 1 - 1.0e-5; measured within 2e-8 A of the product
    (the discrete fasteners), while the rail differs from z itself by 1.4e-4 A."""
    k = 2 * math.pi / 80.0
    x = op.grid(2000)
    amp = 0.01
    z = amp * np.cos(k * x)
    r = op.apply(z)
    h = k * op.dx_m / 2
    pred = z * _smeared_transfer(op, k) * (math.sin(h) / h) ** 2
    inner = slice(op.half_width, -op.half_width)
    assert np.abs(r - pred)[inner].max() <= 1e-7 * amp
    assert 1e-4 * amp < np.abs(r - z)[inner].max() < 2e-4 * amp


# --------------------------------------------------------------------------- structure, batches
def test_batch_shapes_out_and_inplace(op):
    rng = np.random.default_rng(4)
    z = rng.normal(scale=1e-3, size=(5, 301))
    z0 = z.copy()
    r = op.apply(z)
    assert r.shape == z.shape and np.array_equal(z, z0)
    for i in range(5):
        assert np.array_equal(op.apply(z[i]), r[i])  # a batch is its rows, bit for bit
    out = np.empty_like(z)
    assert op.apply(z, out=out) is out and np.array_equal(out, r)
    zz = z.copy()
    assert op.apply(zz, out=zz) is zz and np.array_equal(zz, r)  # in place
    mem = np.zeros((6, 301))
    mem[:5] = z
    assert np.array_equal(op.apply(mem[:5], out=mem[1:]), r)  # out overlapping the next rows
    assert np.array_equal(op(z.tolist()), r)  # lists, __call__
    assert np.array_equal(op.apply(np.asfortranarray(z)), r)
    assert op.apply(np.zeros((0, 10))).shape == (0, 10)
    assert np.array_equal(op.apply(np.arange(50)), op.apply(np.arange(50.0)))


def test_linear_and_periodic(op):
    rng = np.random.default_rng(5)
    z1, z2 = rng.normal(size=(2, 400))
    np.testing.assert_allclose(op.apply(2.0 * z1 - 3.0 * z2), 2.0 * op.apply(z1) - 3.0 * op.apply(z2),
                               rtol=0, atol=1e-14)
    # a shift by one period p commutes with the map (exactly: same kernels, same sums)
    p = op.period
    z = np.zeros(400)
    z[100:200] = z1[:100]
    zs = np.roll(z, p)
    assert np.array_equal(np.roll(op.apply(z), p)[p:], op.apply(zs)[p:])
    # ... a shift by one sample does not (the fasteners do not move with it)
    d = np.abs(np.roll(op.apply(z), 1) - op.apply(np.roll(z, 1))).max()
    assert d > 1e-6 * np.abs(z).max()


def test_compiled_equals_interpreted(op):
    rng = np.random.default_rng(6)
    z = rng.normal(scale=1e-3, size=(2, 37))
    args = (op._grouped, op.period, op._set_step, op.half_width)
    a, b = np.empty_like(z), np.empty_like(z)
    assert _polyphase_apply(z, *args, a) == -1
    assert _polyphase_apply.py_func(z, *args, b) == -1
    np.testing.assert_allclose(a, b, rtol=1e-15, atol=1e-18)


# --------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"dx_m": 0.0}, r"dx_m=0.0 is out of range: must be >= 0.01 and <= 5"),
        ({"dx_m": 7.0}, r"dx_m=7.0 is out of range"),
        ({"dx_m": float("nan")}, r"dx_m=nan is out of range: must be finite"),
        ({"dx_m": "a"}, r"dx_m='a' is out of range: must be a finite number"),
        ({"x0_m": float("inf")}, r"x0_m=inf is out of range: must be finite"),
        ({"fastener_offset_m": None}, r"fastener_offset_m=None is out of range"),
    ],
)
def test_constructor_errors(kwargs, match):
    kw = {"dx_m": 0.5, **kwargs}
    with pytest.raises(ValueError, match=match):
        RailDeformationOperator(TrackParams(), **kw)


def test_incommensurate_grid_raises():
    msg = r"dx_m=0.5 and fastener_spacing_m=0.6007 are not commensurate: .*p <= 240"
    with pytest.raises(ValueError, match=msg):
        grid_period(0.5, 0.6007)
    with pytest.raises(ValueError, match=msg):
        RailDeformationOperator(TrackParams(fastener_spacing_m=0.6007), 0.5)
    assert grid_period(0.5, 0.61) == 61  # 30.5 m = 50 fasteners: accepted
    with pytest.raises(TypeError, match="must be a solver.params.TrackParams"):
        RailDeformationOperator({"fastener_spacing_m": 0.6}, 0.5)


def test_apply_errors(op):
    with pytest.raises(ValueError, match=r"z has shape \(2, 3, 4\): must be \(n_x,\) or \(m, n_x\)"):
        op.apply(np.zeros((2, 3, 4)))
    with pytest.raises(ValueError, match=r"z has shape \(1,\): must have n_x >= 2"):
        op.apply(np.zeros(1))
    with pytest.raises(ValueError, match="z has dtype complex128: must be real"):
        op.apply(np.zeros(5, complex))
    z = np.zeros((3, 20))
    z[1, 7] = np.nan
    with pytest.raises(ValueError, match=r"z contains nan \(row 1\): all values must be finite"):
        op.apply(z)
    with pytest.raises(ValueError, match=r"z contains inf: all values must be finite"):
        op.apply(np.r_[np.zeros(9), np.inf])
    with pytest.raises(ValueError, match=r"out must be a writeable C-contiguous float64 array of shape \(20,\)"):
        op.apply(np.zeros(20), out=np.zeros(21))
