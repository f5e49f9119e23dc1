"""Figures of one simulation (like the published ones), written atomically.

:func:`plot_simulation` draws one figure of 3 rows x 2 columns (whole run | zoom on the
settlement trough), every signal against the front wheelset position:

(a) car-body vertical acceleration above the front bogie and at the centre, 20 Hz low-passed,
    with the comfort limit; the tunnel settlement and the resulting rail profile on a twin axis;
(b) vertical and lateral wheel-rail forces of the front wheelset (left and right wheel),
    20 Hz low-passed;
(c) wheel unloading rate dP/P0 and derailment coefficient Q/P of the front wheelset with their
    safety limits, computed from the low-passed forces.

matplotlib is imported inside the functions and only the Agg canvas is used (no pyplot, no
global backend switch), so importing this module is cheap and safe on headless machines.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

#: file suffix -> matplotlib format
FORMATS = {".png": "png", ".pdf": "pdf", ".svg": "svg"}

_DPI = 150


def check_plot_path(path: str | os.PathLike) -> tuple[Path, str]:
    """(path, format) if ``path`` names a writable figure file, else ValueError.

    The suffix (.png, .pdf or .svg, any case) selects the format. Missing parent directories
    are fine (they are created when the figure is saved); a parent that is a file is not.
    """
    p = Path(path)
    fmt = FORMATS.get(p.suffix.lower())
    if fmt is None:
        raise ValueError(f"plot file {str(p)!r} is out of range: its name must end in "
                         f"{', '.join(FORMATS)}")
    if p.is_dir():
        raise ValueError(f"plot file {str(p)!r} is a directory: give a file name")
    for parent in p.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValueError(f"plot file {str(p)!r}: {str(parent)!r} is not a directory")
            if not os.access(parent, os.W_OK):
                # only the nearest existing ancestor matters (the rest is created)
                raise ValueError(f"plot file {str(p)!r}: directory {str(parent)!r} is not "
                                 "writable")
            break
    return p, fmt


def _zoom_window(result: Any, trough: Any) -> tuple[float, float, str]:
    """(x_lo, x_hi, description) of the zoom column: the settled region +/- a margin."""
    x = np.asarray(result.position_m, float)
    lo = hi = None
    if trough is not None:
        lo, hi = (float(v) for v in trough.extent())
        if not (np.isfinite(lo) and np.isfinite(hi)) or hi <= lo:
            lo = hi = None
    if lo is None:
        z = np.abs(np.asarray(result.excitation.settlement_m, float))
        if z.size and z.max() > 0.0:
            xs = result.excitation.x_m[z > 1e-6 * z.max()]
            lo, hi = float(xs[0]), float(xs[-1])
    if lo is None:
        # no settlement: zoom on the largest car-body acceleration
        k = int(np.argmax(np.abs(result.car_body_acc_front)))
        return float(x[k]) - 10.0, float(x[k]) + 10.0, "zoom on the peak"
    margin = float(np.clip(0.1 * (hi - lo), 2.0, 5.0))
    return lo - margin, hi + margin, "zoom on the trough"


def _describe(result: Any, trough: Any) -> str:
    parts = [f"{result.speed_kmh:g} km/h", f"mode {result.mode}"]
    if trough is None:
        parts.append("settlement: see profile")
    elif trough.is_zero():
        parts.append("no settlement")
    elif hasattr(trough, "wavelength_m"):
        parts.append(f"cosine trough s = {trough.wavelength_m:g} m, "
                     f"A = {trough.depth_m * 1e3:g} mm, centre x = {trough.centre_m:g} m")
    else:
        parts.append(type(trough).__name__)
    ind = result.indices
    peaks = []
    for key, label, unit in (("car_body_acc_front", "VAF", " m/s\u00b2"),
                             ("car_body_acc_centre", "VAC", " m/s\u00b2"),
                             ("wheel_unloading", "dP/P0", ""),
                             ("derailment_coefficient", "Q/P", "")):
        if key not in ind:
            continue
        value = ind[key]
        if value is None or not math.isfinite(value):
            peaks.append(f"{label} undefined (contact lost)")
        else:
            peaks.append(f"{label} {value:.3g}{unit}")
    text = ", ".join(parts)
    if peaks:
        text += "\npeaks (20 Hz low-pass): " + ", ".join(peaks)
    return text


def plot_simulation(result: Any, path: str | os.PathLike, trough: Any = None) -> Path:
    """Save the 3 x 2 figure of ``result`` (a :class:`solver.simulate.SimulationResult`).

    ``trough``: the settlement profile that was simulated (its extent sets the zoom window;
    default: where the result's settlement is non-zero). The format follows the suffix of
    ``path`` (.png, .pdf, .svg); parent directories are created; the file is written to a
    temporary file in the same directory and renamed into place. Returns the path.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from solver.indices import (
        CAR_BODY_ACC_LIMIT_M_S2,
        CAR_BODY_FILTER_HZ,
        DEFAULT_MIN_LOAD_N,
        DERAILMENT_COEFFICIENT_LIMIT,
        WHEEL_FORCE_FILTER_HZ,
        WHEEL_UNLOADING_LIMIT,
        lowpass,
    )

    p, fmt = check_plot_path(path)

    # ---- signals (20 Hz low-pass, as the indices)
    x = np.asarray(result.position_m, float)
    fs = result.sample_rate_hz
    acc_f = lowpass(np.asarray(result.car_body_acc_front, float), fs, CAR_BODY_FILTER_HZ)
    acc_c = lowpass(np.asarray(result.car_body_acc_centre, float), fs, CAR_BODY_FILTER_HZ)
    P = lowpass(np.asarray(result.wheel_load_N[:, 0, :], float).T, fs, WHEEL_FORCE_FILTER_HZ)
    Q = lowpass(np.asarray(result.lateral_force_N[:, 0, :], float).T, fs, WHEEL_FORCE_FILTER_HZ)
    P0 = np.asarray(result.static_wheel_load_N[0, :], float)[:, None]
    unloading = (P0 - P) / P0
    q_over_p = np.abs(Q) / np.maximum(P, DEFAULT_MIN_LOAD_N)
    exc = result.excitation
    xe = np.asarray(exc.x_m, float)
    z_settle_mm = np.asarray(exc.settlement_m, float) * 1e3
    z_rail_mm = np.asarray(exc.rail_settlement_m, float) * 1e3

    z_lo, z_hi, zoom_text = _zoom_window(result, trough)
    z_lo, z_hi = max(z_lo, float(x[0])), min(z_hi, float(x[-1]))
    if z_hi <= z_lo:  # the trough lies outside the run: zoom = whole run
        z_lo, z_hi, zoom_text = float(x[0]), float(x[-1]), "trough outside the run"

    fig = Figure(figsize=(15, 11.5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 2, sharex="col")
    fig.suptitle(_describe(result, trough), fontsize=12)
    lim_style = dict(color="red", ls="--", lw=1.1)
    small = dict(fontsize=8, framealpha=0.85)

    for col, (lo, hi) in enumerate(((float(x[0]), float(x[-1])), (z_lo, z_hi))):
        m = (x >= lo) & (x <= hi)
        me = (xe >= lo) & (xe <= hi)
        where = "whole run" if col == 0 else f"{zoom_text} {lo:.4g} .. {hi:.4g} m"
        legend = col == 0  # same styles in both columns: one legend per row

        # (a) car-body vertical acceleration + settlement profile
        ax = axes[0, col]
        h = ax.plot(x[m], acc_f[m], color="C0", lw=1.0, label="above front bogie")
        h += ax.plot(x[m], acc_c[m], color="C1", lw=1.0, label="at centre")
        h.append(ax.axhline(CAR_BODY_ACC_LIMIT_M_S2, **lim_style,
                            label=f"limit \u00b1{CAR_BODY_ACC_LIMIT_M_S2:g} m/s\u00b2"))
        ax.axhline(-CAR_BODY_ACC_LIMIT_M_S2, **lim_style)
        ax.set_ylabel("car-body vertical acc. (m/s\u00b2)")
        ax.set_title(f"(a) Car-body vertical acceleration ({CAR_BODY_FILTER_HZ:g} Hz "
                     f"low-pass) \u2014 {where}", fontsize=10)
        _headroom(ax, 0.35)
        tw = ax.twinx()
        h += tw.plot(xe[me], z_settle_mm[me], color="0.45", lw=1.4, label="tunnel settlement")
        h += tw.plot(xe[me], z_rail_mm[me], color="k", lw=0.9, ls=":",
                     label="rail (settlement-induced)")
        tw.set_ylabel("settlement (mm, downward +)", color="0.3")
        zmax = max(float(np.max(z_settle_mm[me], initial=0.0)),
                   float(np.max(z_rail_mm[me], initial=0.0)))
        if zmax < 1e-3:  # no settlement in view: a plain 0 .. 1 mm scale
            zmax = 1.0
        tw.set_ylim(zmax * 1.9, -zmax * 0.6)  # inverted: the trough dips below the legend
        tw.set_yticks([t for t in tw.get_yticks() if 0.0 <= t <= zmax * 1.9])
        tw.set_ylim(zmax * 1.9, -zmax * 0.6)
        if legend:
            ax.legend(handles=h, loc="upper right", ncol=3, **small)

        # (b) wheel-rail forces of the front wheelset
        ax = axes[1, col]
        h = ax.plot(x[m], P[0, m] * 1e-3, color="C0", lw=1.0, label="vertical P, left")
        h += ax.plot(x[m], P[1, m] * 1e-3, color="C1", lw=1.0, label="vertical P, right")
        ax.set_ylabel("vertical force P (kN)")
        tw = ax.twinx()
        h += tw.plot(x[m], Q[0, m] * 1e-3, color="C2", lw=0.9, ls="--", label="lateral Q, left")
        h += tw.plot(x[m], Q[1, m] * 1e-3, color="C4", lw=0.9, ls="--", label="lateral Q, right")
        tw.set_ylabel("lateral force Q (kN)")
        ax.set_title(f"(b) Wheel\u2013rail forces, front wheelset ({WHEEL_FORCE_FILTER_HZ:g} Hz "
                     f"low-pass) \u2014 {where}", fontsize=10)
        _headroom(ax, 0.3)
        _headroom(tw, 0.3)
        if legend:
            ax.legend(handles=h, loc="upper right", ncol=4, **small)

        # (c) wheel unloading rate and derailment coefficient
        ax = axes[2, col]
        ax.plot(x[m], unloading[0, m], color="C0", lw=1.0, label="unloading dP/P0, left")
        ax.plot(x[m], unloading[1, m], color="C1", lw=1.0, label="unloading dP/P0, right")
        ax.plot(x[m], q_over_p[0, m], color="C2", lw=0.9, ls="--", label="Q/P, left")
        ax.plot(x[m], q_over_p[1, m], color="C4", lw=0.9, ls="--", label="Q/P, right")
        ax.axhline(WHEEL_UNLOADING_LIMIT, color="red", ls="--", lw=1.1,
                   label=f"unloading limit {WHEEL_UNLOADING_LIMIT:g}")
        ax.axhline(DERAILMENT_COEFFICIENT_LIMIT, color="darkred", ls="-.", lw=1.1,
                   label=f"Q/P limit {DERAILMENT_COEFFICIENT_LIMIT:g}")
        ax.set_ylabel("dP/P0, Q/P (\u2013)")
        ax.set_title(f"(c) Unloading rate and Q/P, front wheelset ({WHEEL_FORCE_FILTER_HZ:g} Hz "
                     f"low-pass) \u2014 {where}", fontsize=10)
        if legend:
            ax.legend(loc="best", ncol=3, **small)
        ax.set_xlabel("front wheelset position x (m)")

        for ax in axes[:, col]:
            ax.grid(True, alpha=0.3)
            ax.set_xlim(lo, hi)
        if col == 0 and (z_lo > x[0] or z_hi < x[-1]):
            for ax in axes[:, 0]:
                ax.axvspan(z_lo, z_hi, color="0.9", zorder=0, lw=0)

    _save_atomic(fig, p, fmt)
    return p


def _headroom(ax: Any, frac: float) -> None:
    """Extend the y range upward by ``frac`` of its span (room for the legend)."""
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + frac * (hi - lo))


def _save_atomic(fig: Any, p: Path, fmt: str) -> None:
    """savefig to a temporary file next to ``p``, then os.replace (readable like a new file)."""
    from solver.atomic_io import atomic_write_bytes

    atomic_write_bytes(p, lambda fh: fig.savefig(fh, format=fmt, dpi=_DPI))
