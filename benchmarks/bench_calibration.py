"""Wall time of a calibration and of a Sobol' analysis (issue 10's speed goals).

1. Calibration: 2 parameters (``vehicle.secondary_kz_N_m``, ``vehicle.secondary_cz_Ns_m``,
   from the defaults, bounds 1e5:1e6 and 5e3:1.5e5) to an 8 x 2 comfort threshold table: the
   published one (``solver/data/published_comfort_thresholds.json``, 80 and 100 km/h x 10..80
   m; with ``--quick`` a synthetic table made with known parameters), the fast
   evaluator in the loop on ``--workers`` processes, then the full-solver confirmation of the
   fitted set. Goal: <= 2 minutes in all on 2 cores.
2. Sobol': 4 parameters (secondary vertical stiffness and damping, primary vertical
   stiffness, car-body pitch inertia, each +/-30 % of the default) on a 4 x 4 grid (80, 90,
   100, 110 km/h x 10, 20, 40, 80 m), comfort and safety thresholds (fast evaluator),
   ``--samples`` N = 64: N (D + 2) = 384 model evaluations. Reported: its cost.

Prints the figures with the machine load (``os.getloadavg`` before and after); ``--json FILE``
saves them. ``--quick``: 2 x 2 table and N = 8 (a smoke test of the script).

Usage: ``python benchmarks/bench_calibration.py [--workers 2] [--samples 64] [--json FILE]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

PUBLISHED = ROOT / "solver" / "data" / "published_comfort_thresholds.json"
KZ, CZ = "vehicle.secondary_kz_N_m", "vehicle.secondary_cz_Ns_m"
SOBOL_VARS = ("vehicle.secondary_kz_N_m", "vehicle.secondary_cz_Ns_m", "vehicle.primary_kz_N_m",
              "vehicle.car_body_pitch_inertia_kgm2")


def _load() -> str:
    a, b, c = os.getloadavg()
    return f"{a:.2f} {b:.2f} {c:.2f}"


def _target(quick: bool):
    from solver import param_space as ps
    from solver.params import ModelParams
    from solver.target_model import TargetModel
    from solver.targets import load_target, target_from_dict

    if PUBLISHED.is_file() and not quick:
        return load_target(PUBLISHED), f"published table {PUBLISHED.name}"
    speeds, waves = ((80, 100), (20, 40)) if quick else ((80, 100), (10, 20, 30, 40, 50, 60, 70, 80))
    data = {"comfort": {str(v): {str(w): 1.0 for w in waves} for v in speeds}}
    t = target_from_dict(data, "synthetic")
    true = ps.with_values(ModelParams(), {KZ: 0.27e6, CZ: 60e3})
    vals = TargetModel(t, "fast").predict(true).values
    for k, c in enumerate(t.cells):
        data["comfort"][c.speed_label][c.wavelength_label] = float(vals[k])
    return target_from_dict(data, "synthetic"), "synthetic table (kz 0.27e6, cz 60e3)"


def bench_calibration(workers: int, quick: bool) -> dict:
    from solver.calibration import calibrate

    target, what = _target(quick)
    load0 = _load()
    t0 = time.perf_counter()
    r = calibrate(target, [KZ, CZ], {KZ: (1e5, 1e6), CZ: (5e3, 1.5e5)}, workers=workers,
                  progress=True, use_cache=False)  # timed: every evaluation computed
    wall = time.perf_counter() - t0
    out = {"target": what, "cells": len(target.cells), "workers": workers,
           "wall_s": wall, "fit_s": r.wall_fit_s, "confirm_s": r.wall_confirm_s,
           "setup_s": wall - r.wall_fit_s - r.wall_confirm_s,
           "evaluations": r.n_evaluations, "iterations": r.n_iterations,
           "confirm_simulations": r.n_confirm_simulations, "executor": r.executor,
           "estimates": {e.name: e.value for e in r.estimates},
           "rms_log": {"before": r.before.rms_log, "after_fast": r.after.rms_log,
                       "after_full": r.confirmed.rms_log},
           "worst_ratio": {"before": r.before.worst_ratio, "after_fast": r.after.worst_ratio,
                           "after_full": r.confirmed.worst_ratio},
           "load_before": load0, "load_after": _load(), "goal_s": 120.0}
    print(f"calibration, {what}: {len(target.cells)} cells, 2 parameters, {workers} workers "
          f"({r.executor})\n  wall {wall:.1f} s = fit {r.wall_fit_s:.1f} s ({r.n_evaluations} "
          f"fast evaluations, {r.n_iterations} iterations) + full confirmation "
          f"{r.wall_confirm_s:.1f} s ({r.n_confirm_simulations} simulations) + set-up "
          f"{out['setup_s']:.1f} s; goal <= 120 s: {'met' if wall <= 120 else 'NOT met'}\n"
          f"  rms log ratio {r.before.rms_log:.4f} -> {r.after.rms_log:.4f} (fast), "
          f"{r.confirmed.rms_log:.4f} (full); estimates "
          + ", ".join(f"{k} = {v:.4g}" for k, v in out["estimates"].items())
          + f"\n  load average before {load0}, after {out['load_after']}", flush=True)
    return out


def bench_sobol(workers: int, samples: int, quick: bool) -> dict:
    from solver import param_space as ps
    from solver.params import ModelParams
    from solver.sensitivity import ThresholdModel, Variable, run_sensitivity
    from solver.sweeps.parallel import warm_worker

    speeds, waves = ((80, 110), (20, 40)) if quick else ((80, 90, 100, 110), (10, 20, 40, 80))
    base = ModelParams()
    variables = [Variable(n, 0.7 * ps.get_value(base, n), 1.3 * ps.get_value(base, n))
                 for n in SOBOL_VARS]
    model = ThresholdModel(speeds, waves, [v.name for v in variables], ("comfort", "safety"))
    load0 = _load()
    t0 = time.perf_counter()
    r = run_sensitivity(model, variables, "sobol", samples, workers=workers, progress=True,
                        initializer=warm_worker, initargs=(base, "fast"),
                        use_cache=False)  # timed: every sample evaluated
    wall = time.perf_counter() - t0
    ind = r.indices
    out = {"grid": f"{len(speeds)} x {len(waves)}", "variables": list(SOBOL_VARS),
           "samples": samples, "evaluations": r.n_evaluations, "workers": workers,
           "wall_s": wall, "s_per_evaluation": wall / r.n_evaluations,
           "cpu_s_per_evaluation": wall * workers / r.n_evaluations,
           "indices": {o: {k: [float(x) for x in v] for k, v in ind[o].items()} for o in ind},
           "max_conf": {o: float(max(ind[o]["S1_conf"].max(), ind[o]["ST_conf"].max()))
                        for o in ind},
           "load_before": load0, "load_after": _load()}
    print(f"Sobol', 4 parameters on a {out['grid']} grid (comfort + safety thresholds, fast), "
          f"N = {samples}: {r.n_evaluations} evaluations in {wall:.1f} s on {workers} workers "
          f"({wall / r.n_evaluations:.3f} s per evaluation, "
          f"{out['cpu_s_per_evaluation']:.3f} worker-s each)\n"
          f"  largest 95 % half-width: " + ", ".join(f"{o} {v:.3f}" for o, v in out["max_conf"].items())
          + f"\n  load average before {load0}, after {out['load_after']}", flush=True)
    print(r.format_text(), flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    ap.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    ap.add_argument("--samples", type=int, default=64, help="Sobol' N (power of 2, default 64)")
    ap.add_argument("--quick", action="store_true", help="2 x 2 grids, N = 8")
    ap.add_argument("--skip-calibration", action="store_true")
    ap.add_argument("--skip-sobol", action="store_true")
    ap.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    args = ap.parse_args(argv)
    print(f"cpu_count {os.cpu_count()}, load average {_load()}", flush=True)
    report: dict = {"cpu_count": os.cpu_count()}
    if not args.skip_calibration:
        report["calibration"] = bench_calibration(args.workers, args.quick)
    if not args.skip_sobol:
        report["sobol"] = bench_sobol(args.workers, 8 if args.quick else args.samples, args.quick)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
        print(f"figures written to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
