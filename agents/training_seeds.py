"""A training recipe over several seeds: one run per seed, on a local pool or a Dask cluster.

::

    results = train_seeds("maskable-ppo", "tunnelgym/TunnelMaintenanceSmall-v1", [0, 1, 2, 3, 4],
                          "outputs/recipe", executor=ex, timesteps=200_000)
    summary = summarize_seeds("outputs/recipe")      # final evaluation cost per seed, mean, CI

Each seed trains in its own directory ``OUT/seed-<k>`` through :func:`agents.training.train`
(checkpoints, ``eval.csv``, ``policy.json``): a run that holds checkpoints is resumed, a
finished run (its ``policy.json`` present and its timesteps reached) is kept as it is, so the
same command continues an interrupted recipe. The runs are independent tasks on any
``concurrent.futures`` executor (:func:`solver.sweeps.parallel.make_executor`: local processes,
started by ``spawn`` so that no torch state crosses a fork, or Dask); each uses one torch
thread. ``OUT/seeds.json`` (atomically written) lists every run and the recipe's summary, and
``OUT/learning_curves.png`` draws the runs' learning curves and their mean.
"""

from __future__ import annotations

import json
import math
import os
import re
from concurrent.futures import Executor
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from solver.atomic_io import atomic_write_text

SEED_DIR = "seed-{seed}"
_RANGE = re.compile(r"^\s*(\d+)\s*(?:-\s*(\d+))?\s*$")


def parse_seeds(text: str) -> list[int]:
    """``"0-4"`` -> [0, 1, 2, 3, 4]; ``"0,3,7-9"`` -> [0, 3, 7, 8, 9] (each seed once, in order)."""
    out: list[int] = []
    for part in str(text).split(","):
        m = _RANGE.match(part)
        if m is None:
            raise ValueError(f"--seeds {text!r} is invalid: must be seeds >= 0 and ranges a-b separated by ',', "
                             f"e.g. 0-4 or 0,2,5-7 (got {part.strip()!r})")
        lo, hi = int(m.group(1)), int(m.group(2) if m.group(2) is not None else m.group(1))
        if hi < lo:
            raise ValueError(f"--seeds {text!r} is invalid: the range {lo}-{hi} is empty (must be a <= b)")
        out.extend(s for s in range(lo, hi + 1) if s not in out)
    if not out:
        raise ValueError(f"--seeds {text!r} is invalid: names no seed")
    return out


def run_dir_of(out_dir: str | os.PathLike, seed: int) -> Path:
    return Path(out_dir) / SEED_DIR.format(seed=int(seed))


def _finished(run_dir: Path, timesteps: int | None) -> bool:
    meta = run_dir / "policy.json"
    if not meta.is_file():
        return False
    if timesteps is None:
        return True
    try:
        done = json.loads(meta.read_text()).get("training", {}).get("timesteps", 0)
    except (OSError, ValueError):
        return False
    return int(done) >= int(timesteps)


def _train_task(task: tuple) -> dict[str, Any]:
    """One seed's run (a module-level function: it pickles to a worker process)."""
    algo, env_id, seed, run_dir, timesteps, kwargs = task
    from .training import latest_checkpoint, train

    run_dir = Path(run_dir)
    if _finished(run_dir, timesteps):
        return {"seed": seed, "run_dir": str(run_dir), "status": "kept"}
    resume = latest_checkpoint(run_dir) is not None
    r = train(algo, env_id, timesteps, seed, run_dir, resume=resume, **kwargs)
    return {"seed": seed, "run_dir": str(r.run_dir), "status": "resumed" if resume else "trained",
            "timesteps": r.timesteps, "wall_time_s": r.wall_time_s, "env_steps_per_s": r.env_steps_per_s}


def train_seeds(algo: str, env_id: str, seeds: Sequence[int], out_dir: str | os.PathLike,
                executor: Executor | None = None, timesteps: int | None = None,
                **train_kwargs: Any) -> list[dict[str, Any]]:
    """Train ``algo`` on ``env_id`` once per seed (module doc); ``train_kwargs`` go to every
    :func:`agents.training.train` call (``progress`` is off and ``torch_threads`` 1 unless given).
    Returns one record per seed (``status``: trained, resumed or kept) and writes ``seeds.json``
    and ``learning_curves.png`` into ``out_dir``."""
    from solver.sweeps.parallel import InProcessExecutor

    seeds = [int(s) for s in seeds]
    if not seeds or any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds={seeds!r} is invalid: must be distinct integers >= 0, at least one")
    if "resume" in train_kwargs or "seed" in train_kwargs:
        raise ValueError("train_seeds decides resume and seed per run: pass neither")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    kw = {"progress": False, "torch_threads": 1, **train_kwargs}
    tasks = [(algo, env_id, s, str(run_dir_of(out, s)), timesteps, kw) for s in seeds]
    ex = executor if executor is not None else InProcessExecutor()
    futures = [ex.submit(_train_task, t) for t in tasks]
    records = [f.result() for f in futures]
    write_summary(out, seeds)
    return records


def summarize_seeds(out_dir: str | os.PathLike, seeds: Sequence[int] | None = None,
                    confidence_level: float = 0.95) -> dict[str, Any]:
    """The recipe's runs in ``out_dir`` (every ``seed-<k>`` with an ``eval.csv``, or ``seeds``):
    per run the final evaluation's mean cost and the lowest along its curve, and over the runs the
    mean final cost with a t-interval (the runs are the sample: seeds are the unit of replication)."""
    from scipy import stats

    from .training import read_learning_curve

    out = Path(out_dir)
    if seeds is None:
        dirs = sorted((p for p in out.glob("seed-*") if (p / "eval.csv").is_file()),
                      key=lambda p: int(p.name.split("-", 1)[1]))
    else:
        dirs = [run_dir_of(out, s) for s in seeds]
    runs = []
    for d in dirs:
        curve = read_learning_curve(d)
        if not curve:
            continue
        costs = [r["mean_cost"] for r in curve]
        runs.append({"seed": int(d.name.split("-", 1)[1]), "run_dir": str(d),
                     "timesteps": int(curve[-1]["timesteps"]), "final_mean_cost": float(costs[-1]),
                     "best_mean_cost": float(np.nanmin(costs)), "evaluations": len(curve)})
    finals = np.array([r["final_mean_cost"] for r in runs], float)
    summary: dict[str, Any] = {"runs": runs, "n_runs": len(runs), "confidence_level": confidence_level}
    if finals.size:
        summary["mean_final_cost"] = float(finals.mean())
        if finals.size > 1:
            se = float(finals.std(ddof=1) / math.sqrt(finals.size))
            t = float(stats.t.ppf(0.5 + confidence_level / 2, finals.size - 1))
            summary.update(se_final_cost=se, ci_low=summary["mean_final_cost"] - t * se,
                           ci_high=summary["mean_final_cost"] + t * se)
    return summary


def write_summary(out_dir: str | os.PathLike, seeds: Sequence[int] | None = None) -> dict[str, Any]:
    """``seeds.json`` and, with at least one evaluated run, ``learning_curves.png`` in ``out_dir``."""
    from tunnelgym.json_output import json_safe

    from .learning_curves import load_runs, plot_learning_curves

    out = Path(out_dir)
    summary = summarize_seeds(out, seeds)
    atomic_write_text(out / "seeds.json", json.dumps(json_safe(summary), indent=1) + "\n")
    if summary["runs"]:
        runs = load_runs([r["run_dir"] for r in summary["runs"]])
        plot_learning_curves(runs, out / "learning_curves.png", title=f"{out.name}: {len(runs)} seeds")
    return summary


__all__ = ["parse_seeds", "train_seeds", "summarize_seeds", "write_summary", "run_dir_of"]
