"""Figures of the sweeps: threshold tables and response surfaces (matplotlib Agg, atomic writes).

* :func:`plot_threshold_table`: threshold depth vs wavelength, one line per speed, a comfort
  panel and a safety panel (error bars = sample std over irregularity seeds; hollow markers
  where the solver diverged; the maximum depth studied as a dotted line).
* :func:`plot_surface`: the published kinds of figure from a response surface: influence of
  amplitude (index vs depth, one curve per wavelength, at one speed), of wavelength (index vs
  wavelength, one curve per speed, at one depth), of speed (index vs speed, one curve per
  wavelength, at one depth) and a heat map over depth x wavelength (at one speed) with the
  limit's contour.

Only the Agg canvas is used (no pyplot, no global backend switch); files are written to a
temporary file and renamed into place. The format follows the suffix (.png, .pdf, .svg).
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .plotting import check_plot_path

__all__ = ["plot_threshold_table", "plot_surface", "INDEX_LABELS"]

_DPI = 150

INDEX_LABELS = {
    "car_body_acc_front": ("Car-body vertical acc. above front bogie", "m/s$^2$"),
    "car_body_acc_centre": ("Car-body vertical acc. at centre", "m/s$^2$"),
    "car_body_acc_rear": ("Car-body vertical acc. above rear bogie", "m/s$^2$"),
    "car_body_lateral_acc": ("Car-body lateral acc.", "m/s$^2$"),
    "wheel_unloading": ("Wheel unloading rate $\\Delta P/P_0$", "-"),
    "derailment_coefficient": ("Derailment coefficient Q/P", "-"),
    "wheelset_lateral_force": ("Wheelset lateral force", "N"),
    "wheel_load_max": ("Wheel load, max", "N"),
    "wheel_load_min": ("Wheel load, min", "N"),
    "sperling_vertical": ("Sperling index, vertical", "-"),
}


def _limit_of(index: str) -> float | None:
    from solver.indices import CAR_BODY_ACC_LIMIT_M_S2, DERAILMENT_COEFFICIENT_LIMIT, WHEEL_UNLOADING_LIMIT

    if index.startswith("car_body_acc_"):
        return CAR_BODY_ACC_LIMIT_M_S2
    return {"wheel_unloading": WHEEL_UNLOADING_LIMIT,
            "derailment_coefficient": DERAILMENT_COEFFICIENT_LIMIT}.get(index)


def _save(fig: Any, path: str | os.PathLike) -> Path:
    from solver.atomic_io import atomic_write_bytes

    p, fmt = check_plot_path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=_DPI)
    return atomic_write_bytes(p, buf.getvalue())


def _figure(w: float, h: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def plot_threshold_table(table: Any, path: str | os.PathLike,
                         speed_labels: Sequence[str] | None = None,
                         unit: str = "mm") -> Path:
    """Comfort and safety threshold depth vs wavelength, one line per speed (see module doc).

    ``table``: a :class:`solver.sweeps.thresholds.ThresholdTable`. ``unit``: ``"mm"`` or ``"m"``.
    """
    check_plot_path(path)
    scale = {"mm": 1e3, "m": 1.0}.get(unit)
    if scale is None:
        raise ValueError(f"unit={unit!r} is out of range: must be 'mm' or 'm'")
    sl = list(speed_labels) if speed_labels is not None else [f"{v:g}" for v in table.speeds_kmh]
    waves = np.asarray(table.wavelengths_m, float)
    fig = _figure(11.0, 4.4)
    axes = fig.subplots(1, 2, sharex=True)
    titles = {"comfort": "(a) Ride comfort", "safety": "(b) Running safety"}
    for ax, group in zip(axes, ("comfort", "safety")):
        st = table.stats(group)
        causes = table.causes(group)
        members = [lim for lim in table.limits if lim.group == group]
        for i, lab in enumerate(sl):
            y = st["mean"][i] * scale
            err = st["std"][i] * scale if len(table.seeds) > 1 else None
            line = ax.errorbar(waves, y, yerr=err, marker="o", ms=5, capsize=3,
                               label=f"{lab} km/h")
            div = np.array(["divergence" in set(causes[i, j]) for j in range(waves.size)])
            if div.any():
                ax.plot(waves[div], y[div], ls="none", marker="o", ms=9, mfc="none",
                        mec=line[0].get_color())
        ax.axhline(table.max_depth_m * scale, color="0.5", ls=":", lw=1,
                   label=f"max depth studied ({table.max_depth_m * scale:g} {unit})")
        desc = ", ".join(f"{lim.index.replace('_', ' ')} = {lim.value:g}" for lim in members)
        ax.set_title(f"{titles[group]}\n{desc}", fontsize=9)
        ax.set_xlabel("Settlement wavelength (m)")
        ax.set_ylabel(f"Threshold settlement depth ({unit})")
        ax.set_xticks(waves)
        ax.grid(True, alpha=0.3)
        ax.set_ylim(bottom=0)
        ax.legend(fontsize=8)
    irr = ("no irregularity" if table.irregularity == "none" else
           f"{table.irregularity}, {len(table.seeds)} seed(s): mean $\\pm$ std")
    fig.suptitle(f"Settlement thresholds (mode {table.mode}, {irr}; missing point: limit not "
                 f"reached; hollow ring: solver divergence)", fontsize=9)
    return _save(fig, path)


def plot_surface(surface: Any, path: str | os.PathLike,
                 indices: Sequence[str] = ("car_body_acc_front", "wheel_unloading"),
                 speed_kmh: float | None = None, depth_m: float | None = None) -> Path:
    """Four panels per index (rows): influence of amplitude, wavelength, speed; heat map.

    ``speed_kmh`` (default: the highest speed) fixes the speed of the amplitude panel and the
    heat map; ``depth_m`` (default: the middle depth) the depth of the wavelength and speed
    panels. Diverged points are gaps.
    """
    check_plot_path(path)
    indices = list(indices)
    for k in indices:
        surface.index(k)  # KeyError names what is available
    S, W, D = surface.speeds_kmh, surface.wavelengths_m, surface.depths_m
    iv = int(np.argmax(S)) if speed_kmh is None else int(np.argmin(np.abs(S - speed_kmh)))
    idp = D.size // 2 if depth_m is None else int(np.argmin(np.abs(D - depth_m)))
    fig = _figure(16.0, 3.6 * len(indices))
    axes = np.atleast_2d(fig.subplots(len(indices), 4, squeeze=False))
    for r, name in enumerate(indices):
        a = surface.index(name)
        label, unit = INDEX_LABELS.get(name, (name, ""))
        ylab = f"{label} ({unit})" if unit and unit != "-" else label
        lim = _limit_of(name)
        ax = axes[r, 0]
        for j, w in enumerate(W):
            ax.plot(D * 1e3, a[iv, j], marker="o", ms=3, label=f"{w:g} m")
        ax.set_xlabel("Settlement depth (mm)")
        ax.set_title(f"Influence of amplitude ({S[iv]:g} km/h)", fontsize=9)
        ax = axes[r, 1]
        for i, v in enumerate(S):
            ax.plot(W, a[i, :, idp], marker="o", ms=3, label=f"{v:g} km/h")
        ax.set_xlabel("Settlement wavelength (m)")
        ax.set_title(f"Influence of wavelength (depth {D[idp] * 1e3:g} mm)", fontsize=9)
        ax = axes[r, 2]
        for j, w in enumerate(W):
            ax.plot(S, a[:, j, idp], marker="o", ms=3, label=f"{w:g} m")
        ax.set_xlabel("Speed (km/h)")
        ax.set_title(f"Influence of speed (depth {D[idp] * 1e3:g} mm)", fontsize=9)
        for ax in axes[r, :3]:
            ax.set_ylabel(ylab, fontsize=8)
            ax.grid(True, alpha=0.3)
            if lim is not None:
                ax.axhline(lim, color="r", ls="--", lw=1, label=f"limit {lim:g}")
            ax.legend(fontsize=7, ncol=2)
        ax = axes[r, 3]
        z = a[iv]  # (W, D)
        if W.size >= 2 and D.size >= 2:
            mesh = ax.pcolormesh(D * 1e3, W, np.ma.masked_invalid(z), shading="nearest",
                                 cmap="viridis")
            fig.colorbar(mesh, ax=ax, label=ylab)
            if lim is not None and np.nanmin(z) < lim < np.nanmax(z):
                ax.contour(D * 1e3, W, np.nan_to_num(z, nan=np.nanmax(z)), levels=[lim],
                           colors="r", linewidths=1.5)
        else:
            ax.text(0.5, 0.5, "heat map needs >= 2 depths and >= 2 wavelengths",
                    ha="center", va="center", transform=ax.transAxes, fontsize=8)
        ax.set_xlabel("Settlement depth (mm)")
        ax.set_ylabel("Wavelength (m)")
        ax.set_title(f"{S[iv]:g} km/h" + (f", red: limit {lim:g}" if lim is not None else ""),
                     fontsize=9)
    irr = ("no irregularity" if surface.irregularity == "none" else
           f"{surface.irregularity}, seed {surface.seed}")
    fig.suptitle(f"Response surface (mode {surface.mode}, {irr}; peaks after 20 Hz low-pass)",
                 fontsize=10)
    return _save(fig, path)
