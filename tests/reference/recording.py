"""A recording of seeded episodes, for proving a refactor of the environment bit-identical.

::

    python -m tests.reference.recording --write   # record (before a refactor)
    python -m tests.reference.recording           # replay and compare (after it), exit 1 on a change

Every case of :data:`CASES` (the three v1 ids, the flat and the dict observation, several
policies, the fragile line where incidents and emergency restrictions happen, and the evaluation
harness's lean path) is run from its reset seed, and every step is reduced to

* ``digest``: SHA-256 (first 16 hex digits) of the observation, reward, flags, action mask and
  the whole ``info`` in a canonical form (arrays by dtype, shape and bytes; floats by their
  exact hexadecimal value): equal digests are equal steps, bit for bit;
* ``summary``: a few float64 sums (observation, reward, indices, settlement, rail profile) kept
  exactly, which another CPU (other SIMD paths in numba's and scipy.fft's kernels) reproduces
  only to rounding.

:func:`compare` checks the digests where the recording was made on this CPU with these library
versions (:func:`machine`) and the summaries to ``rtol`` elsewhere, and names the first step of
each case that differs.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import platform
import sys
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
RECORDING = HERE / "episode_recording.json"
FRAGILE = ROOT / "results" / "v1" / "fragile.yaml"
#: months per recorded episode (long enough for works, overrides and, on the fragile line, incidents)
MONTHS = 24
#: (name, env id, observation form, policy, scenario or None, reset seed)
CASES: tuple[tuple[str, str, str, str, str | None, int], ...] = tuple(
    [(f"{short}-{obs}-{pol}", env_id, obs, pol, None, 7)
     for short, env_id in (("small", "tunnelgym/TunnelMaintenanceSmall-v1"),
                           ("standard", "tunnelgym/TunnelMaintenance-v1"),
                           ("large", "tunnelgym/TunnelMaintenanceLarge-v1"))
     for obs in ("flat", "dict")
     for pol in (("do-nothing", "random", "practice-rules") if obs == "flat" else ("random",))]
    + [("small-fragile-flat-index-guard", "tunnelgym/TunnelMaintenanceSmall-v1", "flat", "index-guard", "fragile", 3),
       ("small-fragile-flat-random", "tunnelgym/TunnelMaintenanceSmall-v1", "flat", "random", "fragile", 3)])
#: (name, env id, policy, scenario, first seed, episodes): the harness's per-episode statistics
HARNESS: tuple[tuple[str, str, str, str | None, int, int], ...] = (
    ("harness-small-practice-rules", "tunnelgym/TunnelMaintenanceSmall-v1", "practice-rules", None, 11, 3),
    ("harness-standard-threshold-maintenance", "tunnelgym/TunnelMaintenance-v1", "threshold-maintenance", None, 11, 2),
    ("harness-small-fragile-index-guard", "tunnelgym/TunnelMaintenanceSmall-v1", "index-guard", "fragile", 11, 3),
)


def machine() -> dict[str, str]:
    """What decides bit-identity beside the code: CPU model, Python, numpy, scipy, numba."""
    import numba
    import scipy

    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "machine": platform.machine(), "python": platform.python_version(),
            "numpy": np.__version__, "scipy": scipy.__version__, "numba": numba.__version__}


def canonical(x: Any) -> Any:
    """``x`` as JSON-able data that equals another's exactly when the two are bit-identical."""
    if isinstance(x, dict):
        return {str(k): canonical(v) for k, v in sorted(x.items(), key=lambda kv: str(kv[0]))}
    if isinstance(x, (list, tuple)):
        return [canonical(v) for v in x]
    if isinstance(x, np.ndarray):
        a = np.ascontiguousarray(x)
        return {"dtype": a.dtype.str, "shape": list(a.shape), "sha256": hashlib.sha256(a.tobytes()).hexdigest()}
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x).hex()
    if x is None or isinstance(x, str):
        return x
    return repr(x)


def _digest(*parts: Any) -> str:
    text = json.dumps([canonical(p) for p in parts], sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _sum(x: Any) -> float:
    if isinstance(x, dict):
        return float(sum(_sum(v) for _k, v in sorted(x.items())))
    return float(np.sum(np.asarray(x, dtype=np.float64)))


def _env_kwargs(scenario: str | None, observation: str = "flat") -> dict[str, Any]:
    kw: dict[str, Any] = {"horizon_months": MONTHS, "observation": observation}
    if scenario == "fragile":
        kw["scenario"] = str(FRAGILE)
    return kw


def _policy(name: str, env: Any):
    """``act(obs, mask) -> action``: a heuristic, or ``random`` (a seeded draw of allowed choices)."""
    if name == "random":
        rng = np.random.default_rng(12345)
        nvec = np.asarray(env.action_space.nvec)

        def act(_obs, mask):
            out, k = np.zeros(nvec.size, np.int64), 0
            for i, n in enumerate(nvec):
                allowed = np.flatnonzero(mask[k:k + n])
                out[i] = int(rng.choice(allowed)) if allowed.size else 0
                k += n
            return out
        return act
    from agents.heuristics import make_heuristic

    pol = make_heuristic(name, env)

    def act(obs, mask):
        return pol.predict(obs, action_masks=mask)[0]
    return act


def record_case(env_id: str, observation: str, policy: str, scenario: str | None, seed: int) -> list[dict]:
    """One episode of ``policy``: per step its digest and summary (the reset is step 0)."""
    import gymnasium as gym

    import tunnelgym  # noqa: F401  (registers the ids)

    env = gym.make(env_id, **_env_kwargs(scenario, observation))
    try:
        obs, info = env.reset(seed=seed)
        steps = [{"digest": _digest(obs, info), "summary": [_sum(obs)]}]
        act = _policy(policy, env.unwrapped)
        done = False
        while not done:
            mask = env.unwrapped.action_masks()
            obs, reward, terminated, truncated, info = env.step(act(obs, mask))
            done = terminated or truncated
            steps.append({"digest": _digest(obs, reward, terminated, truncated, mask, info),
                          "summary": [_sum(obs), float(reward), _sum(info["indices"]),
                                      _sum(info["settlement"]), _sum(info["rail_profile"])]})
        return steps
    finally:
        env.close()


def record_harness(env_id: str, policy: str, scenario: str | None, seed: int, n: int) -> list[dict]:
    """The evaluation harness's per-episode statistics (its lean-info path), one entry per episode."""
    import gymnasium as gym

    import tunnelgym  # noqa: F401
    from agents.evaluation import evaluate_policy_episodes
    from agents.heuristics import make_heuristic

    kw = _env_kwargs(scenario)
    spaces = gym.make(env_id, **kw)
    st = evaluate_policy_episodes(make_heuristic(policy, spaces.unwrapped), env_id, n, seed=seed, env_kwargs=kw)
    spaces.close()
    fields = ("cost", "comfort_exceedances", "safety_incidents", "restricted_section_months", "works", "steps",
              "terminated")
    return [{"digest": _digest(*[getattr(st, f)[i] for f in fields]),
             "summary": [float(getattr(st, f)[i]) for f in fields]} for i in range(n)]


def record_all() -> dict[str, Any]:
    """Every case of :data:`CASES` and :data:`HARNESS`, with the :func:`machine` they ran on."""
    cases = {name: record_case(env_id, obs, pol, scen, seed) for name, env_id, obs, pol, scen, seed in CASES}
    for name, env_id, pol, scen, seed, n in HARNESS:
        cases[name] = record_harness(env_id, pol, scen, seed, n)
    return {"months": MONTHS, "machine": machine(), "cases": cases}


def compare(old: dict[str, Any], new: dict[str, Any], rtol: float = 1e-9) -> list[str]:
    """What differs between two recordings, one line per case (empty: the same). Digests are
    compared where both ran on the same :func:`machine`, the summaries to ``rtol`` otherwise."""
    exact = old.get("machine") == new.get("machine")
    out = []
    for name in sorted(set(old["cases"]) | set(new["cases"])):
        a, b = old["cases"].get(name), new["cases"].get(name)
        if a is None or b is None:
            out.append(f"{name}: only in the {'new' if a is None else 'old'} recording")
            continue
        if len(a) != len(b):
            out.append(f"{name}: {len(a)} steps recorded, {len(b)} now")
            continue
        for k, (sa, sb) in enumerate(zip(a, b)):
            if exact and sa["digest"] != sb["digest"]:
                out.append(f"{name}: step {k} differs (digest {sa['digest']} recorded, {sb['digest']} now)")
                break
            if not np.allclose(sa["summary"], sb["summary"], rtol=rtol, atol=0.0):
                out.append(f"{name}: step {k} differs (summary {sa['summary']} recorded, {sb['summary']} now)")
                break
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.reference.recording", description=__doc__.split("\n")[0])
    ap.add_argument("--write", action="store_true", help=f"record into {RECORDING.relative_to(ROOT)}")
    args = ap.parse_args(argv)
    new = record_all()
    if args.write:
        tmp = RECORDING.with_suffix(".tmp")
        tmp.write_text(json.dumps(new, indent=0, sort_keys=True) + "\n")
        tmp.replace(RECORDING)
        print(f"recorded {len(new['cases'])} cases into {RECORDING}")
        return 0
    diff = compare(json.loads(RECORDING.read_text()), new)
    for line in diff:
        print(line)
    print("the same" if not diff else f"{len(diff)} case(s) differ")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
