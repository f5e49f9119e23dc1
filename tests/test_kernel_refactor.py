"""The grouped-argument kernel reproduces the kernel it replaced, bit for bit (issue 8, items
7 and 8).

``tests/reference/legacy_kernel.py`` is a frozen copy of ``simulate_kernel`` and of its
50-argument call in ``solver.simulate._integrate`` as they stood at commit 19c8306, before the
Zhai update was written once (:func:`solver.kernel.zhai_step`) and the kernel split into jitted
helpers taking namedtuples of arrays. Every run below goes through both and must give
identical recorded histories and identical final states (same machine, same build: no
fastmath, so no reassociation). ``REFERENCE`` holds a few sums of each run computed by the old
code itself (the legacy copy, then identical to the production kernel, run once on the
development machine); they guard the frozen copy against edits and hold to 1e-10 relative
across BLAS builds (the static equilibrium uses LAPACK).
"""

from __future__ import annotations

import numpy as np
import pytest

import solver.kernel as K
from solver.excitation import build_excitation
from solver.model import build_model, track_for
from solver.params import ModelParams
from solver.simulate import _integrate, cosine_trough, prepare_run
from solver.track import BASIS_SINE

from reference.cases import SATURATION_DISTANCE_M, SATURATION_SPEED_M_S, contact_loss_and_saturation_excitation
from reference.legacy_kernel import legacy_integrate

V80, V110 = 80 / 3.6, 110 / 3.6


def _cases() -> dict[str, tuple]:
    """name -> the arguments of ``_integrate`` / ``legacy_integrate``."""
    p = ModelParams()
    m = build_model(p)
    smooth = cosine_trough(10.0, 0.01, centre_m=3.0)
    dip = cosine_trough(1.0, 0.005, centre_m=1.0)
    e_s = build_excitation(m, smooth, "german-low", 5, 0.0, 2.0)
    e_d = build_excitation(m, dip, "german-low", 5, 0.0, 2.5, rail_deformation=False)
    e_sat = contact_loss_and_saturation_excitation()
    m2 = build_model(p.replace(vehicle__n_cars=2))
    e2 = build_excitation(m2, smooth, "german-low", 5, 0.0, 2.0)
    straight, _ = track_for(p, basis=BASIS_SINE, length_m=120.0)
    return {
        "smooth_full": (m, e_s, V80, 0.0, 2.0, "full", None, 0.0),
        "dip_full": (m, e_d, V110, 0.0, 2.5, "full", None, 0.0),
        "dip_vertical": (m, e_d, V110, 0.0, 2.5, "vertical", None, 0.0),
        "dip_rigid": (m, e_d, V110, 0.0, 2.5, "rigid", None, 0.0),
        "two_cars_full": (m2, e2, V80, 0.0, 2.0, "full", None, 0.0),
        "straight_full": (m, e_s, V80, 0.0, 2.0, "full", straight, -50.0),
        "saturation_full": (m, e_sat, SATURATION_SPEED_M_S, 0.0, SATURATION_DISTANCE_M, "full",
                            None, 0.0),
    }


# Computed by the old code (tests/reference/legacy_kernel.py before any change to
# solver/kernel.py, via _summary below): sum of the lateral acceleration of car 0, sum of
# |body signals|, sum of P, P of wheel 0 left at the last record, sum of |Q|, sum of the rail
# deflection record, final car-body z, sum of |qz|, number of recorded P == 0.
REFERENCE = {
    "smooth_full": (
        10.758218747049124, 16.806599768911287, 54328795.95466745, 78318.14905829358, 2826343.8035016726,
        0.41281120923031667, 0.3071881063198818, 0.01294586025496108, 30,
    ),
    "dip_full": (
        0.4072836285850337, 13.034136432755922, 49143428.62262941, 44175.51638676978, 2562056.4772256054,
        0.37295163474315307, 0.3069621833818388, 0.01284532711380366, 65,
    ),
    "dip_vertical": (
        0.4071880283093536, 12.98965104256645, 49145547.8542061, 44660.59708705749, 0.0, 0.37295530443218233,
        0.3069621832137552, 0.01284462572266221, 65,
    ),
    "dip_rigid": (
        0.8022129181525044, 11.829228461905824, 49279284.465117075, 0.0, 2992837.1734271357, 0.0, 0.304649546696868,
        0.0, 80,
    ),
    "two_cars_full": (
        10.743331598918644, 16.825552262269195, 108837042.02365915, 78323.51738294764, 5665198.898126068,
        0.6334316513305129, 0.30859668820896724, 0.021491398050595262, 30,
    ),
    "straight_full": (
        10.73475596422093, 16.78003285370309, 54328735.48401339, 78301.82398422487, 2826340.556753256,
        0.4331855318877935, 0.30733217123441553, 0.012263128460866187, 30,
    ),
}


def _summary(body, P, Q, zrail, xv, qz) -> tuple:
    return (float(np.sum(body[:, 0, 0])), float(np.sum(np.abs(body))), float(np.sum(P)),
            float(P[-1, 0, 0]), float(np.sum(np.abs(Q))), float(np.sum(zrail)), float(xv[1]),
            float(np.sum(np.abs(qz))), int(np.sum(P == 0)))


@pytest.fixture(scope="module")
def cases():
    return _cases()


@pytest.mark.parametrize("name", ["smooth_full", "dip_full", "dip_vertical", "dip_rigid",
                                  "two_cars_full", "straight_full", "saturation_full"])
def test_bit_identical_to_the_legacy_kernel(cases, name):
    args = cases[name]
    old = legacy_integrate(*args)
    kr = prepare_run(*args)
    status, done = K.simulate_kernel(*kr.kernel_args())
    assert (status, done) == (old["status"], old["done"]) == (0, kr.control.n_steps)
    n = kr.n_valid
    assert n == old["n_ok"]
    rec = kr.recorder
    for key in ("t", "x", "body", "P", "Q", "eta", "zrail"):
        assert np.array_equal(getattr(rec, key)[:n], old[key]), key
    for new, ref, key in zip(kr.state, old["state"], K.KernelState._fields):
        assert np.array_equal(new, ref), key
    # and through the public path
    res = _integrate(*args)
    assert np.array_equal(res.wheel_load_N, old["P"]) and np.array_equal(res.body, old["body"])
    if name in REFERENCE:
        got = _summary(old["body"], old["P"], old["Q"], old["zrail"], old["state"][0],
                       old["state"][2])
        np.testing.assert_allclose(got[:-1], REFERENCE[name][:-1], rtol=1e-10, atol=1e-300)
        assert got[-1] == REFERENCE[name][-1]


def test_saturation_case_exercises_contact_loss_and_saturation(cases):
    """The excitation shared with tests/test_nojit_equivalence.py covers both non-smooth
    branches of the contact law, counted by the kernel (Recorder.counts)."""
    res = _integrate(*cases["saturation_full"])
    c = res.contact_counts
    assert c["wheel_steps"] == 900 * 8
    assert 100 < c["no_contact"] < 300 and 100 < c["creep_saturated"] < 400, c
    # contact loss is on the front wheelset only; the others stay on the smooth rail
    assert np.all(res.wheel_load_N[:, 1:, :] > 0)
    assert np.any(res.wheel_load_N[:, 0, :] == 0)


def test_pack_checks_fields():
    ok = dict(speed=1, dt=1e-4, n_steps=3, x_front0=0, record_every=1, flexible=1, lateral=0,
              track_offset=0)
    run = K.pack(K.RunControl, **ok)
    assert run.speed == 1.0 and type(run.speed) is float and run.flexible is True
    assert type(run.n_steps) is int
    with pytest.raises(ValueError, match=r"missing field\(s\) \['track_offset'\]"):
        K.pack(K.RunControl, **{k: v for k, v in ok.items() if k != "track_offset"})
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['speeed'\]"):
        K.pack(K.RunControl, speeed=1.0, **ok)
    exc = K.pack(K.ExcitationArrays, x0=0, dx=0.1, eta_zl=[0, 1], eta_zr=np.zeros(2, np.float32),
                 eta_yl=np.zeros(4)[::2], eta_yr=np.zeros(2))
    assert exc.eta_zl.dtype == np.float64 and exc.eta_yl.flags.c_contiguous
    with pytest.raises(ValueError, match=r"ExcitationArrays.eta_zl has shape \(2, 2\): must be of rank 1"):
        K.pack(K.ExcitationArrays, x0=0, dx=0.1, eta_zl=np.zeros((2, 2)), eta_zr=np.zeros(2),
               eta_yl=np.zeros(2), eta_yr=np.zeros(2))
    # in/out arrays are never copied: a strided or wrongly typed state is refused
    st = dict(xv=np.zeros(3), vv=np.zeros(3), qz=np.zeros((2, 4)), vqz=np.zeros((2, 4)),
              qy=np.zeros((2, 2)), vqy=np.zeros((2, 2)), qt=np.zeros((2, 2)), vqt=np.zeros((2, 2)))
    assert K.pack(K.KernelState, **st).qz is st["qz"]
    with pytest.raises(ValueError, match="KernelState.qz must be a writeable C-contiguous float64"):
        K.pack(K.KernelState, **dict(st, qz=np.zeros((4, 2)).T))
    with pytest.raises(ValueError, match="KernelState.xv must be"):
        K.pack(K.KernelState, **dict(st, xv=np.zeros(3, np.float32)))
