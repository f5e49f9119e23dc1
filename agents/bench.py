"""The benchmark table: every heuristic, the tuned heuristics and the shipped learnt policies.

::

    rows = run_bench("tunnelgym/TunnelMaintenanceSmall-v0", n_episodes=1000, seed=1000, executor=ex)
    write_bench(rows, "outputs/bench")     # bench.md, bench.csv, bench.json, bench.png

Every policy runs on the same reset seeds ``seed .. seed + n_episodes - 1``
(:func:`agents.parallel_evaluation.evaluate_parallel`), so the table's paired differences are
per-seed: each row has the mean difference of its cost to the best heuristic's (the heuristic or
tuned heuristic with the lowest mean cost, the yardstick), with a 95 % bootstrap CI, and the
relative saving ``-mean_difference / yardstick mean cost``.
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

COLUMNS = ("policy", "kind", "n_episodes", "mean_cost", "se_cost", "ci_low", "ci_high", "safety_incidents",
           "comfort_exceedances", "restricted_section_months", "works", "terminated_fraction",
           "diff_vs_best_heuristic", "diff_ci_low", "diff_ci_high", "saving_vs_best_heuristic")


def _env_of(spec: PolicySpec) -> str | None:
    if spec.path is None:
        return None
    try:
        return json.loads(Path(spec.path).read_text(encoding="utf-8")).get("env_id")
    except (OSError, ValueError):
        return None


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
            "policy": spec.name, "kind": spec.kind + (" (tuned)" if spec.heuristic else ""),
            "n_episodes": s["n_episodes"], "mean_cost": s["mean_cost"], "se_cost": s["se_cost"],
            "ci_low": s["ci_low"], "ci_high": s["ci_high"],
            "safety_incidents": s["mean_safety_incidents"], "comfort_exceedances": s["mean_comfort_exceedances"],
            "restricted_section_months": s["mean_restricted_section_months"], "works": s["mean_works"],
            "terminated_fraction": s["terminated_fraction"], "diff_vs_best_heuristic": d["mean"],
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
           f"policy); cost in M CNY per episode, 95 % bootstrap CIs; difference = policy - "
           f"{rows[0]['best_heuristic']} (best heuristic), paired by seed.", "",
           "| policy | kind | mean cost | 95 % CI | safety incidents / ep. | comfort exceedances / ep. | "
           "restricted section-months / ep. | works / ep. | difference vs best heuristic [95 % CI] |",
           "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {r['policy']} | {r['kind']} | {_fmt(r['mean_cost'])} | [{_fmt(r['ci_low'])}, "
                   f"{_fmt(r['ci_high'])}] | {_fmt(r['safety_incidents'], 3)} | {_fmt(r['comfort_exceedances'], 3)} | "
                   f"{_fmt(r['restricted_section_months'], 3)} | {_fmt(r['works'], 3)} | "
                   f"{_fmt(r['diff_vs_best_heuristic'])} [{_fmt(r['diff_ci_low'])}, {_fmt(r['diff_ci_high'])}] |")
    return "\n".join(out) + "\n"




def plot_bench(rows: list[dict[str, Any]], path: str | os.PathLike, env_id: str) -> Path:
    """Horizontal bars of mean cost with their 95 % CIs, written atomically (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [r["policy"] for r in rows]
    mean = [r["mean_cost"] for r in rows]
    err = [[max(0.0, r["mean_cost"] - r["ci_low"]) if math.isfinite(r["ci_low"]) else 0.0 for r in rows],
           [max(0.0, r["ci_high"] - r["mean_cost"]) if math.isfinite(r["ci_high"]) else 0.0 for r in rows]]
    colours = ["tab:blue" if r["kind"] == "heuristic" else "tab:green" if "tuned" in r["kind"] else "tab:orange"
               for r in rows]
    fig, ax = plt.subplots(figsize=(7.5, 0.45 * len(rows) + 1.4))
    ax.barh(range(len(rows)), mean, xerr=err, color=colours, capsize=3)
    ax.set_yticks(range(len(rows)), names)
    ax.invert_yaxis()
    ax.set_xlabel("mean cost per episode, M CNY (95 % bootstrap CI)")
    ax.set_title(f"{env_id}, {rows[0]['n_episodes']} episodes", fontsize=10)
    ax.grid(axis="x", alpha=0.3)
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
