"""The compiled kernels give the same numbers as the same Python code run by the interpreter
(NUMBA_DISABLE_JIT=1 in a subprocess): a check that compilation changes nothing.

The full solver runs over tests/reference/cases.py's excitation, 900 steps in which the front
wheelset loses contact and its creep force saturates (both counted by the kernel), so every
branch of the contact law and the jitted helpers' interpreted twins are exercised; the fast
evaluator over random profiles.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from solver.fast import FastEvaluator
from solver.model import build_model
from solver.params import ModelParams
from solver.simulate import run

TESTS = os.path.dirname(os.path.abspath(__file__))

CODE = r"""
import json, sys, numpy as np
sys.path.insert(0, %r)
from reference.cases import (SATURATION_DISTANCE_M, SATURATION_SPEED_M_S,
                             contact_loss_and_saturation_excitation)
from solver.fast import FastEvaluator
from solver.model import build_model
from solver.params import ModelParams
from solver.simulate import run
modes = %r
out = {}
for mode in modes:
    r = run(build_model(ModelParams()), contact_loss_and_saturation_excitation(),
            SATURATION_SPEED_M_S, 0.0, SATURATION_DISTANCE_M, mode)
    out[mode] = {"P": r.wheel_load_N.tolist(), "Q": r.lateral_force_N.tolist(),
                 "body": r.body.tolist(), "zrail": r.rail_deflection_front_m.tolist(),
                 "counts": r.contact_counts}
if %r:
    rng = np.random.default_rng(1)
    prof = rng.normal(scale=1e-3, size=(4, 2, 200))
    f = FastEvaluator().evaluate(80, dx_m=0.5, vertical_left_m=prof[0], vertical_right_m=prof[1],
                                 lateral_left_m=prof[2], lateral_right_m=prof[3])
    out["fast"] = [float(v) for v in f.wheel_unloading]
print(json.dumps(out))
"""


def _interpreted(modes, fast):
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-c", CODE % (TESTS, list(modes), fast)], env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def _check_run(mode, ref):
    from reference.cases import SATURATION_DISTANCE_M, SATURATION_SPEED_M_S, contact_loss_and_saturation_excitation

    r = run(build_model(ModelParams()), contact_loss_and_saturation_excitation(),
            SATURATION_SPEED_M_S, 0.0, SATURATION_DISTANCE_M, mode)
    assert r.contact_counts == ref["counts"]
    np.testing.assert_allclose(r.wheel_load_N, ref["P"], rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(r.lateral_force_N, ref["Q"], rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(r.body, ref["body"], rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(r.rail_deflection_front_m, ref["zrail"], rtol=1e-9, atol=1e-15)
    return r


def test_compiled_equals_interpreted():
    ref = _interpreted(["full"], True)
    r = _check_run("full", ref["full"])
    # the run really covers contact loss and creep saturation
    assert r.contact_counts["no_contact"] > 100 and r.contact_counts["creep_saturated"] > 100
    rng = np.random.default_rng(1)
    prof = rng.normal(scale=1e-3, size=(4, 2, 200))
    f = FastEvaluator().evaluate(80, dx_m=0.5, vertical_left_m=prof[0], vertical_right_m=prof[1],
                                 lateral_left_m=prof[2], lateral_right_m=prof[3])
    np.testing.assert_allclose(f.wheel_unloading, ref["fast"], rtol=1e-4)


@pytest.mark.slow
def test_compiled_equals_interpreted_vertical_and_rigid():
    """The other two modes of the same run (rigid track: no track helpers; vertical: no
    lateral ones)."""
    ref = _interpreted(["vertical", "rigid"], False)
    for mode in ("vertical", "rigid"):
        r = _check_run(mode, ref[mode])
        assert r.contact_counts["no_contact"] > 100
