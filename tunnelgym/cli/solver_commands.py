"""The solver's commands: ``tunnelgym simulate`` (one run and its indices), ``tunnelgym params``
(the parameter set and the presets), and the sweeps ``tunnelgym thresholds`` and ``tunnelgym surface``.

Registration (in :data:`tunnelgym.cli.COMMANDS`): ``add_<command>_arguments`` with
``run_<command>`` and the ``<COMMAND>_HELP`` / ``<COMMAND>_DESCRIPTION`` texts; the sweeps can also
add their own sub-parser (:func:`add_thresholds_parser`, :func:`add_surface_parser`, each setting
``_run``). Errors in the input raise ``ValueError`` (the main CLI reports them with exit code 2).
Importing this module is cheap (the solver is imported when a command runs).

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
import os
import sys
from typing import TYPE_CHECKING, Any, Sequence

from ..json_output import json_safe
from ._common import EXIT_OK, CLIError, warn
from .options import (
    add_executor_args,
    add_params_argument,
    check_executor_args,
    finite_float,
    load_params_arg,
    nonneg_int,
    pos_int,
)

if TYPE_CHECKING:
    import numpy as np

__all__ = ["add_simulate_arguments", "run_simulate", "add_params_arguments", "run_params",
           "add_thresholds_parser", "add_thresholds_arguments", "run_thresholds",
           "add_surface_parser", "add_surface_arguments", "run_surface", "parse_list"]

SIMULATE_HELP = "simulate one car over a settlement trough and print the indices"
SIMULATE_DESCRIPTION = (
    "Simulate one car over a full-wave cosine settlement trough plus track irregularity and print the "
    "ride-comfort and running-safety indices (peaks after a 20 Hz low-pass) with their limits.")
PARAMS_HELP = "write or show the model parameter set (YAML), list the presets"
PARAMS_DESCRIPTION = (
    "Write the default parameter set to a YAML file (to edit and pass with --params), print a "
    "parameter set, or list the shipped parameter presets (--list-presets; a preset's name is "
    "accepted by every --params).")
#: --irregularity of simulate (its default, german-low, first); the sweeps' default is none
SIMULATE_IRREGULARITY_CHOICES = ("german-low", "german-high", "none")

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


# ----------------------------------------------------------------------------- simulate
# (summary key, label, display unit, scale from SI to the display unit); the keys are
# solver.indices.INDEX_NAMES, in that order
_TABLE_ROWS: tuple[tuple[str, str, str, float], ...] = (
    ("car_body_acc_front", "Car-body vertical acc. above front bogie", "m/s^2", 1.0),
    ("car_body_acc_centre", "Car-body vertical acc. at centre", "m/s^2", 1.0),
    ("car_body_acc_rear", "Car-body vertical acc. above rear bogie", "m/s^2", 1.0),
    ("car_body_roll_acc", "Car-body roll acc.", "rad/s^2", 1.0),
    ("car_body_lateral_acc", "Car-body lateral acc.", "m/s^2", 1.0),
    ("wheel_unloading", "Wheel unloading rate dP/P0", "-", 1.0),
    ("derailment_coefficient", "Derailment coefficient Q/P", "-", 1.0),
    ("wheelset_lateral_force", "Wheelset lateral force", "kN", 1e-3),
    ("wheel_load_max", "Wheel load, max", "kN", 1e-3),
    ("wheel_load_min", "Wheel load, min", "kN", 1e-3),
    ("sperling_vertical", "Sperling index, vertical (centre)", "-", 1.0),
    ("sperling_lateral", "Sperling index, lateral", "-", 1.0),
)


def _limits() -> dict[str, float]:
    from solver.indices import CAR_BODY_ACC_LIMIT_M_S2, DERAILMENT_COEFFICIENT_LIMIT, WHEEL_UNLOADING_LIMIT

    return {
        "car_body_acc_front": CAR_BODY_ACC_LIMIT_M_S2,
        "car_body_acc_centre": CAR_BODY_ACC_LIMIT_M_S2,
        "car_body_acc_rear": CAR_BODY_ACC_LIMIT_M_S2,
        "wheel_unloading": WHEEL_UNLOADING_LIMIT,
        "derailment_coefficient": DERAILMENT_COEFFICIENT_LIMIT,
    }


def add_simulate_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("run")
    g.add_argument("--speed", type=finite_float, required=True, metavar="KMH",
                   help="running speed (km/h, 5-400)")
    g.add_argument("--mode", choices=MODE_CHOICES, default="full",
                   help="full: vertical + lateral, flexible track-tunnel; vertical: vertical "
                        "plane only; rigid: rigid track with Hertz contact (default: full)")
    add_params_argument(g, "model parameters (`tunnelgym params --write FILE` writes a file to "
                           "edit)")
    s = p.add_argument_group("settlement (full-wave cosine trough)")
    s.add_argument("--wavelength", type=finite_float, required=True, metavar="M",
                   help="trough wavelength s (m)")
    s.add_argument("--depth", type=finite_float, required=True, metavar="M",
                   help="trough depth A (m, downward; 0 = no settlement)")
    s.add_argument("--centre", "--center", dest="centre", type=finite_float, default=0.0,
                   metavar="M", help="position of the trough centre along the line (m, default 0)")
    i = p.add_argument_group("track irregularity")
    ex = i.add_mutually_exclusive_group()
    ex.add_argument("--irregularity", choices=SIMULATE_IRREGULARITY_CHOICES, default=None,
                    help="random irregularity from the German spectrum (default: german-low)")
    ex.add_argument("--irregularity-csv", metavar="FILE",
                    help="measured irregularity: CSV with columns distance_m, left_vertical_m, "
                         "right_vertical_m, left_lateral_m, right_lateral_m (or *_mm)")
    i.add_argument("--seed", type=nonneg_int, default=0, metavar="N",
                   help="seed of the random irregularity sample (default 0: reproducible)")
    o = p.add_argument_group("output")
    o.add_argument("--json", action="store_true",
                   help="print one JSON object (SI units) instead of the table")
    o.add_argument("--plot", metavar="FILE",
                   help="save a figure of the histories (.png, .pdf or .svg)")


def _contact_loss_text(summary: dict[str, Any]) -> str:
    """Where and when contact was first lost, from a run summary with contact_lost True."""
    from solver.indices import CONTACT_LOSS_LOAD_N

    return (f"first at t = {summary['contact_lost_time_s']:.4g} s, x = "
            f"{summary['contact_lost_position_m']:.4g} m (wheelset {summary['contact_lost_wheelset']}, "
            f"{summary['contact_lost_side']} wheel; low-passed wheel load below "
            f"{CONTACT_LOSS_LOAD_N / 1e3:g} kN)")


def _format_table(summary: dict[str, Any], header: list[tuple[str, str]],
                  contact_lost: bool) -> str:
    from solver.indices import CAR_BODY_FILTER_HZ, UNDEFINED_WHEN_CONTACT_LOST, WHEEL_FORCE_FILTER_HZ

    limits = _limits()
    raw = summary.get("raw", {})

    def num(v: float | None, scale: float) -> str:
        if v is None or not math.isfinite(v):
            return "n/a"
        return f"{v * scale:.4g}"

    rows = [("Index", "Peak", "Raw peak", "Unit", "Limit", "Status")]
    n_exceeded = 0
    for key, label, unit, scale in _TABLE_ROWS:
        if key not in summary:
            continue
        v = summary[key]
        undefined = contact_lost and key in UNDEFINED_WHEN_CONTACT_LOST
        lim = limits.get(key)
        status = ""
        if lim is not None:
            # an undefined index where contact is lost: running safety is not met
            bad = v is None or not math.isfinite(v) or v > lim
            n_exceeded += bad
            status = "EXCEEDED" if bad else "ok"
        peak = "undefined (contact lost)" if undefined else num(v, scale)
        raw_peak = ("undefined" if undefined else num(raw.get(key), scale)) if key in raw else ""
        rows.append((label, peak, raw_peak, unit, "" if lim is None else f"{lim:g}", status))
    widths = [max(len(r[c]) for r in rows) for c in range(len(rows[0]))]
    right = {1, 2, 4}

    def fmt(r: Sequence[str]) -> str:
        cells = [r[c].rjust(widths[c]) if c in right else r[c].ljust(widths[c])
                 for c in range(len(r))]
        return "  ".join(cells).rstrip()

    kw = max(len(k) for k, _ in header)
    lines = [f"{k.ljust(kw)} : {v}" for k, v in header]
    lines.append("")
    lines.append(fmt(rows[0]))
    lines.append("  ".join("-" * w for w in widths))
    lines.extend(fmt(r) for r in rows[1:])
    lines.append("")
    lines.append(f"Peaks after a zero-phase low-pass: car body {CAR_BODY_FILTER_HZ:g} Hz, "
                 f"wheel forces {WHEEL_FORCE_FILTER_HZ:g} Hz; raw = unfiltered.")
    lines.append("Limits: car-body vertical acc. (comfort), wheel unloading and Q/P (safety).")
    if n_exceeded:
        lines.append(f"{n_exceeded} limit(s) EXCEEDED.")
    else:
        lines.append("All limits met.")
    if contact_lost:
        lines.append(f"WARNING: a wheel lost contact, {_contact_loss_text(summary)}: the "
                     "unloading is 1 and Q/P undefined; running safety is not met.")
    return "\n".join(lines)


def run_simulate(args: argparse.Namespace) -> int:
    from solver.simulate import cosine_trough, simulate

    # Check everything cheap before the (seconds-long) simulation.
    if args.plot is not None:
        from ..plotting import check_plot_path

        check_plot_path(args.plot)
    params = load_params_arg(args.params)
    trough = cosine_trough(args.wavelength, args.depth, args.centre)
    if args.irregularity_csv is not None:
        from solver.irregularity import read_irregularity_csv

        irregularity: Any = read_irregularity_csv(args.irregularity_csv)
        irr_label = f"measured ({args.irregularity_csv})"
        seed = None
    else:
        irregularity = args.irregularity or "german-low"
        irr_label = irregularity
        seed = args.seed if irregularity != "none" else None
        if irregularity != "none":
            irr_label += f" (seed {seed})"
    if trough.is_zero() and irregularity == "none":
        warn("no settlement (--depth 0) and no irregularity: the track is perfectly smooth")

    # In --json mode nothing but the JSON object may reach stdout.
    redirect = contextlib.redirect_stdout(sys.stderr) if args.json else contextlib.nullcontext()
    with redirect:
        result = simulate(args.speed, settlement=trough, irregularity=irregularity, seed=seed,
                          params=params, mode=args.mode)
        if args.irregularity_csv is not None:
            x_run = result.excitation.x_m
            x_irr = irregularity.x_m
            if x_irr[0] > x_run[0] + 1e-9 or x_irr[-1] < x_run[-1] - 1e-9:
                warn(f"the irregularity CSV covers x = {x_irr[0]:g} .. {x_irr[-1]:g} m but the "
                      f"run needs {x_run[0]:g} .. {x_run[-1]:g} m: zero irregularity outside")
            # the profile is tapered in over simulation.taper_m: nonzero at the start only with
            # taper_m = 0
            exc = result.excitation
            start = max(abs(exc.vertical_left_m[0] - exc.rail_settlement_m[0]),
                        abs(exc.vertical_right_m[0] - exc.rail_settlement_m[0]),
                        abs(exc.lateral_left_m[0]), abs(exc.lateral_right_m[0]))
            if start > 1e-5:
                warn(f"the measured irregularity is {start * 1e3:.3g} mm at the start of the run "
                      f"(x = {x_run[0]:g} m) and is applied without a taper "
                      "(simulation.taper_m = 0): expect a start-up transient in the indices "
                      "(set taper_m > 0, or taper the profile to zero over the first ~10 m)")
        if result.contact_lost:
            warn(f"a wheel lost contact during the run, {_contact_loss_text(result.summary())}")
        if args.plot is not None:
            from ..plotting import plot_simulation

            plot_simulation(result, args.plot, trough=trough)

    summary = result.summary()
    if args.json:
        summary["inputs"] = {
            "speed_kmh": args.speed, "wavelength_m": args.wavelength, "depth_m": args.depth,
            "centre_m": args.centre, "irregularity": (
                "csv" if args.irregularity_csv is not None else irregularity),
            "irregularity_csv": args.irregularity_csv, "seed": seed, "mode": args.mode,
            "params": args.params, "plot": args.plot,
        }
        sys.stdout.write(json.dumps(json_safe(summary), allow_nan=False) + "\n")
        return EXIT_OK

    trough_label = ("none (depth 0)" if trough.is_zero() else
                    f"cosine, wavelength {args.wavelength:g} m, depth {args.depth * 1e3:g} mm, "
                    f"centre {args.centre:g} m")
    header = [
        ("Speed", f"{result.speed_kmh:g} km/h"),
        ("Mode", result.mode),
        ("Settlement", trough_label),
        ("Irregularity", irr_label),
        ("Parameters", args.params or "defaults"),
        ("Simulated", f"{result.simulated_time_s:.3f} s "
                      f"(front wheelset x = {result.position_m[0]:g} .. "
                      f"{result.position_m[-1]:.4g} m)"),
        ("Wall time", f"{result.wall_time_s:.2f} s"),
        ("Contact", f"LOST, {_contact_loss_text(summary)}" if result.contact_lost
         else "kept throughout"),
    ]
    print(_format_table(summary, header, result.contact_lost))
    if args.plot is not None:
        print(f"\nFigure written to {args.plot}")
    return EXIT_OK


# ----------------------------------------------------------------------------- params
def add_params_arguments(p: argparse.ArgumentParser) -> None:
    ex = p.add_mutually_exclusive_group(required=True)
    ex.add_argument("--write", metavar="FILE",
                    help="write the parameter set (defaults, or --params) to a YAML file "
                         "to edit")
    ex.add_argument("--show", action="store_true", help="print the parameter set as YAML")
    ex.add_argument("--list-presets", action="store_true",
                    help="list the parameter presets shipped with the package (name, "
                         "description, file): each name is accepted by every --params")
    add_params_argument(p, "the parameter set to write or show (validated)")


def _list_presets() -> int:
    import textwrap

    from solver.presets import list_presets

    sys.stdout.write("Parameter presets (pass the name as --params NAME to simulate, thresholds, "
                     "surface, params, calibrate, sensitivity):\n")
    for name, description, path in list_presets():
        sys.stdout.write(f"\n{name}\n")
        sys.stdout.write(textwrap.fill(description, width=96, initial_indent="    ",
                                       subsequent_indent="    ") + "\n")
        sys.stdout.write(f"    file: {path}\n")
    return EXIT_OK


def run_params(args: argparse.Namespace) -> int:
    import yaml

    from solver.params import params_to_dict, save_params

    if args.list_presets:
        if args.params is not None:
            raise CLIError(f"--list-presets takes no --params (got --params {args.params!r}): "
                           "use --show --params NAME to print a preset")
        return _list_presets()
    params = load_params_arg(args.params)
    if args.write is not None:
        if os.path.isdir(args.write):
            raise CLIError(f"--write {args.write!r} is a directory: give a file name")
        try:
            save_params(params, args.write)
        except OSError as exc:
            raise CLIError(f"cannot write {args.write!r}: {exc.strerror or exc}") from None
        print(f"Parameters written to {args.write} (SI units; edit and pass with --params)",
              file=sys.stderr)
        return EXIT_OK
    sys.stdout.write(f"# tunnelgym parameters ({args.params or 'defaults'}), SI units\n")
    sys.stdout.write(yaml.safe_dump(params_to_dict(params), sort_keys=False))
    return EXIT_OK


# ----------------------------------------------------------------------------- thresholds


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
        warn("--seeds is ignored with --irregularity none (the runs are deterministic)")
    if args.plot is not None:
        from ..plotting import check_plot_path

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
            from ..plot_sweeps import plot_threshold_table

            plot_threshold_table(table, args.plot, speed_labels=sl)
    divs = sum(len(c.diverged_depths) for c in table.cells)
    if divs:
        warn(f"{divs} run(s) diverged (SolverDivergenceError); they count as exceeding every "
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
        from ..plotting import check_plot_path

        check_plot_path(args.plot)
    if args.out is None and args.plot is None and not args.json:
        warn("no --out, --plot or --json: only a summary is printed")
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
            from ..plot_sweeps import plot_surface

            plot_surface(surf, args.plot, indices=plot_idx)
    if surf.diverged.any():
        warn(f"{int(surf.diverged.sum())} run(s) diverged: their indices are missing (NaN/null)")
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
