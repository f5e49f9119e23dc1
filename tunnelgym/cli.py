"""Command-line interface: ``tunnelgym <command> [options]``.

Commands are registered in :data:`COMMANDS` (name -> :class:`Command`: a help line, a function
that adds the command's arguments to its sub-parser and a function that runs it and returns the
exit code). To add a command, write ``_add_<name>_args(parser)`` and ``_cmd_<name>(args)`` and
add one entry to the table.

Exit codes: 0 success, 2 bad input (argument, parameter file, CSV, ``ValueError`` raised by the
solver), 3 the integration diverged (:class:`solver.exceptions.SolverDivergenceError`),
130 interrupted (Ctrl-C: the worker processes are stopped; a sweep, ``calibrate`` and
``sensitivity`` keep every finished cell, evaluation or sample chunk in their result cache and say
so, ``evaluate`` and ``bench`` print the episodes that finished). Errors
print ``tunnelgym: error: ...`` on stderr, never a traceback.
With ``--json`` stdout carries exactly one JSON object; warnings go to stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from .cli_types import add_params_argument, load_params_arg, nonneg_int
from .json_output import json_safe as _json_safe

PROG = "tunnelgym"

EXIT_OK = 0
EXIT_USAGE = 2
EXIT_DIVERGED = 3
EXIT_INTERRUPTED = 130

IRREGULARITY_CHOICES = ("german-low", "german-high", "none")
MODE_CHOICES = ("full", "vertical", "rigid")


class CLIError(Exception):
    """A user error detected by the CLI itself (reported like a ValueError: exit code 2)."""


def _warn(message: str) -> None:
    print(f"{PROG}: warning: {message}", file=sys.stderr)


# ----------------------------------------------------------------------------- shared helpers
#: ModelParams of a --params value (defaults, YAML file or preset name): the shared resolver
_load_params = load_params_arg


def _finite_float(text: str) -> float:
    """argparse type: a finite float (the solver checks the ranges and names the parameter)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is out of range: must be finite")
    return v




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


def _add_simulate_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("run")
    g.add_argument("--speed", type=_finite_float, required=True, metavar="KMH",
                   help="running speed (km/h, 5-400)")
    g.add_argument("--mode", choices=MODE_CHOICES, default="full",
                   help="full: vertical + lateral, flexible track-tunnel; vertical: vertical "
                        "plane only; rigid: rigid track with Hertz contact (default: full)")
    add_params_argument(g, "model parameters (`tunnelgym params --write FILE` writes a file to "
                           "edit)")
    s = p.add_argument_group("settlement (full-wave cosine trough)")
    s.add_argument("--wavelength", type=_finite_float, required=True, metavar="M",
                   help="trough wavelength s (m)")
    s.add_argument("--depth", type=_finite_float, required=True, metavar="M",
                   help="trough depth A (m, downward; 0 = no settlement)")
    s.add_argument("--centre", "--center", dest="centre", type=_finite_float, default=0.0,
                   metavar="M", help="position of the trough centre along the line (m, default 0)")
    i = p.add_argument_group("track irregularity")
    ex = i.add_mutually_exclusive_group()
    ex.add_argument("--irregularity", choices=IRREGULARITY_CHOICES, default=None,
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


def _cmd_simulate(args: argparse.Namespace) -> int:
    from solver.simulate import cosine_trough, simulate

    # Check everything cheap before the (seconds-long) simulation.
    if args.plot is not None:
        from .plotting import check_plot_path

        check_plot_path(args.plot)
    params = _load_params(args.params)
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
        _warn("no settlement (--depth 0) and no irregularity: the track is perfectly smooth")

    # In --json mode nothing but the JSON object may reach stdout.
    redirect = contextlib.redirect_stdout(sys.stderr) if args.json else contextlib.nullcontext()
    with redirect:
        result = simulate(args.speed, settlement=trough, irregularity=irregularity, seed=seed,
                          params=params, mode=args.mode)
        if args.irregularity_csv is not None:
            x_run = result.excitation.x_m
            x_irr = irregularity.x_m
            if x_irr[0] > x_run[0] + 1e-9 or x_irr[-1] < x_run[-1] - 1e-9:
                _warn(f"the irregularity CSV covers x = {x_irr[0]:g} .. {x_irr[-1]:g} m but the "
                      f"run needs {x_run[0]:g} .. {x_run[-1]:g} m: zero irregularity outside")
            # the profile is tapered in over simulation.taper_m: nonzero at the start only with
            # taper_m = 0
            exc = result.excitation
            start = max(abs(exc.vertical_left_m[0] - exc.rail_settlement_m[0]),
                        abs(exc.vertical_right_m[0] - exc.rail_settlement_m[0]),
                        abs(exc.lateral_left_m[0]), abs(exc.lateral_right_m[0]))
            if start > 1e-5:
                _warn(f"the measured irregularity is {start * 1e3:.3g} mm at the start of the run "
                      f"(x = {x_run[0]:g} m) and is applied without a taper "
                      "(simulation.taper_m = 0): expect a start-up transient in the indices "
                      "(set taper_m > 0, or taper the profile to zero over the first ~10 m)")
        if result.contact_lost:
            _warn(f"a wheel lost contact during the run, {_contact_loss_text(result.summary())}")
        if args.plot is not None:
            from .plotting import plot_simulation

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
        sys.stdout.write(json.dumps(_json_safe(summary), allow_nan=False) + "\n")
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
def _add_params_args(p: argparse.ArgumentParser) -> None:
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


def _cmd_params(args: argparse.Namespace) -> int:
    import yaml

    from solver.params import params_to_dict, save_params

    if args.list_presets:
        if args.params is not None:
            raise CLIError(f"--list-presets takes no --params (got --params {args.params!r}): "
                           "use --show --params NAME to print a preset")
        return _list_presets()
    params = _load_params(args.params)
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


# ----------------------------------------------------------------------------- registry
from . import cli_agents as _agents  # noqa: E402  (light module: heavy imports are lazy)
from . import cli_bench as _bench  # noqa: E402
from . import cli_calibrate as _calibrate  # noqa: E402  (solver/SALib imported when run)
from . import cli_curves as _curves  # noqa: E402
from . import cli_optimise as _optimise  # noqa: E402
from . import cli_sweeps as _sweeps  # noqa: E402
from . import cli_train as _train  # noqa: E402
from . import cli_whatif as _whatif  # noqa: E402  (light module: agents imported when run)


@dataclass(frozen=True)
class Command:
    """One subcommand: help text, argument definition, runner returning the exit code."""

    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    description: str | None = None


COMMANDS: dict[str, Command] = {
    "simulate": Command(
        help="simulate one car over a settlement trough and print the indices",
        add_arguments=_add_simulate_args, run=_cmd_simulate,
        description="Simulate one car over a full-wave cosine settlement trough plus track "
                    "irregularity and print the ride-comfort and running-safety indices "
                    "(peaks after a 20 Hz low-pass) with their limits."),
    "params": Command(
        help="write or show the model parameter set (YAML), list the presets",
        add_arguments=_add_params_args, run=_cmd_params,
        description="Write the default parameter set to a YAML file (to edit and pass with "
                    "--params), print a parameter set, or list the shipped parameter presets "
                    "(--list-presets; a preset's name is accepted by every --params)."),
    "thresholds": Command(
        help=_sweeps.THRESHOLDS_HELP, add_arguments=_sweeps.add_thresholds_arguments,
        run=_sweeps.run_thresholds, description=_sweeps.THRESHOLDS_DESCRIPTION),
    "surface": Command(
        help=_sweeps.SURFACE_HELP, add_arguments=_sweeps.add_surface_arguments,
        run=_sweeps.run_surface, description=_sweeps.SURFACE_DESCRIPTION),
    "evaluate": Command(
        help=_agents.EVALUATE_HELP, add_arguments=_agents.add_evaluate_arguments,
        run=_agents.run_evaluate, description=_agents.EVALUATE_DESCRIPTION),
    "whatif": Command(
        help=_whatif.WHATIF_HELP, add_arguments=_whatif.add_whatif_arguments,
        run=_whatif.run_whatif, description=_whatif.WHATIF_DESCRIPTION),
    "train": Command(
        help=_train.TRAIN_HELP, add_arguments=_train.add_train_arguments,
        run=_train.run_train, description=_train.TRAIN_DESCRIPTION),
    "bench": Command(
        help=_bench.BENCH_HELP, add_arguments=_bench.add_bench_arguments,
        run=_bench.run_bench, description=_bench.BENCH_DESCRIPTION),
    "optimise": Command(
        help=_optimise.OPTIMISE_HELP, add_arguments=_optimise.add_optimise_arguments,
        run=_optimise.run_optimise, description=_optimise.OPTIMISE_DESCRIPTION),
    "curves": Command(
        help=_curves.CURVES_HELP, add_arguments=_curves.add_curves_arguments,
        run=_curves.run_curves, description=_curves.CURVES_DESCRIPTION),
    "calibrate": Command(
        help=_calibrate.CALIBRATE_HELP, add_arguments=_calibrate.add_calibrate_arguments,
        run=_calibrate.run_calibrate, description=_calibrate.CALIBRATE_DESCRIPTION),
    "sensitivity": Command(
        help=_calibrate.SENSITIVITY_HELP, add_arguments=_calibrate.add_sensitivity_arguments,
        run=_calibrate.run_sensitivity, description=_calibrate.SENSITIVITY_DESCRIPTION),
}


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors print as ``tunnelgym: error: ...`` (exit code 2)."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"{PROG}: error: {message}\n")


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("tunnelgym")
    except Exception:  # not installed (e.g. run from a source tree)
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, allow_abbrev=False, description="Vehicle-track-tunnel dynamics under shield-tunnel "
                     "settlement.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, cmd in COMMANDS.items():
        sp = sub.add_parser(name, help=cmd.help, description=cmd.description or cmd.help,
                            allow_abbrev=False)
        cmd.add_arguments(sp)
        sp.set_defaults(_run=cmd.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``tunnelgym`` console script; returns the exit code."""
    try:
        try:
            args = build_parser().parse_args(argv)
        except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
            code = exc.code
            return code if isinstance(code, int) else (0 if code is None else EXIT_USAGE)
        from solver.exceptions import SolverDivergenceError

        try:
            return int(args._run(args))
        except SolverDivergenceError as exc:
            print(f"{PROG}: error: {exc}", file=sys.stderr)
            return EXIT_DIVERGED
        except (ValueError, CLIError) as exc:
            print(f"{PROG}: error: {exc}", file=sys.stderr)
            return EXIT_USAGE
        except BrokenPipeError:  # e.g. `tunnelgym params --show | head`
            with contextlib.suppress(Exception):
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, sys.stdout.fileno())
            return 1
        except OSError as exc:
            name = f" {exc.filename!r}" if getattr(exc, "filename", None) else ""
            print(f"{PROG}: error: cannot access{name}: {exc.strerror or exc}", file=sys.stderr)
            return EXIT_USAGE
    except KeyboardInterrupt as exc:  # a sweep's says what it kept (solver.sweeps.driver.SweepInterrupted)
        print(f"{PROG}: interrupted" + (f": {exc}" if str(exc) else ""), file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
