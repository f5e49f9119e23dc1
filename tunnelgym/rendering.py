"""Rendering of the maintenance environment: an RGB frame (matplotlib Agg) and a text table.

The frame has three rows sharing the line's chainage: (1) true tunnel settlement net of
grouting uplift and the rail's settlement-induced profile (after shims), mm, with this month's
works marked; (2) the speed limit of each section, coloured by level; (3) the last peak
car-body acceleration, wheel unloading and Q/P of each section over their limits (1 = limit).
matplotlib is imported inside the functions and only the Agg canvas is used.
"""

from __future__ import annotations

from typing import Any

import numpy as np

SPEED_COLOURS = ("#2ca02c", "#ffbf00", "#ff7f0e", "#d62728", "#8c564b", "#7f7f7f", "#17becf", "#9467bd")
WORKS_MARKERS = {1: ("v", "shimming"), 2: ("^", "grouting")}


def render_rgb(env: Any, width_px: int = 960, height_px: int = 600) -> np.ndarray:
    """(height, width, 3) uint8 frame of the line's state (see the module docstring)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    dpi = 100
    fig = Figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1, 2]})
    sec = env.scenario.line.section_length_m
    n = env.n_sections
    x = env.x_m[env._own_index].ravel()
    ax1.plot(x, 1000 * env.settlement_m[env._own_index].ravel(), color="0.4", lw=1.2,
             label="tunnel settlement - uplift")
    ax1.plot(x, 1000 * env.rail_m[env._own_index].ravel(), color="C0", lw=1.0,
             label="rail (after shims)")
    ax1.invert_yaxis()
    ax1.set_ylabel("down (mm)")
    for i, w in enumerate(np.asarray(env.last_works)):
        if w in WORKS_MARKERS:
            m, _ = WORKS_MARKERS[int(w)]
            ax1.plot([(i + 0.5) * sec], [0.0], marker=m, ms=10, color="k", ls="none")
    handles, labels = ax1.get_legend_handles_labels()
    ax1.legend(handles, labels, loc="lower left", fontsize=8, ncol=2)
    ax1.set_title(f"{env.scenario.name}: month {env.month} of {env.horizon_months}"
                  "   (markers: v shimming, ^ grouting this month)", fontsize=10)
    for i in range(n):
        lvl = int(env.speed_level[i])
        ax2.axvspan(i * sec, (i + 1) * sec, color=SPEED_COLOURS[lvl % len(SPEED_COLOURS)], alpha=0.8)
        ax2.text((i + 0.5) * sec, 0.5, f"{env.levels_kmh[lvl]:g}", ha="center", va="center",
                 fontsize=7 if n > 20 else 9)
    ax2.set_yticks([])
    ax2.set_ylabel("km/h")
    feats = env._features()
    xc = (np.arange(n) + 0.5) * sec
    wdt = sec / 4
    for k, (name, label) in enumerate((("car_body_acc", "car-body acc."),
                                       ("wheel_unloading", "unloading"),
                                       ("derailment_coefficient", "Q/P"))):
        ax3.bar(xc + (k - 1) * wdt, feats[name], width=wdt, label=label)
    ax3.axhline(1.0, color="r", lw=1.0, ls="--")
    ax3.set_ylabel("index / limit")
    ax3.set_xlabel("chainage (m)")
    ax3.legend(loc="upper left", fontsize=8, ncol=3)
    for ax in (ax1, ax2, ax3):
        for i in range(1, n):
            ax.axvline(i * sec, color="0.85", lw=0.5, zorder=0)
    ax3.set_xlim(0.0, n * sec)
    fig.tight_layout()
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def render_ansi(env: Any) -> str:
    """A text table: one row per section."""
    idx = env._indices
    head = (f"month {env.month}/{env.horizon_months}  scenario {env.scenario.name}\n"
            f"{'sec':>3} {'km/h':>5} {'works':>6} {'depth mm':>8} {'chord mm':>8} {'reserve mm':>10} "
            f"{'acc m/s2':>8} {'unload':>6} {'Q/P':>5} flags")
    rows = [head]
    names = ("-", "shim", "grout")
    sf = env.scenario.safety
    for i in range(env.n_sections):
        flags = []
        if idx["car_body_acc"][i] > sf.car_body_acc_limit_m_s2:
            flags.append("COMFORT")
        if (idx["wheel_unloading"][i] > sf.wheel_unloading_limit
                or idx["derailment_coefficient"][i] > sf.derailment_coefficient_limit):
            flags.append("SAFETY")
        if idx["contact_loss"][i]:
            flags.append("CONTACT-LOSS")
        if env.emergency[i]:
            flags.append("EMERGENCY-RESTRICTION")
        rows.append(
            f"{i:>3} {env.levels_kmh[env.speed_level[i]]:>5.0f} {names[int(env.last_works[i])]:>6} "
            f"{1000 * env.measured_depth_m[i]:>8.1f} {1000 * env.measured_chord_m[i]:>8.1f} "
            f"{1000 * env.shim_reserve_m()[i]:>10.1f} {idx['car_body_acc'][i]:>8.3f} "
            f"{idx['wheel_unloading'][i]:>6.3f} {idx['derailment_coefficient'][i]:>5.3f} "
            f"{' '.join(flags)}")
    return "\n".join(rows) + "\n"
