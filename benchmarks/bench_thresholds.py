"""Wall time of the comfort + safety threshold table (the published 8 x 4 table).

Speeds 80, 90, 100, 110 km/h x wavelengths 10, 20, ..., 80 m, full model, no irregularity,
max depth 1.0 m, tolerance 1 mm, no result cache:

1. on a local process pool of ``--workers`` (default 2) processes;
2. on a Dask ``LocalCluster`` of ``--workers`` worker processes (1 thread each).

Prints both wall times (goal: <= 5 min each on 2 cores), the number of simulations, whether the
two tables agree, and the tables. ``--quick``: the 2 x 2 subset 80, 110 km/h x 20, 40 m.
``--skip-dask`` / ``--skip-pool`` run one path only; ``--json FILE`` saves the figures.

Usage: ``python benchmarks/bench_thresholds.py [--quick] [--workers 2] [--json FILE]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

FULL_SPEEDS = (80, 90, 100, 110)
FULL_WAVELENGTHS = (10, 20, 30, 40, 50, 60, 70, 80)
QUICK_SPEEDS = (80, 110)
QUICK_WAVELENGTHS = (20, 40)


def _table(speeds, waves, **kw):
    from solver.sweeps.thresholds import compute_thresholds

    t0 = time.perf_counter()
    tab = compute_thresholds(list(speeds), list(waves), max_depth_m=1.0, tol_m=1e-3,
                             use_cache=False, progress=True, **kw)
    return tab, time.perf_counter() - t0


def _agree(a, b, rel=1e-9) -> bool:
    for c in a.cells:
        o = b.cell(c.speed_kmh, c.wavelength_m, c.seed)
        for name, t in c.thresholds.items():
            u = o.thresholds[name]
            if (t.status, t.cause) != (u.status, u.cause):
                return False
            if t.depth_m is not None and abs(t.depth_m - u.depth_m) > rel * abs(t.depth_m):
                return False
    return True


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    ap.add_argument("--quick", action="store_true", help="2 x 2 subset (80, 110 km/h x 20, 40 m)")
    ap.add_argument("--workers", type=int, default=2, help="processes / Dask workers (default 2)")
    ap.add_argument("--skip-dask", action="store_true")
    ap.add_argument("--skip-pool", action="store_true")
    ap.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    args = ap.parse_args(argv)

    speeds = QUICK_SPEEDS if args.quick else FULL_SPEEDS
    waves = QUICK_WAVELENGTHS if args.quick else FULL_WAVELENGTHS
    n_cells = len(speeds) * len(waves)
    print(f"Threshold table {len(waves)} wavelengths x {len(speeds)} speeds ({n_cells} cells), "
          f"full model, no irregularity, max depth 1.0 m, tol 1 mm, {args.workers} workers, "
          f"cpu_count {os.cpu_count()}", flush=True)
    report: dict = {"speeds_kmh": list(speeds), "wavelengths_m": list(waves),
                    "workers": args.workers}
    tables = {}
    if not args.skip_pool:
        tab, wall = _table(speeds, waves, workers=args.workers)
        tables["pool"] = tab
        report["pool"] = {"wall_s": wall, "simulations": tab.n_simulations,
                          "executor": tab.executor}
        print(f"local pool ({tab.executor}): {wall:.1f} s wall, {tab.n_simulations} simulations "
              f"({wall / max(tab.n_simulations, 1) * args.workers:.2f} s per simulation per "
              "worker)", flush=True)
    if not args.skip_dask:
        from distributed import LocalCluster

        t0 = time.perf_counter()
        with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster:
            start = time.perf_counter() - t0
            tab, wall = _table(speeds, waves, dask_address=cluster)
        tables["dask"] = tab
        report["dask"] = {"wall_s": wall, "cluster_start_s": start,
                          "simulations": tab.n_simulations}
        print(f"Dask LocalCluster ({args.workers} workers): {wall:.1f} s wall (+ {start:.1f} s "
              f"cluster start), {tab.n_simulations} simulations", flush=True)
    if len(tables) == 2:
        ok = _agree(tables["pool"], tables["dask"])
        exact = tables["pool"].same_thresholds(tables["dask"])
        report["pool_equals_dask"] = ok
        report["pool_equals_dask_bitwise"] = exact
        print(f"pool and Dask tables agree: to 1e-9 relative {ok}, bit for bit {exact}")
    tab = next(iter(tables.values()), None)
    if tab is not None:
        print()
        print(tab.format_text())
        report["table"] = tab.summary()
    goal = 300.0
    for k in ("pool", "dask"):
        if k in report:
            status = "OK" if report[k]["wall_s"] <= goal else "SLOWER THAN GOAL"
            print(f"{k}: {report[k]['wall_s']:.1f} s (goal <= {goal:.0f} s for the full table): "
                  f"{status}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
