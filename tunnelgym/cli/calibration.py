"""Calibration commands of the CLI: ``tunnelgym calibrate`` and ``tunnelgym sensitivity``.

Registration (in :data:`tunnelgym.cli.COMMANDS`): :func:`add_calibrate_arguments` / :func:`run_calibrate`
and :func:`add_sensitivity_arguments` / :func:`run_sensitivity` in the command table. Errors
in the input raise ``ValueError`` (exit code 2), every one of them before any simulation.
Importing this module is cheap (the solver and SALib are imported when a command runs).

``calibrate --json`` and ``sensitivity --json`` print exactly one JSON object (the
``to_dict()`` of :class:`solver.calibration.CalibrationResult` /
:class:`solver.sensitivity.SensitivityResult`); progress and warnings go to stderr. Its
``result_cache`` (``hits``, ``tasks``, ``directory``) says how many of the run's evaluations (or
sample chunks) came from the on-disk result cache; ``--no-cache`` neither reads nor writes it.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import shlex
import sys
from pathlib import Path
from typing import Any

from .options import (
    add_executor_args,
    add_params_argument,
    check_executor_args,
    load_params_arg,
    nonneg_int,
    pos_int,
)
from .solver_commands import parse_list

__all__ = ["CALIBRATE_HELP", "CALIBRATE_DESCRIPTION", "add_calibrate_arguments", "run_calibrate",
           "SENSITIVITY_HELP", "SENSITIVITY_DESCRIPTION", "add_sensitivity_arguments",
           "run_sensitivity", "load_params_or_preset"]

CALIBRATE_HELP = "fit model parameters to a threshold table or to measured peaks"
CALIBRATE_DESCRIPTION = (
    "Fit the named parameters (--fit section.field,...) to a target file (a threshold table "
    "in the `thresholds --json` shape, or observations: speed, settlement, irregularity, index, "
    "measured value) by bounded least squares on log residuals (scipy least_squares), the fast "
    "evaluator in the loop and the full solver confirming the fitted set. Prints the fit before "
    "and after, the estimates with approximate 95 % intervals and their correlation, and "
    "writes the fitted parameter file (--out, the --params format). Every model evaluation is "
    "cached on disk as it returns ($TUNNELGYM_CACHE_DIR or ~/.cache/tunnelgym): the same command "
    "run again, e.g. after Ctrl-C, computes only the missing ones and gives the same fit.")
SENSITIVITY_HELP = "global sensitivity (Sobol', Morris) of thresholds or indices to parameters"
SENSITIVITY_DESCRIPTION = (
    "Vary parameters uniformly within NAME=LO:HI and compute the global sensitivity (SALib) of "
    "the comfort and safety threshold depths over a speed x wavelength grid, or of peak indices "
    "at --depth: Sobol' first-order and total indices, or Morris mu* and sigma, with 95 % "
    "confidence half-widths; a table and a bar chart (--plot). The samples run on the same "
    "executor as the thresholds (local processes or --dask), in chunks cached on disk as each "
    "returns ($TUNNELGYM_CACHE_DIR or ~/.cache/tunnelgym): the same command run again, e.g. "
    "after Ctrl-C, evaluates only the missing chunks and gives the same indices.")


def _warn(msg: str) -> None:
    print(f"tunnelgym: warning: {msg}", file=sys.stderr)


#: the shared ``--params`` resolver (:func:`tunnelgym.cli.options.load_params_arg`), by its old name
load_params_or_preset = load_params_arg


def _names(text: str, option: str) -> list[str]:
    items = [t.strip() for t in str(text).split(",")]
    if not text or any(not t for t in items):
        raise ValueError(f"{option} {text!r} is not a comma-separated list of parameter names "
                         "(e.g. vehicle.secondary_kz_N_m,vehicle.secondary_cz_Ns_m)")
    return items


def _check_executor(args: argparse.Namespace) -> None:
    if args.workers is not None and args.workers < 1:  # (argparse takes only >= 1; callers may not)
        raise ValueError(f"--workers={args.workers} is out of range: must be >= 1")
    check_executor_args(args)


def _check_out(path: str, option: str, suffixes: tuple[str, ...]) -> None:
    p = Path(path)
    if p.suffix.lower() not in suffixes:
        raise ValueError(f"{option} {path!r} is out of range: its name must end in "
                         f"{' or '.join(suffixes)}")
    if p.is_dir():
        raise ValueError(f"{option} {path!r} is a directory: give a file name")
    for parent in p.absolute().parents:
        if parent.exists():
            if not parent.is_dir() or not os.access(parent, os.W_OK):
                raise ValueError(f"{option} {path!r}: directory {str(parent)!r} is not writable")
            break


# ============================================================================ calibrate
def add_calibrate_arguments(p: argparse.ArgumentParser) -> None:
    t = p.add_argument_group("target and fit")
    t.add_argument("--target", required=True, metavar="FILE",
                   help="target file: threshold table (.json/.yaml, the `thresholds --json` "
                        "shape) or observations (.yaml/.json list, or .csv); see "
                        "solver/targets.py for the format")
    t.add_argument("--fit", required=True, metavar="NAME,...",
                   help="comma-separated parameters to fit, e.g. "
                        "vehicle.secondary_kz_N_m,vehicle.secondary_cz_Ns_m")
    t.add_argument("--bounds", action="extend", nargs="+", default=[], metavar="NAME=LO:HI",
                   help="bounds of fitted parameters (default: start value / 10 .. x 10, kept "
                        "inside the parameter's valid range)")
    t.add_argument("--max-depth", type=float, default=None, metavar="M",
                   help="threshold tables: the depth range studied (a null cell = not reached "
                        "below it; default: the file's max_depth_m, else the deepest depth the "
                        "table reports)")
    m = p.add_argument_group("model")
    add_params_argument(m, "start from this parameter set")
    m.add_argument("--mode", choices=("fast", "full"), default="fast",
                   help="model in the fitting loop: fast (default; the linearised FFT "
                        "evaluator) or full (the time-domain solver: slow)")
    m.add_argument("--no-confirm", action="store_true",
                   help="skip the full-solver confirmation of the fitted set")
    m.add_argument("--tol", type=float, default=1e-3, metavar="M",
                   help="full-solver threshold tolerance (m, default 0.001)")
    m.add_argument("--max-evaluations", type=pos_int, default=60, metavar="N",
                   help="at most N residual evaluations of the optimizer (default 60)")
    r = p.add_argument_group("run")
    add_executor_args(r, "evaluations", cache=True)
    o = p.add_argument_group("output")
    o.add_argument("--out", required=True, metavar="FITTED.yaml",
                   help="write the fitted parameter set (complete, the --params format)")
    o.add_argument("--only-fitted", action="store_true",
                   help="write only the fitted values to --out (every other parameter then "
                        "takes its default; not with --params)")
    o.add_argument("--plot", metavar="FILE",
                   help="figure: target vs model before and after (.png, .pdf, .svg)")
    o.add_argument("--json", action="store_true",
                   help="print one JSON object (estimates, intervals, correlation, fit per "
                        "item) instead of the tables")


def _command(args: argparse.Namespace) -> str:
    parts = ["tunnelgym", "calibrate", "--target", args.target, "--fit", args.fit]
    if args.bounds:
        parts += ["--bounds"] + list(args.bounds)
    for opt, val in (("--max-depth", args.max_depth), ("--params", args.params)):
        if val is not None:
            parts += [opt, str(val)]
    if args.mode != "fast":
        parts += ["--mode", args.mode]
    parts += ["--out", args.out] + (["--only-fitted"] if args.only_fitted else [])
    return " ".join(shlex.quote(str(x)) for x in parts)


def run_calibrate(args: argparse.Namespace) -> int:
    """Run ``tunnelgym calibrate``; returns the exit code (ValueError on bad input)."""
    from solver import param_space as ps
    from solver.calibration import calibrate, prepare_fit, write_fitted
    from solver.targets import check_target_mode, load_target

    _check_executor(args)
    fit = _names(args.fit, "--fit")
    bounds = {}
    for b in args.bounds:
        name, lo, hi = ps.parse_bound(b)
        if name in bounds:
            raise ValueError(f"--bounds: parameter {name!r} is given twice")
        bounds[name] = (lo, hi)
    if args.max_depth is not None and not (math.isfinite(args.max_depth) and args.max_depth > 0):
        raise ValueError(f"--max-depth={args.max_depth} is out of range: must be > 0")
    if not (math.isfinite(args.tol) and 1e-6 <= args.tol <= 0.05):
        raise ValueError(f"--tol={args.tol} is out of range: must be >= 1e-06 and <= 0.05 m")
    _check_out(args.out, "--out", (".yaml", ".yml"))
    if args.only_fitted and args.params is not None:
        raise ValueError("--only-fitted writes the fitted values on top of the defaults: with "
                         "--params the start set's other values would be lost (drop one)")
    if args.plot is not None:
        from ..plotting import check_plot_path

        check_plot_path(args.plot)
    params = load_params_arg(args.params)
    target = load_target(args.target, max_depth_m=args.max_depth)
    check_target_mode(target, args.mode)
    prepare_fit(params, fit, bounds)  # names, values and bounds checked before any run
    redirect = contextlib.redirect_stdout(sys.stderr) if args.json else contextlib.nullcontext()
    with redirect:
        result = calibrate(target, fit, bounds, params=params, mode=args.mode,
                           confirm=not args.no_confirm, tol_m=args.tol,
                           max_nfev=args.max_evaluations, workers=args.workers,
                           dask_address=args.dask, progress=not args.no_progress,
                           use_cache=not args.no_cache)
        write_fitted(result, args.out, command=_command(args), only_fitted=args.only_fitted)
        if args.plot is not None:
            plot_calibration(result, args.plot)
    for w in result.warnings:
        _warn(w)
    if args.json:
        d = result.to_dict()
        d["out"] = args.out
        d["plot"] = args.plot
        sys.stdout.write(json.dumps(_json_safe(d), allow_nan=False) + "\n")
        return 0
    text = result.format_text()
    # the warnings went to stderr already; keep the tables on stdout
    print("\n".join(line for line in text.splitlines() if not line.startswith("WARNING: ")))
    print(f"\nFitted parameters written to {args.out} (pass with --params)")
    if args.plot is not None:
        print(f"Figure written to {args.plot}")
    return 0


def _json_safe(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


# ----------------------------------------------------------------------------- figures
def _figure(w: float, h: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Any, path: str) -> None:
    from solver.atomic_io import atomic_write_bytes

    from ..plotting import check_plot_path

    p, fmt = check_plot_path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=150)
    atomic_write_bytes(p, buf.getvalue())


def plot_calibration(result: Any, path: str) -> None:
    """Target vs model before and after the fit (and the full solver's fitted values)."""
    import numpy as np

    from solver.targets import ThresholdTarget

    t = result.target
    series = [("before", result.before, dict(ls="--", color="0.55")),
              ("after (fast)" if result.mode == "fast" else "after", result.after,
               dict(ls="-")),
              ("after (full solver)", result.confirmed, dict(ls="none", marker="x"))]
    if isinstance(t, ThresholdTarget):
        groups = t.groups
        fig = _figure(6.0 * len(groups), 4.2)
        axes = fig.subplots(1, len(groups), squeeze=False)[0]
        colors = ["C0", "C1", "C2", "C3", "C4", "C5", "C6", "C7"]
        bound = t.null_bound_m
        for ax, g in zip(axes, groups):
            for k, v in enumerate(t.speeds_kmh):
                idx = [i for i, c in enumerate(t.cells) if c.group == g and c.speed_kmh == v]
                idx.sort(key=lambda i: t.cells[i].wavelength_m)
                w = np.array([t.cells[i].wavelength_m for i in idx])
                col = colors[k % len(colors)]
                tv = np.array([np.nan if t.cells[i].depth_m is None else t.cells[i].depth_m
                               for i in idx])
                ax.plot(w, tv, "o", color=col, label=f"target {v:g} km/h")
                nul = np.isnan(tv)
                if nul.any() and bound is not None:
                    ax.plot(w[nul], np.full(nul.sum(), bound), "^", mfc="none", color=col)
                for name, q, style in series:
                    if q is None:
                        continue
                    y = np.array([np.nan if q.values[i] is None else q.values[i] for i in idx])
                    st = dict(style)
                    if name != "before":
                        st["color"] = col
                    ax.plot(w, y, label=f"{name} {v:g} km/h" if k == 0 or name != "before"
                            else None, **st)
            if bound is not None:
                ax.axhline(bound, color="0.7", lw=0.8, ls=":")
            ax.set_xlabel("trough wavelength (m)")
            ax.set_ylabel(f"{g} threshold depth (m)")
            ax.set_title(f"{g}: target (o; ^ = null, above {bound:g} m)" if bound else g,
                         fontsize=9)
            ax.legend(fontsize=6, ncol=2)
            ax.grid(alpha=0.3)
    else:
        fig = _figure(5.5, 5.0)
        ax = fig.subplots()
        tv = t.values
        for name, q, style in series:
            if q is None:
                continue
            y = np.array([np.nan if v is None else v for v in q.values])
            st = dict(style)
            st["ls"] = "none"
            st.setdefault("marker", "o" if name.startswith("after") else "s")
            ax.plot(tv, y, label=name, **st)
        lo, hi = float(np.nanmin(tv)) / 1.5, float(np.nanmax(tv)) * 1.5
        ax.plot([lo, hi], [lo, hi], color="k", lw=0.8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("measured (SI)")
        ax.set_ylabel("model (SI)")
        ax.set_title("observations: model vs measured", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3, which="both")
    fig.suptitle("tunnelgym calibrate: " + ", ".join(e.name for e in result.estimates),
                 fontsize=9)
    _save(fig, path)


def plot_sensitivity(result: Any, path: str) -> None:
    """Bar chart per output: S1 and ST (Sobol') or mu* and sigma (Morris), with 95 % bars."""
    import numpy as np

    outs = result.outputs
    n = len(outs)
    cols = min(n, 3)
    rows = int(math.ceil(n / cols))
    fig = _figure(4.2 * cols + 1.0, 3.2 * rows + 0.6)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    names = result.names
    x = np.arange(len(names))
    for ax, o in zip(axes, outs):
        ind = result.indices[o]
        if result.method == "sobol":
            bars = (("S1", "S1_conf", "first order"), ("ST", "ST_conf", "total"))
            top = float(np.nanmax([ind["S1"] + ind["S1_conf"], ind["ST"] + ind["ST_conf"]]))
            ax.set_ylim(min(0.0, float(np.nanmin(ind["S1"] - ind["S1_conf"]))) - 0.02,
                        max(1.05, top + 0.05))
        else:
            bars = (("mu_star", "mu_star_conf", "mu*"), ("sigma", None, "sigma"))
        for k, (key, conf, label) in enumerate(bars):
            err = None if conf is None else ind[conf]
            ax.bar(x + (k - 0.5) * 0.38, ind[key], 0.38, yerr=err, capsize=3, label=label)
        ax.set_xticks(x)
        ax.set_xticklabels([s.split(".", 1)[-1] for s in names], rotation=30, ha="right",
                           fontsize=7)
        ax.set_title(f"{o}", fontsize=8)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3, axis="y")
    for ax in axes[n:]:
        ax.set_visible(False)
    what = "Sobol' indices (95 % bars)" if result.method == "sobol" else "Morris (95 % bars)"
    fig.suptitle(f"tunnelgym sensitivity: {what}, {result.n_evaluations} runs", fontsize=9)
    _save(fig, path)


# ============================================================================ sensitivity
def add_sensitivity_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("grid and outputs")
    g.add_argument("--speeds", required=True, metavar="KMH,...",
                   help="comma-separated speeds (km/h), e.g. 80,90,100,110")
    g.add_argument("--wavelengths", required=True, metavar="M,...",
                   help="comma-separated trough wavelengths (m), e.g. 10,20,40,80")
    g.add_argument("--outputs", default="comfort,safety", metavar="NAME,...",
                   help="comfort, safety (threshold depths) and/or peak index names (with "
                        "--depth); default comfort,safety")
    g.add_argument("--depth", type=float, default=None, metavar="M",
                   help="trough depth (m) of the index outputs")
    g.add_argument("--per-cell", action="store_true",
                   help="one output per grid cell instead of the geometric mean over the grid")
    v = p.add_argument_group("parameters")
    v.add_argument("--vary", action="extend", nargs="+", required=True, metavar="NAME=LO:HI",
                   help="parameter and uniform range, e.g. vehicle.secondary_kz_N_m=2e5:6e5 "
                        "(repeat or list several)")
    add_params_argument(v, "base parameter set; the varied values replace its own")
    v.add_argument("--mode", choices=("fast", "full"), default="fast",
                   help="fast (default) or full solver")
    s = p.add_argument_group("method")
    s.add_argument("--method", choices=("sobol", "morris"), default="sobol",
                   help="sobol (default: first-order and total indices) or morris (screening)")
    s.add_argument("--samples", type=pos_int, default=None, metavar="N",
                   help="Sobol' base sample N (a power of 2, default 64: N (D + 2) runs) or "
                        "Morris trajectories (default 10: N (D + 1) runs)")
    s.add_argument("--levels", type=pos_int, default=4, metavar="P",
                   help="Morris grid levels (even, default 4)")
    s.add_argument("--seed", type=nonneg_int, default=0, metavar="N",
                   help="seed of the sampling and bootstrap (default 0)")
    r = p.add_argument_group("run")
    add_executor_args(r, "evaluations", cache=True)
    o = p.add_argument_group("output")
    o.add_argument("--json", action="store_true", help="print one JSON object")
    o.add_argument("--plot", metavar="FILE", help="bar chart (.png, .pdf, .svg)")


def run_sensitivity(args: argparse.Namespace) -> int:
    """Run ``tunnelgym sensitivity``; returns the exit code (ValueError on bad input)."""
    from solver.sensitivity import DEFAULT_SAMPLES, ThresholdModel, parse_variables, sample_count
    from solver.sensitivity import run_sensitivity as run
    from solver.sweeps.parallel import warm_worker


    _check_executor(args)
    speeds = parse_list("--speeds", args.speeds)
    waves = parse_list("--wavelengths", args.wavelengths)
    outputs = _names(args.outputs, "--outputs")
    if args.depth is not None and not math.isfinite(args.depth):
        raise ValueError(f"--depth={args.depth} is out of range: must be finite")
    if args.plot is not None:
        from ..plotting import check_plot_path

        check_plot_path(args.plot)
    params = load_params_arg(args.params)
    variables = parse_variables(args.vary, params)
    model = ThresholdModel([v for _, v in speeds], [v for _, v in waves],
                           [v.name for v in variables], outputs, args.depth, params, args.mode,
                           args.per_cell)
    n = args.samples if args.samples is not None else DEFAULT_SAMPLES[args.method]
    if args.method == "sobol" and n & (n - 1):
        lo = 1 << (n.bit_length() - 1)
        raise ValueError(f"--samples={n} is out of range: Sobol' sampling needs a power of 2 "
                         f"(e.g. {lo} or {2 * lo})")
    if args.method == "morris" and args.levels % 2:
        raise ValueError(f"--levels={args.levels} is out of range: must be even")
    runs = sample_count(args.method, n, len(variables))
    if not args.json:
        print(f"{args.method}: {runs} model evaluations of {len(model.cells)} cell(s) each "
              f"({args.mode} mode)", file=sys.stderr)
    redirect = contextlib.redirect_stdout(sys.stderr) if args.json else contextlib.nullcontext()
    with redirect:
        res = run(model, variables, args.method, n, seed=args.seed, levels=args.levels,
                  workers=args.workers, dask_address=args.dask, progress=not args.no_progress,
                  initializer=warm_worker, initargs=(params, args.mode),
                  use_cache=not args.no_cache)
        if args.plot is not None:
            plot_sensitivity(res, args.plot)
    if args.json:
        d = res.to_dict()
        d["grid"] = {"speeds_kmh": [v for _, v in speeds], "wavelengths_m": [v for _, v in waves],
                     "mode": args.mode, "depth_m": args.depth}
        d["plot"] = args.plot
        sys.stdout.write(json.dumps(_json_safe(d), allow_nan=False) + "\n")
        return 0
    print(res.format_text())
    if args.plot is not None:
        print(f"Figure written to {args.plot}")
    return 0
