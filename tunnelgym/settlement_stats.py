"""Settlement statistics of a scenario over many simulated lines: the calibration targets of the settlement process.

Line i of n is drawn as the environment draws it at reset, on the environment's grid
(:func:`line_grid_m`): ``SettlementProcess(sc, x_m, line_length_m, np.random.default_rng(seed + i))``,
then grown month by month for ``years`` with no works (do-nothing, no grouting). Counted at the end:

* trough depths D_k(T) of every trough of every line (regular troughs, hotspots and the troughs
  events opened), pooled: mean, median, 99th percentile, maximum;
* the deepest point of each line, max over x in [0, line_length_m] of S(x, T) = R(x, T) +
  sum_k D_k(T) phi_k(x) (:meth:`SettlementProcess.settlement_m`): median, 90th and 99th
  percentile, maximum;
* the first-year share E[D(1 yr)] / E[D(10 yr)] of the troughs the lines start with.

``python -m tunnelgym.settlement_stats --out docs/settlement_calibration.md [--seeds 300]``
writes the targets and the measured values of every preset as a Markdown page.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np

from .scenario import PRESETS, Scenario, load_scenario
from .settlement_process import SettlementProcess, power_law, regular_mean_depth_10y_m

#: pad of the environment's grid beyond the judged windows (m), ``tunnelgym.env.RAIL_MAP_PAD_M``
#: (checked equal in tests/test_settlement_calibration.py; kept here so no env module is imported)
GRID_PAD_M = 20.0

#: The calibration targets (m): statistic -> (lowest, highest) allowed, None =
#: no bound. 10 years, a 1.2 km line, do-nothing. "trough" = the depth of every trough
#: (hotspots and events' troughs included), "deepest" = the deepest point of a line.
TARGETS: dict[str, dict[str, tuple[float | None, float | None]]] = {
    "default": {"trough_mean_m": (0.030, 0.050),       # mean 10-year local depth ~40 mm
                "trough_p99_m": (None, 0.300),         # range 10-300 mm
                "deepest_median_m": (0.060, 0.150),    # deepest point around 60-150 mm
                "deepest_p99_m": (None, 0.300)},       # and seldom beyond 300 mm
    "soft_clay": {"deepest_median_m": (0.150, 0.300)},  # the soft-clay preset reaches 150-300 mm
    "stable": {"deepest_p99_m": (None, 0.030)},         # a stable line stays within ~30 mm
}

STAT_KEYS = ("trough_mean_m", "trough_p50_m", "trough_p99_m", "trough_max_m",
             "deepest_median_m", "deepest_p90_m", "deepest_p99_m", "deepest_max_m")


def line_grid_m(scenario: Scenario, n_sections: int) -> np.ndarray:
    """The environment's grid x_m (m) for ``n_sections`` sections: dx = line.grid_dx_m, from
    -(pad + window_lead_m) to line length + window_trail_m + pad, x = 0 at the line's start
    (``TunnelMaintenanceEnv.__init__``)."""
    ln = scenario.line
    dx = ln.grid_dx_m
    section_points = int(round(ln.section_length_m / dx))
    lead_pts = int(round(ln.window_lead_m / dx))
    trail_pts = int(round(ln.window_trail_m / dx))
    pad_pts = int(round(GRID_PAD_M / dx))
    first = pad_pts + lead_pts
    n_grid = first + n_sections * section_points + trail_pts + pad_pts + 1
    return (np.arange(n_grid) - first) * dx


def settlement_stats(scenario: str | dict | Scenario | None = "default", n_seeds: int = 300,
                     seed: int = 0, years: float = 10.0, n_sections: int = 12) -> dict[str, Any]:
    """Trough depths and deepest points of ``n_seeds`` lines after ``years`` (module docstring).

    Returns plain numbers: ``scenario`` (name), ``n_seeds``, ``years``, ``line_length_m``,
    ``n_troughs`` (pooled), ``trough_mean_m``, ``trough_p50_m``, ``trough_p99_m``,
    ``trough_max_m``, ``deepest_median_m``, ``deepest_p90_m``, ``deepest_p99_m``,
    ``deepest_max_m`` (m), ``first_year_share`` (mean depth at 1 yr over mean depth at 10 yr of
    the initial troughs; NaN if ``years`` < 10 or no trough) and ``regular_mean_10y_m`` (the
    regular troughs' mean derived from ``troughs.mean_depth_10y_m``)."""
    if isinstance(n_seeds, bool) or not isinstance(n_seeds, (int, np.integer)) or n_seeds < 1:
        raise ValueError(f"n_seeds={n_seeds!r} is invalid: must be an integer >= 1")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed={seed!r} is invalid: must be an integer >= 0")
    if isinstance(n_sections, bool) or not isinstance(n_sections, (int, np.integer)) or n_sections < 1:
        raise ValueError(f"n_sections={n_sections!r} is invalid: must be an integer >= 1")
    months = round(float(years) * 12.0) if isinstance(years, (int, float)) and math.isfinite(years) else -1
    if isinstance(years, bool) or months < 1 or abs(months - float(years) * 12.0) > 1e-9:
        raise ValueError(f"years={years!r} is invalid: must be a whole number of months >= 1/12")
    sc = load_scenario(scenario)
    x = line_grid_m(sc, int(n_sections))
    length_m = n_sections * sc.line.section_length_m
    on_line = (x >= 0.0) & (x <= length_m)
    depths, deepest = [], np.empty(n_seeds)
    first_year, tenth_year = [], []
    for i in range(n_seeds):
        p = SettlementProcess(sc, x, length_m, np.random.default_rng(seed + i))
        n0 = p.troughs.n
        for m in range(1, months + 1):
            p.step()
            if m == 12:
                first_year.append(p.troughs.depth_m[:n0].copy())
            if m == 120:
                tenth_year.append(p.troughs.depth_m[:n0].copy())
        depths.append(p.troughs.depth_m)
        deepest[i] = p.settlement_m()[on_line].max()
    d = np.concatenate(depths)
    share = math.nan
    if tenth_year:
        d1, d10 = np.concatenate(first_year), np.concatenate(tenth_year)
        if d10.size and d10.sum() > 0.0:
            share = float(d1.mean() / d10.mean())
    empty = d.size == 0
    return {
        "scenario": sc.name, "n_seeds": int(n_seeds), "years": float(years), "line_length_m": float(length_m),
        "n_troughs": int(d.size),
        "trough_mean_m": math.nan if empty else float(d.mean()),
        "trough_p50_m": math.nan if empty else float(np.percentile(d, 50)),
        "trough_p99_m": math.nan if empty else float(np.percentile(d, 99)),
        "trough_max_m": math.nan if empty else float(d.max()),
        "deepest_median_m": float(np.median(deepest)),
        "deepest_p90_m": float(np.percentile(deepest, 90)),
        "deepest_p99_m": float(np.percentile(deepest, 99)),
        "deepest_max_m": float(deepest.max()),
        "first_year_share": share,
        "regular_mean_10y_m": float(regular_mean_depth_10y_m(sc)),
    }


def check_targets(stats: dict[str, Any], targets: dict[str, tuple[float | None, float | None]]) -> list[str]:
    """The targets ``stats`` misses, one message each (empty: all met)."""
    out = []
    for key, (lo, hi) in targets.items():
        v = stats[key]
        if not (math.isfinite(v) and (lo is None or v >= lo) and (hi is None or v <= hi)):
            out.append(f"{stats['scenario']}: {key}={v * 1e3:.1f} mm, target {_bounds_mm(lo, hi)}")
    return out


def _bounds_mm(lo: float | None, hi: float | None) -> str:
    if lo is None:
        return f"<= {hi * 1e3:g} mm"
    if hi is None:
        return f">= {lo * 1e3:g} mm"
    return f"{lo * 1e3:g}-{hi * 1e3:g} mm"


_LABELS = {"trough_mean_m": "trough depth, mean", "trough_p50_m": "trough depth, median",
           "trough_p99_m": "trough depth, 99th percentile", "trough_max_m": "trough depth, max",
           "deepest_median_m": "deepest point, median", "deepest_p90_m": "deepest point, 90th percentile",
           "deepest_p99_m": "deepest point, 99th percentile", "deepest_max_m": "deepest point, max"}


def calibration_page(stats: list[dict[str, Any]], command: str) -> str:
    """The Markdown page of :data:`TARGETS` and the measured ``stats`` (one entry per preset)."""
    s0 = stats[0]
    lines = [
        "# Settlement calibration",
        "",
        f"Generated by `{command}` (`tunnelgym/settlement_stats.py`); do not edit by hand.",
        "",
        f"Counted: {s0['n_seeds']} lines per preset (line i drawn with `np.random.default_rng(i)`, "
        f"i = 0-{s0['n_seeds'] - 1}), {s0['line_length_m'] / 1000:g} km long on the environment's grid, grown "
        f"{s0['years']:g} years ({round(s0['years'] * 12)} monthly steps) with no works; a trough depth is that of "
        "every trough of every line (regular troughs, hotspots and the troughs events opened, pooled), the "
        "deepest point is the maximum over x in [0, line length] of one line's total settlement (regional "
        "drift + troughs).",
        "",
        "## Targets",
        "",
        "From published monitoring of metro shield tunnels: a mean 10-year local trough depth of ~40 mm "
        "(range 10-300 mm); the worst point of an old soft-clay line reached 288 mm in 12.5 years. So on "
        "the default line (moderately soft ground, 1.2 km) the deepest point after 10 years lies around "
        "60-150 mm and seldom beyond 300 mm, the soft-clay preset reaches 150-300 mm, and a stable line "
        "stays within ~30 mm.",
        "",
        "| preset | statistic | target | measured | met |",
        "|---|---|---|---|---|",
    ]
    by_name = {s["scenario"]: s for s in stats}
    for name, tg in TARGETS.items():
        if name not in by_name:
            continue
        s = by_name[name]
        for key, (lo, hi) in tg.items():
            met = "yes" if not check_targets(s, {key: (lo, hi)}) else "**no**"
            lines.append(f"| {name} | {_LABELS[key]} | {_bounds_mm(lo, hi)} | {s[key] * 1e3:.1f} mm | {met} |")
    lines += [
        "",
        "## Every preset",
        "",
        "Depths in mm. Mean: `troughs.mean_depth_10y_m`, the mean over all the troughs a line starts with "
        "(hotspots included); regular: the regular troughs' mean derived from it; year 1: the first-year "
        "share E[D(1 yr)] / E[D(10 yr)] of those troughs, measured and of the power law "
        "((1 + t0)^b - t0^b) / ((10 + t0)^b - t0^b).",
        "",
        "| preset | troughs counted | trough mean | median | p99 | max | deepest median | p90 | p99 | max "
        "| mean | regular | year 1 (power law) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in stats:
        tr = load_scenario(s["scenario"]).troughs
        g = float(power_law(1.0, tr.exponent_b, tr.age_t0_years) / power_law(10.0, tr.exponent_b, tr.age_t0_years))
        mm = " | ".join(f"{s[k] * 1e3:.1f}" for k in STAT_KEYS)
        lines.append(f"| {s['scenario']} | {s['n_troughs']} | {mm} | {tr.mean_depth_10y_m * 1e3:.1f} "
                     f"| {s['regular_mean_10y_m'] * 1e3:.1f} | {s['first_year_share']:.3f} ({g:.3f}) |")
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m tunnelgym.settlement_stats --out PAGE.md [--seeds N]``: the calibration page."""
    from solver.atomic_io import atomic_write_text

    ap = argparse.ArgumentParser(prog="python -m tunnelgym.settlement_stats", description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="Markdown page to write (atomically)")
    ap.add_argument("--seeds", type=int, default=300, help="lines per preset (default 300)")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error(f"--seeds={args.seeds} is invalid: must be >= 1")
    stats = [settlement_stats(name, n_seeds=args.seeds) for name in PRESETS]
    for s in stats:
        print(f"{s['scenario']:10s} troughs: mean {s['trough_mean_m'] * 1e3:.1f} p99 {s['trough_p99_m'] * 1e3:.0f} "
              f"max {s['trough_max_m'] * 1e3:.0f} | deepest: median {s['deepest_median_m'] * 1e3:.0f} "
              f"p90 {s['deepest_p90_m'] * 1e3:.0f} p99 {s['deepest_p99_m'] * 1e3:.0f} (mm)")
    command = f"python -m tunnelgym.settlement_stats --out {args.out} --seeds {args.seeds}"
    atomic_write_text(args.out, calibration_page(stats, command))
    misses = [m for s in stats for m in check_targets(s, TARGETS.get(s["scenario"], {}))]
    for m in misses:
        print("target missed:", m)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
