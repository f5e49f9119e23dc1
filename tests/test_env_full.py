"""The 'full' evaluator (numba time-domain solver on every section) agrees with the 'fast' one."""

from __future__ import annotations

import numpy as np
import pytest

from tunnelgym.env import WORKS_SHIM, TunnelMaintenanceEnv

SCENARIO = {"troughs": {"mean_depth_10y_m": 0.08}, "safety": {"terminate_on_incident": False}}


def test_full_and_fast_rollouts_agree():
    """Small env, same seed and actions: the same states, and indices within the fast
    evaluator's tolerance (10 % or 0.05 m/s^2 / 0.02 absolute, tests/test_fast.py)."""
    envs = {e: TunnelMaintenanceEnv(n_sections=4, scenario=SCENARIO, evaluator=e) for e in ("fast", "full")}
    infos = {}
    for name, env in envs.items():
        env.reset(seed=21)
        seq = []
        for month in range(3):
            a = np.zeros(8, np.int64)
            a[0::2] = [month % 4, 1, 0, 2]
            if month == 1:
                a[3] = WORKS_SHIM
            _, r, _, _, info = env.step(a)
            seq.append(info)
        infos[name] = seq
        env.close()
    for f, g in zip(infos["fast"], infos["full"]):
        np.testing.assert_array_equal(f["settlement"], g["settlement"])
        for key, abs_tol in (("car_body_acc", 0.05), ("wheel_unloading", 0.02),
                             ("derailment_coefficient", 0.02)):
            a, b = f["indices"][key], g["indices"][key]
            assert np.all(np.abs(a - b) <= np.maximum(abs_tol, 0.10 * np.abs(b))), (key, a, b)
        assert f["costs_cny"]["delay"] == g["costs_cny"]["delay"]


@pytest.mark.slow
def test_full_evaluator_on_a_process_pool():
    env1 = TunnelMaintenanceEnv(n_sections=4, scenario=SCENARIO, evaluator="full", workers=1)
    env2 = TunnelMaintenanceEnv(n_sections=4, scenario=SCENARIO, evaluator="full", workers=2)
    try:
        for env in (env1, env2):
            env.reset(seed=2)
        a = np.zeros(8, np.int64)
        _, r1, *_, i1 = env1.step(a)
        _, r2, *_, i2 = env2.step(a)
        for k in i1["indices"]:
            np.testing.assert_array_equal(i1["indices"][k], i2["indices"][k])
        assert r1 == r2
    finally:
        env1.close()
        env2.close()
