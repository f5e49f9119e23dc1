"""A recipe over several seeds: one run per seed, resumable, the same on a pool as in-process."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("sb3_contrib")

import yaml

import tunnelgym  # noqa: F401
from agents.training_seeds import parse_seeds, summarize_seeds
from tunnelgym.cli import main

SMALL = "tunnelgym/TunnelMaintenanceSmall-v1"
HP = {"policy": "MlpPolicy", "n_steps": 50, "batch_size": 50, "n_epochs": 1, "normalize": True,
      "policy_kwargs": {"net_arch": [16]}}


def test_parse_seeds():
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert parse_seeds("0, 3,7-9,3") == [0, 3, 7, 8, 9]
    for bad, match in (("4-2", "range 4-2 is empty"), ("a", "must be seeds"), ("-1", "must be seeds"),
                       ("", "must be seeds")):
        with pytest.raises(ValueError, match=match):
            parse_seeds(bad)


def _args(tmp_path, out, workers):
    hp = tmp_path / "hp.yml"
    hp.write_text(yaml.safe_dump({SMALL: HP}))
    return ["train", "--algo", "ppo", "--env", SMALL, "--timesteps", "100", "--n-envs", "2", "--seeds", "0-1",
            "--workers", str(workers), "--out", str(out), "--hyperparams", str(hp), "--horizon-months", "6",
            "--eval-freq", "0", "--eval-episodes", "1", "--no-tensorboard", "--json"]


def test_seeds_train_one_run_each_and_resume(tmp_path, capsys):
    a = tmp_path / "inproc"
    assert main(_args(tmp_path, a, 1)) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["status"] for r in out["runs"]] == ["trained", "trained"]
    assert [r["seed"] for r in out["summary"]["runs"]] == [0, 1]
    assert (a / "seed-0" / "policy.json").is_file() and (a / "learning_curves.png").is_file()
    s = json.loads((a / "seeds.json").read_text())
    assert s["n_runs"] == 2 and s["ci_low"] <= s["mean_final_cost"] <= s["ci_high"]
    # the same command again keeps the finished runs
    assert main(_args(tmp_path, a, 1)) == 0
    assert [r["status"] for r in json.loads(capsys.readouterr().out)["runs"]] == ["kept", "kept"]


@pytest.mark.slow
def test_seeds_on_a_pool_equal_in_process(tmp_path, capsys):
    """On two worker processes (spawned): the same runs, the same learning curves."""
    a = tmp_path / "inproc"
    assert main(_args(tmp_path, a, 1)) == 0
    b = tmp_path / "pool"
    assert main(_args(tmp_path, b, 2)) == 0
    capsys.readouterr()
    from agents.training import read_learning_curve

    for r_a, r_b in zip(summarize_seeds(a)["runs"], summarize_seeds(b)["runs"]):
        assert r_a["final_mean_cost"] == r_b["final_mean_cost"] and r_a["timesteps"] == r_b["timesteps"]
        ca, cb = (read_learning_curve(d / f"seed-{r_a['seed']}") for d in (a, b))
        assert [(r["timesteps"], r["mean_cost"]) for r in ca] == [(r["timesteps"], r["mean_cost"]) for r in cb]


def test_seeds_with_resume_is_refused(tmp_path, capsys):
    assert main(_args(tmp_path, tmp_path / "x", 1) + ["--resume"]) == 2
    assert "--resume is implied with --seeds" in capsys.readouterr().err
