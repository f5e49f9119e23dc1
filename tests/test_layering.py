"""Imports point one way: agents -> tunnelgym -> solver; solver never imports gymnasium or torch;
inside solver, the sweeps (solver.sweeps) sit on top of the physics, which never imports them."""

import subprocess
import sys

#: every solver module the layering is checked on (the physics, the evaluators, the sweeps)
SOLVER_MODULES = ("solver", "solver.excitation", "solver.simulate", "solver.model", "solver.fast",
                  "solver.full_evaluator", "solver.sweeps.driver", "solver.sweeps.parallel",
                  "solver.sweeps.result_cache", "solver.sweeps.thresholds",
                  "solver.sweeps.surfaces")
#: the physics: the run's excitation, the model, the time-domain run, the fast evaluator
PHYSICS_MODULES = ("solver", "solver.excitation", "solver.model", "solver.kernel",
                   "solver.simulate", "solver.fast", "solver.indices")


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)


def test_solver_imports_no_gym_or_torch():
    code = (f"import sys, {', '.join(SOLVER_MODULES)}; "
            "bad = [m for m in ('gymnasium', 'torch', 'stable_baselines3', 'tunnelgym', 'agents') "
            "if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)")
    out = _run(code)
    assert out.returncode == 0, out.stdout + out.stderr


def test_physics_imports_no_sweeps():
    code = (f"import sys, {', '.join(PHYSICS_MODULES)}; "
            "bad = sorted(m for m in sys.modules if m.startswith('solver.sweeps')); "
            "print(bad); sys.exit(1 if bad else 0)")
    out = _run(code)
    assert out.returncode == 0, out.stdout + out.stderr
