"""Step time of the current environment against an earlier version of the package, in one run.

The earlier version is a git revision of this repository (``--baseline-ref``, default: the last
commit of environment v0), exported with ``git archive`` into a temporary directory and imported
from there by a subprocess; the current tree is timed by the same code in a subprocess of its own.
Both step the standard env (12 sections) with random actions (``action_space.seed(0)``, works
included), reset when an episode ends; v0 with ``safety.terminate_on_incident: false`` so that
its episodes are not cut short by incidents. After a warm-up (numba compilation, the evaluator's
caches), the two are timed in turn ``--repeat`` times; the table gives the median ms per step,
the range and the ratio current / baseline within each repetition.

Usage: python benchmarks/bench_env_versions.py [--baseline-ref REV] [--steps N] [--repeat R]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: the last commit whose environment was v0 (tunnelgym 0.1.0)
V0_REF = "0f7579b"

_TIMER = r"""
import json, os, sys, time
os.environ.setdefault("OMP_NUM_THREADS", "1")
import gymnasium as gym
import numpy as np
import tunnelgym
env_id = [i for i in tunnelgym.ENV_IDS if tunnelgym.ENV_IDS[i] == 12][0]
kw = {"scenario": {"safety": {"terminate_on_incident": False}}} if env_id.endswith("-v0") else {}
env = gym.make(env_id, **kw).unwrapped
steps, repeat = int(sys.argv[1]), int(sys.argv[2])
env.reset(seed=0)
env.action_space.seed(0)
acts = [env.action_space.sample() for _ in range(steps)]
for a in acts[:200]:
    _, _, term, trunc, _ = env.step(a)
    if term or trunc:
        env.reset()
out = []
sys.stdout.write("ready\n")
sys.stdout.flush()
for _ in range(repeat):
    sys.stdin.readline()          # this version's turn
    env.reset(seed=1)
    t = time.perf_counter()
    for a in acts:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    out.append(1e3 * (time.perf_counter() - t) / len(acts))
    sys.stdout.write(json.dumps({"id": env_id, "ms": out[-1]}) + "\n")
    sys.stdout.flush()
"""


def export(ref: str, into: Path) -> Path:
    """The tree of git revision ``ref`` written into ``into`` (``git archive``)."""
    archive = into / "tree.tar"
    with archive.open("wb") as fh:
        subprocess.run(["git", "-C", str(ROOT), "archive", ref], check=True, stdout=fh)
    with tarfile.open(archive) as tar:
        tar.extractall(into / "tree", filter="data")
    return into / "tree"


def _start(tree: Path, steps: int, repeat: int, cache: Path | None = None) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(tree))
    if cache is not None:          # the exported tree compiles into a cache of its own
        env["NUMBA_CACHE_DIR"] = str(cache)
    return subprocess.Popen([sys.executable, "-c", _TIMER, str(steps), str(repeat)], cwd=str(tree), env=env,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline-ref", default=V0_REF, help=f"git revision of the baseline (default {V0_REF}: v0)")
    ap.add_argument("--steps", type=int, default=2000, help="random steps per repetition (default 2000)")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions, interleaved (default 3)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        base_tree = export(args.baseline_ref, Path(tmp))
        procs = {"baseline": _start(base_tree, args.steps, args.repeat, cache=Path(tmp) / "numba-cache"),
                 "current": _start(ROOT, args.steps, args.repeat)}
        ms: dict[str, list[float]] = {"baseline": [], "current": []}
        ids: dict[str, str] = {}
        for name, p in procs.items():      # both warmed up (compiled, caches filled)
            if p.stdout.readline().strip() != "ready":
                raise RuntimeError(f"the {name} version failed to start (see its error above)")
        for _ in range(args.repeat):       # one repetition of each in turn, never both at once
            for name, p in procs.items():
                p.stdin.write("\n")
                p.stdin.flush()
                rec = json.loads(p.stdout.readline())
                ms[name].append(rec["ms"])
                ids[name] = rec["id"]
        for p in procs.values():
            p.stdin.close()
            p.wait(timeout=60)
    b, c = np.array(ms["baseline"]), np.array(ms["current"])
    print(f"Standard env, {args.steps} random steps, {args.repeat} repetitions in turn "
          f"(baseline: {args.baseline_ref}, {ids['baseline']}; current: {ids['current']})\n")
    print("| version | ms per step (median) | range | ratio current / baseline |")
    print("|---|---:|---:|---:|")
    print(f"| {ids['baseline']} | {np.median(b):.3f} | {b.min():.3f}-{b.max():.3f} | 1 |")
    r = c / b
    print(f"| {ids['current']} | {np.median(c):.3f} | {c.min():.3f}-{c.max():.3f} | "
          f"{np.median(r):.2f} ({r.min():.2f}-{r.max():.2f}) |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
