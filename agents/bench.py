"""The benchmark table: every heuristic, the tuned heuristics and the shipped learnt policies.

::

    rows = run_bench("tunnelgym/TunnelMaintenanceSmall-v1", n_episodes=1000, seed=1000, executor=ex)
    write_bench(rows, "outputs/bench")     # bench.md, bench.csv, bench.json, bench.png

Every policy runs on the same reset seeds ``seed .. seed + n_episodes - 1``
(:func:`agents.parallel_evaluation.evaluate_parallel`), so the table's paired differences are
per-seed: each row has the mean difference of its cost to the best heuristic's (the heuristic or
tuned heuristic with the lowest mean cost, the yardstick), with a 95 % bootstrap CI, and the
relative saving ``-mean_difference / yardstick mean cost``.

Safety is reported beside the cost, not only through it: incidents per episode (bootstrap CI),
the fraction of episodes with any incident (Wilson score interval) and the months run per
episode (bootstrap CI), from :func:`agents.evaluation.summarize`.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import Any, Sequence

from solver.atomic_io import atomic_write_text
from tunnelgym.json_output import json_safe as _json_safe

from .evaluation import EpisodeStats, paired_difference, summarize
from .heuristics import HEURISTICS
from .parallel_evaluation import evaluate_parallel
from .policy_spec import PolicySpec, policy_spec, shipped_policies

COLUMNS = ("policy", "kind", "n_episodes", "mean_cost", "se_cost", "ci_low", "ci_high",
           "safety_incidents", "safety_incidents_ci_low", "safety_incidents_ci_high",
           "incident_fraction", "incident_fraction_ci_low", "incident_fraction_ci_high",
           "months", "months_ci_low", "months_ci_high",
           "comfort_exceedances", "restricted_section_months", "works",
           "diff_vs_best_heuristic", "diff_ci_low", "diff_ci_high", "saving_vs_best_heuristic")
"""Keys of a row: costs per episode in the reward unit; ``safety_incidents`` incidents per
episode (bootstrap CI), ``incident_fraction`` the fraction of episodes with any incident (Wilson
score interval), ``months`` months run per episode (bootstrap CI); the other counts per episode."""


def _env_of(spec: PolicySpec) -> str | None:
    if spec.path is None:
        return None
    try:
        return json.loads(Path(spec.path).read_text(encoding="utf-8")).get("env_id")
    except (OSError, ValueError):
        return None


def _kind_of(spec: PolicySpec) -> str:
    """"heuristic", "heuristic (tuned)" (from a tuned-heuristic file), "heuristic (set)" (named
    with parameters, ``NAME:key=value``) or "learnt"."""
    if spec.kind == "heuristic" and spec.path is not None:
        return "heuristic (tuned)"
    if spec.kind == "heuristic" and spec.params:
        return "heuristic (set)"
    return spec.kind


def bench_specs(env_id: str, policies: Sequence[str] | None = None) -> list[PolicySpec]:
    """The heuristics, then the shipped tuned heuristics and learnt policies made for ``env_id``
    (or the named ``policies``, resolved by :func:`agents.policy_spec.policy_spec`)."""
    if policies is not None:
        return [policy_spec(p) for p in policies]
    specs = [policy_spec(name) for name in HEURISTICS]
    for name in shipped_policies():
        spec = policy_spec(name)
        if _env_of(spec) == env_id:
            specs.append(spec)
    return specs


def run_bench(env_id: str, n_episodes: int, seed: int, env_kwargs: dict | None = None,
              policies: Sequence[str] | None = None, executor: Any = None, progress: bool = False,
              n_resamples: int = 9999) -> list[dict[str, Any]]:
    """One row per policy (keys :data:`COLUMNS`), in the order of :func:`bench_specs`."""
    specs = bench_specs(env_id, policies)
    if not specs:
        raise ValueError("policies is empty: nothing to benchmark")
    stats: list[EpisodeStats] = [evaluate_parallel(s, env_id, n_episodes, seed, env_kwargs, executor,
                                                   progress=progress) for s in specs]
    summaries = [summarize(st, n_resamples=n_resamples, seed=seed) for st in stats]
    heur = [i for i, s in enumerate(specs) if s.kind == "heuristic"]
    best = min(heur or range(len(specs)), key=lambda i: summaries[i]["mean_cost"])
    rows = []
    for spec, st, s in zip(specs, stats, summaries):
        d = paired_difference(st, stats[best], n_resamples=n_resamples, seed=seed)
        ref = summaries[best]["mean_cost"]
        rows.append({
            "policy": spec.name, "kind": _kind_of(spec),
            "n_episodes": s["n_episodes"], "mean_cost": s["mean_cost"], "se_cost": s["se_cost"],
            "ci_low": s["ci_low"], "ci_high": s["ci_high"],
            "safety_incidents": s["mean_safety_incidents"],
            "safety_incidents_ci_low": s["safety_incidents_ci_low"],
            "safety_incidents_ci_high": s["safety_incidents_ci_high"],
            "incident_fraction": s["incident_fraction"], "incident_fraction_ci_low": s["incident_fraction_ci_low"],
            "incident_fraction_ci_high": s["incident_fraction_ci_high"],
            "months": s["mean_months"], "months_ci_low": s["months_ci_low"], "months_ci_high": s["months_ci_high"],
            "comfort_exceedances": s["mean_comfort_exceedances"],
            "restricted_section_months": s["mean_restricted_section_months"], "works": s["mean_works"],
            "diff_vs_best_heuristic": d["mean"],
            "diff_ci_low": d["ci_low"], "diff_ci_high": d["ci_high"],
            "saving_vs_best_heuristic": -d["mean"] / ref if ref else math.nan,
            "best_heuristic": specs[best].name})
    return rows


def _fmt(v: Any, digits: int = 4) -> str:
    if isinstance(v, float):
        return "n/a" if not math.isfinite(v) else f"{v:.{digits}g}"
    return str(v)


def markdown_table(rows: list[dict[str, Any]], env_id: str, seed: int) -> str:
    """The table as Markdown (costs in the reward unit, million CNY by default)."""
    n = rows[0]["n_episodes"]
    out = [f"Benchmark on `{env_id}`: {n} episodes, reset seeds {seed}..{seed + n - 1} (the same for every "
           f"policy); cost in M CNY per episode; 95 % CIs: bootstrap, Wilson score for the episodes with an "
           f"incident; difference = policy - {rows[0]['best_heuristic']} (best heuristic), paired by seed.", "",
           "| policy | kind | mean cost [95 % CI] | incidents / ep. [95 % CI] | episodes with an incident "
           "[95 % CI] | months run | comfort exceedances / ep. | restricted section-months / ep. | works / ep. | "
           "difference vs best heuristic [95 % CI] |",
           "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {r['policy']} | {r['kind']} | {_with_ci(r, 'mean_cost', 'ci')} | "
                   f"{_with_ci(r, 'safety_incidents', 'safety_incidents_ci', 3)} | "
                   f"{_with_ci(r, 'incident_fraction', 'incident_fraction_ci', 3, percent=True)} | "
                   f"{_with_ci(r, 'months', 'months_ci', 4)} | {_fmt(r['comfort_exceedances'], 3)} | "
                   f"{_fmt(r['restricted_section_months'], 3)} | {_fmt(r['works'], 3)} | "
                   f"{_with_ci(r, 'diff_vs_best_heuristic', 'diff_ci')} |")
    return "\n".join(out) + "\n"


def _with_ci(row: dict[str, Any], key: str, ci: str, digits: int = 4, percent: bool = False) -> str:
    """``value [low, high]`` of ``row[key]`` and ``row[ci + "_low" / "_high"]`` (in percent with
    ``percent``); the value alone when the interval is that point (all episodes equal)."""
    scale, unit = (100.0, " %") if percent else (1.0, "")
    v, lo, hi = (float(row[k]) * scale for k in (key, f"{ci}_low", f"{ci}_high"))
    if lo == hi == v:
        return f"{_fmt(v, digits)}{unit}"
    return f"{_fmt(v, digits)}{unit} [{_fmt(lo, digits)}, {_fmt(hi, digits)}]"


def _errors(rows: list[dict[str, Any]], key: str, ci: str) -> list[list[float]]:
    """``xerr`` of ``row[key]`` from its CI bounds (0 where a bound is not finite)."""
    return [[max(0.0, r[key] - r[f"{ci}_low"]) if math.isfinite(r[f"{ci}_low"]) else 0.0 for r in rows],
            [max(0.0, r[f"{ci}_high"] - r[key]) if math.isfinite(r[f"{ci}_high"]) else 0.0 for r in rows]]


def plot_bench(rows: list[dict[str, Any]], path: str | os.PathLike, env_id: str) -> Path:
    """Two panels of horizontal bars, the policies in the rows' order and coloured by kind: mean
    cost and incidents per episode, each with its 95 % bootstrap CI; written atomically (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [r["policy"] for r in rows]
    colours = ["tab:green" if "tuned" in r["kind"] else "tab:blue" if r["kind"].startswith("heuristic")
               else "tab:orange" for r in rows]
    fig, (ax_cost, ax_inc) = plt.subplots(1, 2, sharey=True, figsize=(11.0, 0.45 * len(rows) + 1.6))
    y = range(len(rows))
    ax_cost.barh(y, [r["mean_cost"] for r in rows], xerr=_errors(rows, "mean_cost", "ci"), color=colours, capsize=3)
    ax_inc.barh(y, [r["safety_incidents"] for r in rows], xerr=_errors(rows, "safety_incidents", "safety_incidents_ci"),
                color=colours, capsize=3)
    ax_cost.set_yticks(y, names)
    ax_cost.invert_yaxis()                         # (shared: both panels top-down in the rows' order)
    ax_cost.set_xlabel("mean cost per episode, M CNY (95 % bootstrap CI)")
    ax_inc.set_xlabel("safety incidents per episode (95 % bootstrap CI)")
    for ax in (ax_cost, ax_inc):
        ax.grid(axis="x", alpha=0.3)
    fig.suptitle(f"{env_id}, {rows[0]['n_episodes']} episodes", fontsize=10)
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, p)
    return p


def write_bench(rows: list[dict[str, Any]], out_dir: str | os.PathLike, env_id: str, seed: int) -> dict[str, Path]:
    """``bench.md``, ``bench.csv``, ``bench.json`` and ``bench.png`` in ``out_dir`` (atomic writes)."""
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(COLUMNS), extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    paths = {"md": atomic_write_text(d / "bench.md", markdown_table(rows, env_id, seed)),
             "csv": atomic_write_text(d / "bench.csv", buf.getvalue()),
             "json": atomic_write_text(d / "bench.json", json.dumps(_json_safe(rows), indent=1) + "\n")}
    paths["png"] = plot_bench(rows, d / "bench.png", env_id)
    return paths


__all__ = ["run_bench", "write_bench", "bench_specs", "markdown_table", "plot_bench", "COLUMNS"]
