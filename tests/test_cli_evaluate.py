"""tunnelgym evaluate: JSON fields, paired difference, errors."""

from __future__ import annotations

import json

import numpy as np

from agents.evaluation import evaluate_policy_episodes, summarize
from agents.heuristics import make_heuristic
from tunnelgym.cli import main

ARGS = ["evaluate", "--episodes", "3", "--horizon-months", "6", "--seed", "4"]


def test_json_matches_the_harness(capsys):
    assert main(ARGS + ["--policy", "threshold-maintenance", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("policy", "mean_cost", "ci_low", "ci_high", "mean_safety_incidents",
                "mean_comfort_exceedances", "mean_works"):
        assert key in out
    import gymnasium as gym

    env_id = "tunnelgym/TunnelMaintenanceSmall-v1"
    kw = {"horizon_months": 6, "max_episode_steps": 6}
    pol = make_heuristic("threshold-maintenance", gym.make(env_id, **kw))
    ref = summarize(evaluate_policy_episodes(pol, env_id, 3, 4, env_kwargs=kw), seed=4)
    assert out["mean_cost"] == ref["mean_cost"]
    assert out["ci_low"] <= out["mean_cost"] <= out["ci_high"]
    for key in ("mean_safety_incidents", "safety_incidents_ci_low", "safety_incidents_ci_high", "incident_fraction",
                "incident_fraction_ci_low", "incident_fraction_ci_high", "mean_months", "months_ci_low",
                "months_ci_high"):
        assert out[key] == ref[key], key
    assert out["incident_fraction_ci_low"] <= out["incident_fraction"] <= out["incident_fraction_ci_high"]
    assert out["mean_months"] == out["months_ci_low"] == out["months_ci_high"] == 6.0   # every episode 6 months
    assert "terminated_fraction" not in out


def test_against_itself_is_zero(capsys):
    assert main(ARGS + ["--policy", "do-nothing", "--against", "do-nothing", "--json"]) == 0
    a = json.loads(capsys.readouterr().out)["against"]
    assert a["mean_difference"] == 0.0 and a["ci_low"] == 0.0 and a["ci_high"] == 0.0
    assert a["safety_incidents_difference"] == 0.0
    assert a["safety_incidents_difference_ci_low"] == a["safety_incidents_difference_ci_high"] == 0.0


def test_table_output(capsys):
    assert main(ARGS + ["--policy", "practice-rules"]) == 0
    text = capsys.readouterr().out
    assert "mean cost" in text and "95 % CI" in text and np.isfinite(len(text))
    lines = {line.split("  ")[0]: line for line in text.splitlines()}
    assert "95 % CI [" in lines["safety incidents / episode"]
    assert " %, 95 % CI (Wilson) [" in lines["episodes with an incident"]
    assert lines["months run / episode"].split()[-1] == "6"              # all 6 months: the value, no CI
    assert "ended by an incident" not in text


def test_against_prints_the_incident_difference(capsys):
    from agents.evaluation import paired_difference

    assert main(ARGS + ["--policy", "do-nothing", "--against", "practice-rules"]) == 0
    text = capsys.readouterr().out
    line = next(t for t in text.splitlines() if t.startswith("incidents / episode difference vs practice-rules"))
    import gymnasium as gym

    env_id = "tunnelgym/TunnelMaintenanceSmall-v1"
    kw = {"horizon_months": 6, "max_episode_steps": 6}
    env = gym.make(env_id, **kw)
    a, b = (evaluate_policy_episodes(make_heuristic(n, env), env_id, 3, 4, env_kwargs=kw)
            for n in ("do-nothing", "practice-rules"))
    d = paired_difference(a, b, metric="safety_incidents", seed=4)
    assert line.split("(paired)")[1].strip() == f"{d['mean']:.3g}, 95 % CI [{d['ci_low']:.3g}, {d['ci_high']:.3g}]"
    assert "cost difference vs practice-rules (paired)" in text


def test_errors(capsys):
    assert main(ARGS + ["--policy", "nope"]) == 2
    assert "policy='nope' is neither a heuristic" in capsys.readouterr().err
    assert main(ARGS + ["--policy", "do-nothing", "--env", "tunnelgym/Nope-v0"]) == 2
    assert "is not a registered id" in capsys.readouterr().err
    assert main(["evaluate", "--policy", "do-nothing", "--episodes", "0"]) == 2
    assert main(["evaluate", "--policy", "do-nothing", "--scenario", "no_such_file.yaml",
                 "--episodes", "1"]) == 2
    assert "scenario='no_such_file.yaml' is invalid" in capsys.readouterr().err


def _interrupt_chunk(monkeypatch, at: int) -> None:
    """Make the ``at``-th chunk evaluated in this process raise KeyboardInterrupt (a Ctrl-C)."""
    import agents.parallel_evaluation as pe

    real = pe.evaluate_chunk
    calls = []

    def chunk(task):
        calls.append(task)
        if len(calls) == at:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(pe, "evaluate_chunk", chunk)


def test_interrupted_evaluation_reports_the_finished_episodes(capsys, monkeypatch):
    args = ["evaluate", "--policy", "practice-rules", "--episodes", "30", "--horizon-months", "6", "--seed", "4",
            "--workers", "1", "--no-progress"]                     # 3 in-process chunks of 10 episodes
    _interrupt_chunk(monkeypatch, 3)
    assert main(args + ["--json"]) == 130
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert "interrupted: 20 of 30 episodes of practice-rules finished" in captured.err
    assert "Traceback" not in captured.err
    assert out["interrupted"] is True and out["n_episodes"] == 20 and out["n_episodes_requested"] == 30
    monkeypatch.undo()
    assert main(args[:4] + ["20"] + args[5:] + ["--json"]) == 0      # the same 20 seeds, uninterrupted
    ref = json.loads(capsys.readouterr().out)
    assert {k: out[k] for k in ref if k != "n_episodes"} == {k: ref[k] for k in ref if k != "n_episodes"}
    _interrupt_chunk(monkeypatch, 2)
    assert main(args) == 130
    text = capsys.readouterr().out
    assert "10 of 30, interrupted (seeds 4..13)" in text and "95 % CI [" in text


def test_interrupted_against_pairs_the_finished_seeds(capsys, monkeypatch):
    _interrupt_chunk(monkeypatch, 5)                                  # the second chunk of the second policy
    assert main(["evaluate", "--policy", "do-nothing", "--against", "do-nothing", "--episodes", "30",
                 "--horizon-months", "6", "--workers", "1", "--json"]) == 130
    out = json.loads(capsys.readouterr().out)
    assert out["n_episodes"] == 30 and out["against"]["n_episodes"] == 10
    assert out["against"]["mean_difference"] == 0.0
