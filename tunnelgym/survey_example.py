"""The example survey and works files of ``tunnelgym/data`` (docs/survey.md), reproducibly:

    python -m tunnelgym.survey_example --out-dir tunnelgym/data

A synthetic 2 km line of the default scenario: its settlement is the environment's own process
(:class:`~tunnelgym.settlement_process.SettlementProcess`: regional drift, gamma-process troughs,
hotspots, events), driven month by month from opening on the line's 0.5 m grid by a seeded numpy
Generator (seed :data:`SEED`). It is levelled every 6 months for 8 years (17 surveys, the first at
opening) at one point every 5 m (401 points, chainage 0-2000 m), each reading with the scenario's
levelling noise (``monitoring.levelling_noise_m``, 0.5 mm), written in mm to 0.01 mm.

The works history is a few shimmings and groutings of the sections that settle most, laid out
after the fact: they are *not* fed back into the settlement (the grouting uplift is not
subtracted), so the file is an example of the format, not of a consistent maintenance record.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from .scenario import load_scenario
from .settlement_process import SettlementProcess

SEED = 20261222
LINE_LENGTH_M = 2000.0
POINT_SPACING_M = 5.0
SURVEY_MONTHS = 6
N_SURVEYS = 17
START = np.datetime64("2018-03-01")


def make(out_dir: Path) -> tuple[Path, Path]:
    """Write example_survey.csv and example_works.csv into ``out_dir``; their paths."""
    sc = load_scenario("default")
    rng = np.random.default_rng(SEED)
    dx = sc.line.grid_dx_m
    x = np.arange(int(round(LINE_LENGTH_M / dx)) + 1) * dx
    proc = SettlementProcess(sc, x, LINE_LENGTH_M, rng)
    step = int(round(POINT_SPACING_M / dx))
    pts = x[::step]
    noise = sc.monitoring.levelling_noise_m
    out_dir.mkdir(parents=True, exist_ok=True)
    survey_path, works_path = out_dir / "example_survey.csv", out_dir / "example_works.csv"
    last = None
    with open(survey_path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["date", "chainage_m", "settlement_mm"])
        for k in range(N_SURVEYS):
            if k:
                for _ in range(SURVEY_MONTHS):
                    proc.step()
            date = (START.astype("datetime64[M]") + k * SURVEY_MONTHS).astype("datetime64[D]")
            s = proc.settlement_m()[::step] + noise * rng.standard_normal(pts.size)
            last = s
            for c, v in zip(pts, s):
                w.writerow([str(date), f"{c:g}", f"{1e3 * v:.2f}"])
    # works: the three deepest 100 m sections of the last survey, shimmed and later grouted
    sec = sc.line.section_length_m
    n_sec = int(LINE_LENGTH_M / sec)
    depth = np.array([last[(pts >= i * sec) & (pts < (i + 1) * sec)].max() for i in range(n_sec)])
    worst = np.sort(np.argsort(depth)[-3:])
    rows = []
    for j, i in enumerate(worst.tolist()):
        a, b = i * sec, (i + 1) * sec
        shim = (START.astype("datetime64[M]") + 30 + 12 * j).astype("datetime64[D]") + 14
        grout = shim.astype("datetime64[M]") + 24
        rows.append((str(shim), a, b, "shim", f"{rng.uniform(3.0, 8.0):.1f}", ""))
        rows.append((str(grout.astype("datetime64[D]") + 9), a, b, "grout", "",
                     f"{rng.uniform(4.0, 12.0):.1f}"))
    rows.sort(key=lambda r: r[0])
    with open(works_path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["date", "start_chainage_m", "end_chainage_m", "work", "shim_mm", "uplift_mm"])
        for r in rows:
            w.writerow([r[0], f"{r[1]:g}", f"{r[2]:g}", *r[3:]])
    return survey_path, works_path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tunnelgym.survey_example", description=__doc__.split("\n\n")[0])
    p.add_argument("--out-dir", type=Path, default=Path(__file__).resolve().parent / "data")
    args = p.parse_args(argv)
    for path in make(args.out_dir):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
