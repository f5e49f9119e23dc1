"""Figures of a what-if run (:func:`agents.whatif.run_whatif`): settlement growth with the speed
limits and works (``settlement.png``), the indices against their limits (``indices.png``) and
the cumulative cost by part (``cost.png``); matplotlib's Agg canvas, written atomically.

The figures read a :class:`agents.whatif.WhatIfResult` by its fields (``rows``, ``summary``,
``overridden``); this module imports nothing of :mod:`agents.whatif`, which writes them."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from tunnelgym.env import REWARD_PARTS


def _series(result: Any, key: str) -> np.ndarray:
    """(months, n_sections) array of a per-section column."""
    n = result.summary["n_sections"]
    return np.array([[r[f"s{i}_{key}"] for i in range(n)] for r in result.rows], float)


def plot_whatif(result: Any, out_dir: str | os.PathLike) -> None:
    """The three figures (matplotlib Agg, atomic writes): settlement.png, indices.png, cost.png."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from solver.atomic_io import atomic_write_bytes

    out = Path(out_dir)
    s = result.summary
    months = np.array([r["month"] for r in result.rows], float)
    n = s["n_sections"]
    legend = n <= 12
    title = f"what-if {Path(str(s['plan'])).name}: {s['env']}, scenario {s['scenario']}, seed {s['seed']}"

    def save(fig: Any, name: str) -> None:
        atomic_write_bytes(out / name, lambda fh: fig.savefig(fh, format="png", dpi=120))

    # settlement growth and speed limits, works marked
    fig = Figure(figsize=(10, 7), layout="constrained")
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 2]})
    settle = 1000.0 * _series(result, "settlement_max_m")
    speed = _series(result, "speed_kmh")
    works = np.array([[r[f"s{i}_works"] for i in range(n)] for r in result.rows])
    for i in range(n):
        c = f"C{i % 10}"
        ax1.plot(months, settle[:, i], color=c, lw=1.2, label=f"section {i}" if legend else None)
        ax2.step(months, speed[:, i], where="mid", color=c, lw=1.2)
        for w, mk in (("shim", "v"), ("grout", "^")):
            hit = works[:, i] == w
            ax1.plot(months[hit], settle[hit, i], ls="none", marker=mk, ms=8, color=c, mec="k")
    for o in result.overridden:
        if o["origin"] == "plan":
            k = int(o["month"]) - 1
            ax1.plot([months[k]], [settle[k, o["section"]]], ls="none", marker="x", ms=10, color="r")
    ax1.set_ylabel("largest settlement in section (mm, down +)")
    ax1.set_title(title + "\n(markers: v shimming, ^ grouting, red x planned works overridden)", fontsize=9)
    if legend:
        ax1.legend(fontsize=8, ncol=4)
    ax2.set_ylabel("speed limit (km/h)")
    ax2.set_xlabel("month")
    ax2.set_yticks(s["levels_kmh"])
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
    save(fig, "settlement.png")

    # indices against the limits
    limits = s["limits"]
    fig = Figure(figsize=(10, 8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 1, sharex=True)
    for ax, (key, label, lim) in zip(axes, (
            ("car_body_acc_m_s2", "car-body vertical acc. (m/s$^2$)", limits["car_body_acc_m_s2"]),
            ("wheel_unloading", "wheel unloading $\\Delta P/P_0$", limits["wheel_unloading"]),
            ("derailment_coefficient", "derailment coefficient Q/P", limits["derailment_coefficient"]))):
        v = _series(result, key)
        for i in range(n):
            ax.plot(months, v[:, i], color=f"C{i % 10}", lw=1.1, label=f"section {i}" if legend else None)
        ax.axhline(lim, color="r", ls="--", lw=1.1, label=f"limit {lim:g}")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].set_title(title, fontsize=9)
    axes[0].legend(fontsize=8, ncol=5)
    axes[-1].set_xlabel("month")
    save(fig, "indices.png")

    # cumulative cost by part
    fig = Figure(figsize=(9, 5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for p in REWARD_PARTS:
        ax.plot(months, np.cumsum([r[f"cost_{p}"] for r in result.rows]), lw=1.3, label=p)
    ax.plot(months, [r["cost_cumulative"] for r in result.rows], color="k", lw=2.0, label="total")
    ax.set_xlabel("month")
    ax.set_ylabel(f"cumulative cost (x {s['cost_unit_cny']:g} CNY)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, "cost.png")


__all__ = ["plot_whatif"]
