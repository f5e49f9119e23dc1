"""``tunnelgym whatif``: run a maintenance environment month by month along a written plan.

The plan format and the run live in :mod:`agents.whatif` (imported when the command runs; the
import direction agents -> tunnelgym -> solver holds for every module the environments load).
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings

from ..json_output import json_safe
from .options import nonneg_int

WHATIF_HELP = "run a what-if maintenance plan month by month (CSV, figures, summary)"
WHATIF_DESCRIPTION = (
    "Run one episode of a tunnelgym maintenance environment along a plan (YAML: per month and "
    "section the works, none/shim/grout, and speed limits in km/h; optionally a heuristic or a "
    "saved policy for the rest; see tunnelgym/plans/example.yaml). Months count from 1, sections "
    "from 0; planned speed limits hold until the plan changes them, works are one-off. The plan "
    "is checked in full before the first month runs. Writes months.csv (one row per month: costs "
    "by part, indices, speeds, settlement per section), sections.csv, summary.json and the "
    "figures settlement.png, indices.png, cost.png to --out, and prints a summary. Planned works "
    "the environment overrode (masked or over the monthly capacity) are reported as warnings.")


def add_whatif_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--plan", required=True, metavar="PLAN.yaml",
                   help="the plan file (format: tunnelgym/plans/example.yaml)")
    p.add_argument("--scenario", default=None, metavar="NAME_OR_FILE",
                   help="scenario preset or YAML file, replacing the plan's (default: the plan's)")
    p.add_argument("--seed", type=nonneg_int, default=0, metavar="S",
                   help="reset seed of the episode, >= 0 (default: %(default)s)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="folder for months.csv, sections.csv, summary.json and the figures")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def _table(s: dict, out: str) -> str:
    cost = s["cost"]
    rows = [("plan", f"{s['plan']}" + (f" ({s['description']})" if s["description"] else "")),
            ("env", f"{s['env']} ({s['n_sections']} sections, scenario {s['scenario']})"),
            ("seed", str(s["seed"])),
            ("rest of the plan", s["rest"] or "none (no works, line speed where not planned)"),
            ("months run", f"{s['months_run']} of {s['horizon_months']}"
             + (f" (ended by an incident in month {s['terminated_month']})" if s["terminated_month"] else ""))]
    rows += [(f"cost: {p}", f"{cost[p]:.4g}") for p in ("works", "delay", "comfort", "safety")]
    rows.append(("cost: total", f"{cost['total']:.4g}"))
    inc = s["incidents"]
    rows.append(("safety incidents", str(len(inc)) + (" (" + ", ".join(
        f"month {i['month']} section {i['section']}" for i in inc) + ")" if inc else "")))
    rows.append(("comfort exceedances", f"{s['comfort_exceedances']} section-months"))
    rows.append(("restricted section-months", str(s["restricted_section_months"])))
    wp, wr = s["works_by_origin"]["plan"], s["works_by_origin"]["rest"]
    rows.append(("works", f"shim {s['works']['shim']}, grout {s['works']['grout']} (planned: shim "
                          f"{wp['shim']}, grout {wp['grout']}; rest: shim {wr['shim']}, grout {wr['grout']})"))
    rows.append(("overridden", f"planned {s['overridden_planned']}, rest {s['overridden_rest']}"))
    w = max(len(k) for k, _ in rows)
    lines = [f"{k:<{w}}  {v}" for k, v in rows]
    lines.append(f"(costs in the scenario's reward unit, {s['cost_unit_cny']:g} CNY)")
    lines.append(f"written to {out}: " + ", ".join(s.get("files", {})))
    return "\n".join(lines) + "\n"


def run_whatif(args: argparse.Namespace) -> int:
    from agents.whatif import WhatIfWarning, describe_override, load_plan
    from agents.whatif import run_whatif as run

    plan = load_plan(args.plan, scenario=args.scenario)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", WhatIfWarning)   # reported below, one line each
        result = run(plan, args.seed, out_dir=args.out, scenario=args.scenario)
    s = result.summary
    for o in result.overridden:
        if o["origin"] == "plan":
            print(f"tunnelgym: warning: {describe_override(o)}", file=sys.stderr)
    if s["not_applied"]:
        print(f"tunnelgym: warning: the episode ended by a safety incident in month "
              f"{s['terminated_month']}: {len(s['not_applied'])} later plan entries were not applied",
              file=sys.stderr)
    if args.json:
        print(json.dumps(json_safe(s), allow_nan=False))
        return 0
    sys.stdout.write(_table(s, args.out))
    return 0
