"""Solver speed: simulated seconds per wall second, one core, after compilation.

Case (issue 2): one car, full model, 200 m at 80 km/h (9 s simulated), German low-interference
irregularity. Reported in the same run, as ratios against the full model:

* the same model with numba disabled (a shorter run in a subprocess with NUMBA_DISABLE_JIT=1;
  the rate is distance-independent, so its sim-s/wall-s compares directly);
* the vertical-only reduced mode and the rigid-track mode;
* a second process with a warm numba cache: wall time from interpreter start to the end of a
  first (short) simulation, and to the start of it (imports + model assembly).

Usage: ``python benchmarks/bench_solver.py [--repeat 3] [--json FILE]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

SPEED_KMH = 80.0
DISTANCE_M = 200.0


def _case(mode: str, distance_m: float = DISTANCE_M):
    from solver.simulate import simulate

    return simulate(SPEED_KMH, None, "german-low", seed=1, mode=mode, distance_m=distance_m,
                    x_start_m=0.0)


def _best_rate(mode: str, repeat: int) -> tuple[float, float]:
    rates = []
    for _ in range(repeat):
        r = _case(mode)
        rates.append(r.simulated_time_s / r.wall_time_s)
    return max(rates), r.simulated_time_s


def _nojit_rate(distance_m: float) -> float:
    code = (
        "import sys; sys.path.insert(0, %r)\n"
        "from solver.simulate import simulate\n"
        "r = simulate(%r, None, 'german-low', seed=1, mode='full', distance_m=%r, x_start_m=0.0)\n"
        "print(r.simulated_time_s / r.wall_time_s)\n" % (ROOT, SPEED_KMH, distance_m)
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True)
    return float(out.stdout.strip().splitlines()[-1])


def _warm_start() -> tuple[float, float]:
    code = (
        "import time; t0 = time.perf_counter()\n"
        "import sys; sys.path.insert(0, %r)\n"
        "from solver.simulate import simulate\n"
        "from solver.model import build_model\nfrom solver.params import ModelParams\n"
        "build_model(ModelParams()); t1 = time.perf_counter()\n"
        "simulate(80.0, None, 'german-low', seed=1, distance_m=5.0, x_start_m=0.0)\n"
        "print(t1 - t0, time.perf_counter() - t0)\n" % ROOT
    )
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    total = time.perf_counter() - t0
    start, done = (float(v) for v in out.stdout.split())
    # include interpreter start-up measured from outside
    return start + (total - done), total


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    ap.add_argument("--repeat", type=int, default=3, help="runs per mode; best is reported")
    ap.add_argument("--nojit-distance", type=float, default=2.0,
                    help="distance (m) of the numba-disabled run")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args(argv)

    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    t0 = time.perf_counter()
    _case("full", distance_m=5.0)
    _case("vertical", distance_m=5.0)
    _case("rigid", distance_m=5.0)
    compile_s = time.perf_counter() - t0

    full, sim_t = _best_rate("full", args.repeat)
    vert, _ = _best_rate("vertical", args.repeat)
    rigid, _ = _best_rate("rigid", args.repeat)
    nojit = _nojit_rate(args.nojit_distance)
    warm_start, warm_total = _warm_start()

    rows = [
        ("full model (numba)", full, 1.0),
        ("full model, numba disabled", nojit, nojit / full),
        ("vertical-only reduced mode", vert, vert / full),
        ("rigid-track mode", rigid, rigid / full),
    ]
    print(f"case: 1 car, {DISTANCE_M:g} m at {SPEED_KMH:g} km/h ({sim_t:.2f} s simulated), "
          f"German low irregularity, best of {args.repeat}, one core")
    print(f"first-call compile/load in this process: {compile_s:.1f} s")
    print()
    print("| model | simulated s per wall s | ratio to full model |")
    print("|---|---|---|")
    for name, rate, ratio in rows:
        print(f"| {name} | {rate:.2f} | {ratio:.3g} |")
    print()
    print(f"second process, warm cache: simulation starts after {warm_start:.2f} s, "
          f"first 5 m run done after {warm_total:.2f} s (goal: start < 5 s)")
    if args.json:
        data = {"full": full, "nojit": nojit, "vertical": vert, "rigid": rigid,
                "speedup_numba": full / nojit, "compile_s": compile_s,
                "warm_start_s": warm_start, "warm_first_run_s": warm_total,
                "simulated_s": sim_t}
        tmp = args.json + ".tmp"
        with open(tmp, "w") as fh:
            json.dump(data, fh, indent=2)
        os.replace(tmp, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
