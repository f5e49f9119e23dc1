"""Sweep commands of the CLI: ``tunnelgym thresholds`` and ``tunnelgym surface``.

Registration (in :mod:`tunnelgym.cli`): either call :func:`add_thresholds_parser` and
:func:`add_surface_parser` with the sub-parsers object (each adds its sub-parser and sets
``_run``), or use :func:`add_thresholds_arguments` / :func:`add_surface_arguments` with
:func:`run_thresholds` / :func:`run_surface` in the command table. Errors in the input raise
``ValueError`` (the main CLI reports them with exit code 2). Importing this module is cheap
(the solver is imported when a command runs).

``thresholds --json`` prints exactly one JSON object::

    {"comfort": {"<speed>": {"<wavelength>": depth_m or null}}, "safety": {...}}

with speeds and wavelengths spelled as on the command line; "safety" is the smaller of the
wheel-unloading and derailment-coefficient depths; null = no depth up to ``--max-depth``
reaches the limit; with ``--seeds N`` the value is the mean over the seeds reaching it (the
CSV has every limit, mean, std, min, max and the per-seed depths).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
from typing import TYPE_CHECKING, Any

from .cli_types import (
    add_executor_args,
    add_params_argument,
    check_executor_args,
    load_params_arg,
    nonneg_int,
    pos_int,
)

if TYPE_CHECKING:
    import numpy as np

__all__ = ["add_thresholds_parser", "add_thresholds_arguments", "run_thresholds",
           "add_surface_parser", "add_surface_arguments", "run_surface", "parse_list"]

THRESHOLDS_HELP = "settlement-depth thresholds of comfort and safety (root-finding)"
THRESHOLDS_DESCRIPTION = (
    "For each speed and trough wavelength, find the smallest cosine-trough depth at which the "
    "car-body vertical acceleration reaches 1.3 m/s^2 (comfort), and the wheel unloading 0.6 or "
    "the derailment coefficient 0.8 (safety), by bracketing and Brent's method on the full "
    "solver (tolerance 1 mm). A dash: not reached up to --max-depth. Results are cached on disk "
    "($TUNNELGYM_CACHE_DIR or ~/.cache/tunnelgym).")
SURFACE_HELP = "peak indices over speed x wavelength x depth (response surface)"
SURFACE_DESCRIPTION = (
    "Simulate every speed x wavelength x depth of a cosine trough and save the peak indices "
    "(--out FILE.npz or .json) and/or the published kinds of figure (--plot FILE): influence of "
    "amplitude, wavelength and speed, and a heat map over depth x wavelength.")

IRREGULARITY_CHOICES = ("none", "german-low", "german-high")
MODE_CHOICES = ("full", "vertical", "rigid")
THRESHOLD_MODE_CHOICES = MODE_CHOICES + ("fast",)
COMFORT_CHOICES = ("car_body_acc_front", "car_body_acc_centre", "car_body_acc_rear")


def parse_list(name: str, text: str) -> list[tuple[str, float]]:
    """``"80, 90,100"`` -> [("80", 80.0), ("90", 90.0), ("100", 100.0)] (labels as written)."""
    items = [t.strip() for t in str(text).split(",")]
    if not text or not str(text).strip() or any(t == "" for t in items):
        raise ValueError(f"{name}={text!r} is not a comma-separated list of numbers "
                         "(e.g. 80,90,100)")
    out = []
    for t in items:
        try:
            v = float(t)
        except ValueError:
            raise ValueError(f"{name}: {t!r} is not a number") from None
        if not math.isfinite(v):
            raise ValueError(f"{name}: {t!r} is out of range: must be finite")
        out.append((t, v))
    labels = [t for t, _ in out]
    values = [v for _, v in out]
    if len(set(values)) != len(values) or len(set(labels)) != len(labels):
        raise ValueError(f"{name}={text!r} has duplicate values")
    return out


def add_thresholds_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("grid")
    g.add_argument("--speeds", required=True, metavar="KMH,...",
                   help="comma-separated speeds (km/h), e.g. 80,90,100,110")
    g.add_argument("--wavelengths", required=True, metavar="M,...",
                   help="comma-separated trough wavelengths (m), e.g. 10,20,30,40,50,60,70,80")
    g.add_argument("--max-depth", type=float, default=1.0, metavar="M",
                   help="deepest trough studied (m, default 1.0); beyond it: a dash")
    g.add_argument("--tol", type=float, default=1e-3, metavar="M",
                   help="root-finding tolerance on the depth (m, default 0.001)")
    g.add_argument("--comfort-index", choices=COMFORT_CHOICES, default="car_body_acc_front",
                   help="car-body acceleration of the comfort limit (default: above the front "
                        "bogie)")
    m = p.add_argument_group("model")
    m.add_argument("--mode", choices=THRESHOLD_MODE_CHOICES, default="full",
                   help="solver mode (default full; 'fast': the FFT evaluator of the linearised "
                        "model judges every depth, ~10x faster, for a quick table)")
    add_params_argument(m)
    m.add_argument("--irregularity", choices=IRREGULARITY_CHOICES, default="none",
                   help="random track irregularity superposed on the settlement (default none)")
    m.add_argument("--seeds", type=pos_int, default=1, metavar="N",
                   help="number of irregularity samples per cell (mean and std reported; "
                        "default 1)")
    m.add_argument("--base-seed", type=int, default=0, metavar="N",
                   help="seed from which the sample seeds derive (numpy SeedSequence; default 0)")
    r = p.add_argument_group("run")
    add_executor_args(r, "cells", workers_note="at most one per cell", cache=True)
    o = p.add_argument_group("output")
    o.add_argument("--json", action="store_true",
                   help='print one JSON object {"comfort": {speed: {wavelength: depth_m|null}}, '
                        '"safety": {...}}')
    o.add_argument("--csv", metavar="FILE",
                   help="write every limit (mean/std/min/max over seeds, per-seed depths) as CSV")
    o.add_argument("--plot", metavar="FILE",
                   help="figure: threshold depth vs wavelength per speed (.png, .pdf, .svg)")


def add_thresholds_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``thresholds`` sub-parser (``_run`` = :func:`run_thresholds`) and return it."""
    p = subparsers.add_parser("thresholds", help=THRESHOLDS_HELP,
                              description=THRESHOLDS_DESCRIPTION)
    add_thresholds_arguments(p)
    p.set_defaults(_run=run_thresholds)
    return p


def _warn(msg: str) -> None:
    print(f"tunnelgym: warning: {msg}", file=sys.stderr)


def _common_checks(args: argparse.Namespace) -> None:
    if args.workers is not None and args.workers < 1:  # (argparse takes only >= 1; callers may not)
        raise ValueError(f"--workers={args.workers} is out of range: must be >= 1")
    check_executor_args(args)


def run_thresholds(args: argparse.Namespace) -> int:
    """Run ``tunnelgym thresholds``; returns the exit code (ValueError on bad input)."""
    from solver.sweeps.thresholds import compute_thresholds

    speeds = parse_list("--speeds", args.speeds)
    waves = parse_list("--wavelengths", args.wavelengths)
    _common_checks(args)
    if not (args.max_depth > 0 and math.isfinite(args.max_depth)):
        raise ValueError(f"--max-depth={args.max_depth} is out of range: must be > 0")
    if args.irregularity == "none" and args.seeds > 1:
        _warn("--seeds is ignored with --irregularity none (the runs are deterministic)")
    if args.plot is not None:
        from .plotting import check_plot_path

        check_plot_path(args.plot)
    params = load_params_arg(args.params)
    redirect = contextlib.redirect_stdout(sys.stderr) if args.json else contextlib.nullcontext()
    with redirect:
        table = compute_thresholds(
            [v for _, v in speeds], [v for _, v in waves], max_depth_m=args.max_depth,
            tol_m=args.tol, comfort_index=args.comfort_index, irregularity=args.irregularity,
            n_seeds=args.seeds, base_seed=args.base_seed, params=params, mode=args.mode,
            workers=args.workers, dask_address=args.dask, use_cache=not args.no_cache,
            progress=not args.no_progress)
        sl = [t for t, _ in speeds]
        wl = [t for t, _ in waves]
        if args.csv is not None:
            table.write_csv(args.csv, sl, wl)
        if args.plot is not None:
            from .plot_sweeps import plot_threshold_table

            plot_threshold_table(table, args.plot, speed_labels=sl)
    divs = sum(len(c.diverged_depths) for c in table.cells)
    if divs:
        _warn(f"{divs} run(s) diverged (SolverDivergenceError); they count as exceeding every "
              "limit at their depth (see the CSV column 'cause')")
    if args.json:
        sys.stdout.write(json.dumps(table.summary(sl, wl), allow_nan=False) + "\n")
        return 0
    print(table.format_text(sl, wl))
    src = ("all cells from the cache" if table.from_cache else
           f"{table.n_simulations} simulations in {len(table.cells) - table.n_cached} cell(s)"
           f" ({table.executor}), {table.n_cached} cell(s) from the cache")
    print(f"\n{src}; wall time {table.wall_time_s:.1f} s.")
    if args.csv is not None:
        print(f"CSV written to {args.csv}")
    if args.plot is not None:
        print(f"Figure written to {args.plot}")
    return 0


# ----------------------------------------------------------------------------- surface
def add_surface_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("grid")
    g.add_argument("--speeds", required=True, metavar="KMH,...", help="comma-separated speeds (km/h)")
    g.add_argument("--wavelengths", required=True, metavar="M,...",
                   help="comma-separated trough wavelengths (m)")
    g.add_argument("--depths", required=True, metavar="M,...",
                   help="comma-separated trough depths (m), e.g. 0.01,0.02,0.05,0.1")
    m = p.add_argument_group("model")
    m.add_argument("--mode", choices=MODE_CHOICES, default="full", help="solver mode (default full)")
    add_params_argument(m)
    m.add_argument("--irregularity", choices=IRREGULARITY_CHOICES, default="none",
                   help="random track irregularity (default none)")
    m.add_argument("--seed", type=nonneg_int, default=0, metavar="N",
                   help="seed of the irregularity sample (default 0)")
    r = p.add_argument_group("run")
    add_executor_args(r, "cells", workers_note="at most one per cell", cache=True)
    o = p.add_argument_group("output")
    o.add_argument("--out", metavar="FILE", help="save the surface (.npz or .json)")
    o.add_argument("--plot", metavar="FILE", help="figure (.png, .pdf, .svg)")
    o.add_argument("--plot-index", default="car_body_acc_front,wheel_unloading",
                   metavar="NAME,...", help="indices in the figure (default "
                   "car_body_acc_front,wheel_unloading)")
    o.add_argument("--json", action="store_true",
                   help="print the surface as one JSON object (axes, indices; null = diverged)")


def add_surface_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``surface`` sub-parser (``_run`` = :func:`run_surface`) and return it."""
    p = subparsers.add_parser("surface", help=SURFACE_HELP, description=SURFACE_DESCRIPTION)
    add_surface_arguments(p)
    p.set_defaults(_run=run_surface)
    return p


def run_surface(args: argparse.Namespace) -> int:
    """Run ``tunnelgym surface``; returns the exit code (ValueError on bad input)."""
    from pathlib import Path

    from solver.sweeps.surfaces import SURFACE_INDICES, compute_surface

    speeds = parse_list("--speeds", args.speeds)
    waves = parse_list("--wavelengths", args.wavelengths)
    depths = parse_list("--depths", args.depths)
    _common_checks(args)
    plot_idx = [t.strip() for t in args.plot_index.split(",") if t.strip()]
    bad = [t for t in plot_idx if t not in SURFACE_INDICES]
    if bad or not plot_idx:
        raise ValueError(f"--plot-index {args.plot_index!r}: unknown index {bad}; choose from "
                         f"{', '.join(SURFACE_INDICES)}")
    if args.out is not None and Path(args.out).suffix.lower() not in (".npz", ".json"):
        raise ValueError(f"--out {args.out!r} is out of range: its name must end in .npz or .json")
    if args.plot is not None:
        from .plotting import check_plot_path

        check_plot_path(args.plot)
    if args.out is None and args.plot is None and not args.json:
        _warn("no --out, --plot or --json: only a summary is printed")
    params = load_params_arg(args.params)
    redirect = contextlib.redirect_stdout(sys.stderr) if args.json else contextlib.nullcontext()
    with redirect:
        surf = compute_surface([v for _, v in speeds], [v for _, v in waves],
                               [v for _, v in depths], irregularity=args.irregularity,
                               seed=args.seed, params=params, mode=args.mode,
                               workers=args.workers, dask_address=args.dask,
                               use_cache=not args.no_cache, progress=not args.no_progress)
        if args.out is not None:
            surf.save(args.out)
        if args.plot is not None:
            from .plot_sweeps import plot_surface

            plot_surface(surf, args.plot, indices=plot_idx)
    if surf.diverged.any():
        _warn(f"{int(surf.diverged.sum())} run(s) diverged: their indices are missing (NaN/null)")
    if args.json:
        sys.stdout.write(json.dumps(surf.to_dict(), allow_nan=False) + "\n")
        return 0
    n = surf.diverged.size
    print(f"Response surface: {len(speeds)} speed(s) x {len(waves)} wavelength(s) x "
          f"{len(depths)} depth(s) = {n} runs ({surf.meta.get('n_cached_cells', 0)} of "
          f"{surf.meta.get('n_cells', 0)} cells from the cache; wall time "
          f"{surf.meta.get('wall_time_s', 0.0):.1f} s)")
    a = surf.index("car_body_acc_front")
    u = surf.index("wheel_unloading")
    print(f"Peak car-body acc. (front): {float(_nanmax(a)):.3g} m/s^2; peak unloading "
          f"{float(_nanmax(u)):.3g}; contact lost in {int(surf.contact_lost.sum())} run(s).")
    if args.out is not None:
        print(f"Surface written to {args.out}")
    if args.plot is not None:
        print(f"Figure written to {args.plot}")
    return 0


def _nanmax(a: np.ndarray):
    import numpy as np

    return np.nanmax(a) if np.isfinite(a).any() else float("nan")
