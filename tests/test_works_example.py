"""A trough shimmed, then grouted flat, then its neighbour shimmed: the rail keeps contact.

The standard env (12 sections), regional level 8 mm flat, one 52 mm raised-cosine trough 200 m
wide centred on x = 200 m (over sections 1 and 2). Section 1 is shimmed (to the full 30 mm
reserve from x = 155 m to its end at x = 200 m), sections 1 and 2 are grouted month after month
until the net settlement is flat at 8 mm (52 mm of uplift), then section 2 is shimmed. The works
(``TunnelMaintenanceEnv._do_works``) readjust the fasteners with every grouting, so no shim
stands proud once the trough is lifted: the rail is flat and every index at 80 km/h is far within
its limit. The same settlement with the shims the rule of tests/reference/legacy_works.py leaves
(section 1's shims kept, section 2's set outright, erasing the run-out) has a 30 mm step at
x = 200 m and loses contact on both sections.
"""

from __future__ import annotations

import numpy as np
import pytest

from tunnelgym.env import WORKS_GROUT, WORKS_SHIM, TunnelMaintenanceEnv

from reference.legacy_works import legacy_shim_profile

REGIONAL_M, DEPTH_M = 0.008, 0.052


def _line(irregularity: str | None) -> TunnelMaintenanceEnv:
    sc = {"safety": {"terminate_on_incident": False}}
    if irregularity is not None:
        sc["monitoring"] = {"irregularity": irregularity}
    env = TunnelMaintenanceEnv(n_sections=12, scenario=sc)
    env.reset(seed=0)
    x = env.x_m
    p = env.process
    p.local_m[:] = np.where(np.abs(x - 200.0) < 100.0,
                            0.5 * DEPTH_M * (1.0 + np.cos(np.pi * (x - 200.0) / 100.0)), 0.0)
    p.regional_m[:] = REGIONAL_M
    env.speed_level[:] = 0                          # 80 km/h everywhere
    env._update_profiles()
    return env


def _works(env: TunnelMaintenanceEnv, **by_section: int) -> None:
    w = np.zeros(env.n_sections, np.int64)
    for s, kind in by_section.items():
        w[int(s[1:])] = kind
    env._do_works(w)
    env._update_profiles()


def _within_limits(idx: dict, sections: list[int], env: TunnelMaintenanceEnv) -> bool:
    sf = env.scenario.safety
    return bool(np.all(idx["wheel_unloading"][sections] < sf.wheel_unloading_limit)
                and np.all(idx["derailment_coefficient"][sections] < sf.derailment_coefficient_limit)
                and not np.any(idx["contact_loss"][sections]))


@pytest.mark.parametrize("irregularity", ["none", None])      # None: the default scenario's
def test_a_shimmed_trough_grouted_flat_keeps_contact(irregularity):
    env = _line(irregularity)
    H = env.scenario.works.shim_reserve_m
    own = env._own_slice
    i200 = int(np.searchsorted(env.x_m, 200.0))
    _works(env, s1=WORKS_SHIM)
    assert env.shim_m[i200 - 1] == H and env.shim_m[i200 - 80] == H      # 30 mm at 160-200 m
    dev_shimmed = env.rail_settled_m - env.process.regional_m
    months = 0
    sections_12 = (env.x_m >= 100.0) & (env.x_m < 300.0)
    while (env.settlement_m - REGIONAL_M)[sections_12].max() > 0.0:
        _works(env, s1=WORKS_GROUT, s2=WORKS_GROUT)
        months += 1
        assert months <= 20
        dev = env.rail_settled_m - env.process.regional_m
        assert np.all(env.shim_m <= np.maximum(dev, 0.0))            # no shim stands proud
        assert _within_limits(env._judge_sections(), [1, 2], env)
    np.testing.assert_allclose(env.settlement_m[sections_12], REGIONAL_M, rtol=0, atol=1e-12)
    assert env.uplift_m.max() == pytest.approx(DEPTH_M, abs=1e-9)
    _works(env, s2=WORKS_SHIM)
    assert env.shim_m.max() < 1e-5                     # nothing left to fill: the shims came out
    rail = env.rail_m[own]
    assert np.abs(np.diff(rail)).max() < 1e-4          # no step (0.5 m grid)
    idx = env._judge_sections()
    assert _within_limits(idx, list(range(env.n_sections)), env)
    assert idx["derailment_coefficient"][1:3].max() < 0.2
    assert idx["wheel_unloading"][1:3].max() < 0.1

    # the same settlement with the shims the legacy rule leaves: a 30 mm step, contact lost
    w = env.scenario.works
    i0, i1 = env._section_bounds_of()[1][:2]
    kept = legacy_shim_profile(dev_shimmed, np.zeros_like(env.shim_m), i0, i1, H, env._runout_points)
    i0, i1 = env._section_bounds_of()[2][:2]
    env.shim_m = legacy_shim_profile(env.rail_settled_m - env.process.regional_m, kept, i0, i1,
                                     w.shim_reserve_m, env._runout_points)
    env._update_profiles()
    assert np.abs(np.diff(env.rail_m[own])).max() > 0.9 * H
    legacy = env._judge_sections()
    assert legacy["contact_loss"][1] and legacy["contact_loss"][2]
