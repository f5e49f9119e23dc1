"""Settlement -> rail profile: the precomputed polyphase operator against the exact solver.

For lines of 1, 12 and 40 sections of 100 m at dx = 0.5 m, plus the 40 m lead-in padding at
each end (360, 2,560 and 8,160 samples), it times ``RailDeformationOperator.apply`` (one core,
after compilation, best of 7 rounds) and ``rail_profile_from_settlement`` on the same input in
the same run (one BLAS thread; best of a few calls, one for the 8,160-sample line, ~11 s), and
prints the difference between the two relative to max|z|. A second table applies the operator
to batches of 12-section lines (us per line: the cost is linear in the lines).

Usage: ``python benchmarks/bench_rail_operator.py [--repeat 200] [--quick]``
(``--quick`` skips the solver on the 40-section line.)
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

DX_M = 0.5
SECTION_M = 100.0
LEAD_IN_M = 40.0


def _best(fn, repeat: int, rounds: int = 7) -> float:
    """Best mean wall time (s) of ``repeat`` calls over ``rounds`` rounds, after one warm-up."""
    fn()
    best = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(repeat):
            fn()
        best = min(best, (time.perf_counter() - t0) / repeat)
    return best


def _settlement(x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A 40 m / 50 mm cosine trough per section on a random-walk background (m)."""
    u = (x - LEAD_IN_M) % SECTION_M - 0.5 * SECTION_M
    inside = (x > LEAD_IN_M) & (x < x[-1] - LEAD_IN_M)
    trough = np.where(inside & (np.abs(u) < 20.0), 0.025 * (1 + np.cos(2 * np.pi * u / 40.0)), 0.0)
    return trough + np.cumsum(rng.normal(scale=2e-4, size=x.size))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    ap.add_argument("--repeat", type=int, default=200, help="operator calls per timing round")
    ap.add_argument("--quick", action="store_true", help="skip the solver on the 40-section line")
    args = ap.parse_args(argv)
    from solver.params import TrackParams
    from solver.rail_deformation import rail_profile_from_settlement
    from solver.rail_operator import RailDeformationOperator

    t0 = time.perf_counter()
    op = RailDeformationOperator(TrackParams(), DX_M)
    build_s = time.perf_counter() - t0
    op.apply(np.zeros(8))  # compile (or load the cache)
    rng = np.random.default_rng(0)
    print(f"operator: period {op.period} samples, {op.kernel_length} taps per kernel, "
          f"built in {build_s:.2f} s")
    print()
    print("| sections | samples | operator (us) | rail_profile_from_settlement (ms) | speed-up | "
          "max diff / max abs z |")
    print("|---|---|---|---|---|---|")
    for ns in (1, 12, 40):
        n = int(round((ns * SECTION_M + 2 * LEAD_IN_M) / DX_M))
        x = op.grid(n)
        z = _settlement(x, rng)
        t_op = _best(lambda z=z: op.apply(z), max(1, args.repeat * 2560 // n))
        if args.quick and ns == 40:
            print(f"| {ns} | {n} | {t_op * 1e6:.1f} | - | - | - |")
            continue
        ref_calls = {1: 20, 12: 2, 40: 1}[ns]
        t_ref = float("inf")
        for _ in range(ref_calls):
            t1 = time.perf_counter()
            ref = rail_profile_from_settlement(x, z, **op.reference_kwargs).rail_z_m
            t_ref = min(t_ref, time.perf_counter() - t1)
        diff = np.abs(op.apply(z) - ref).max() / np.abs(z).max()
        print(f"| {ns} | {n} | {t_op * 1e6:.1f} | {t_ref * 1e3:.1f} | {t_ref / t_op:,.0f}x | "
              f"{diff:.1e} |")
    print()
    n = int(round((12 * SECTION_M + 2 * LEAD_IN_M) / DX_M))
    print(f"Batches of 12-section lines ({n} samples each):")
    print()
    print("| lines | us per apply | us per line |")
    print("|---|---|---|")
    for m in (1, 8, 32):
        z = np.stack([_settlement(op.grid(n), rng) for _ in range(m)])
        out = np.empty_like(z)
        t = _best(lambda z=z, out=out: op.apply(z, out=out), max(1, args.repeat // m))
        print(f"| {m} | {t * 1e6:.1f} | {t / m * 1e6:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
