"""Fast evaluator speed: microseconds per 100 m section, sections of a line evaluated together.

For each profile grid (0.25 m, 0.5 m), speed (25, 80, 110 km/h) and line size (1, 4, 12, 40
sections of 100 m) it times ``FastEvaluator.evaluate`` on random rail profiles (German-like
amplitudes; the cost does not depend on the values), one core, after warm-up (the frequency
response of a speed is cached on first use and not counted). The baseline measured in the
same run is the full solver on one 100 m section at 80 km/h (its wall time per section).

Usage: ``python benchmarks/bench_fast.py [--repeat 200]``
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _time(fn, repeat: int) -> float:
    fn()
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(repeat // 5):
            fn()
        best = min(best, (time.perf_counter() - t0) / (repeat // 5))
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    ap.add_argument("--repeat", type=int, default=200)
    args = ap.parse_args(argv)
    from solver.fast import FastEvaluator
    from solver.simulate import simulate

    fe = FastEvaluator()
    rng = np.random.default_rng(0)
    full = simulate(80, None, "german-low", seed=1, distance_m=100.0, x_start_m=0.0)
    full = simulate(80, None, "german-low", seed=1, distance_m=100.0, x_start_m=0.0)
    full_s = full.wall_time_s
    print(f"baseline: full solver, one 100 m section at 80 km/h: {full_s * 1e3:.1f} ms")
    print()
    print("| grid | km/h | sections | us per section | ms per call | speed-up vs full |")
    print("|---|---|---|---|---|---|")
    for dx in (0.25, 0.5):
        nx = int(round(100.0 / dx))
        for kmh in (25, 80, 110):
            for ns in (1, 4, 12, 40):
                prof = rng.normal(scale=1e-3, size=(4, ns, nx))
                t = _time(lambda kmh=kmh, dx=dx, prof=prof: fe.evaluate(
                    kmh, dx_m=dx, vertical_left_m=prof[0], vertical_right_m=prof[1],
                    lateral_left_m=prof[2], lateral_right_m=prof[3]), args.repeat)
                print(f"| {dx:g} m | {kmh} | {ns} | {t / ns * 1e6:.1f} | {t * 1e3:.3f} | "
                      f"{full_s / (t / ns):.0f}x |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
