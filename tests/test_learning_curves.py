"""Learning-curve figures: runs read back, the mean over shared steps, comparability checked."""

import json

import pytest

from agents.learning_curves import common_eval_setup, load_runs, plot_learning_curves
from tunnelgym.cli import main


def _run(d, seed, costs, eval_seed=5):
    d.mkdir()
    (d / "run.json").write_text(json.dumps({"env_id": "tunnelgym/TunnelMaintenanceSmall-v1", "env_kwargs": {},
                                            "seed": seed, "eval_seed": eval_seed, "eval_episodes": 2}))
    rows = ["timesteps,mean_cost,se_cost,n_episodes,mean_safety_incidents,mean_comfort_exceedances,wall_time_s"]
    rows += [f"{1000 * (i + 1)},{c},0,2,0,0,0.1" for i, c in enumerate(costs)]
    (d / "eval.csv").write_text("\n".join(rows) + "\n")
    return d


def test_runs_plot_and_compare(tmp_path):
    a = _run(tmp_path / "a", 0, [30.0, 20.0, 10.0])
    b = _run(tmp_path / "b", 1, [40.0, 10.0])
    runs = load_runs([a, b])
    assert runs[0]["mean_cost"].tolist() == [30.0, 20.0, 10.0] and runs[1]["timesteps"].tolist() == [1000, 2000]
    assert common_eval_setup(runs) == ("tunnelgym/TunnelMaintenanceSmall-v1", {}, 5, 2)
    p = plot_learning_curves(runs, tmp_path / "c.png", {"do-nothing": 50.0})
    assert p.stat().st_size > 1000
    c = _run(tmp_path / "c", 2, [1.0], eval_seed=6)
    with pytest.raises(ValueError, match="not comparable"):
        common_eval_setup(load_runs([a, c]))
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="has no eval.csv"):
        load_runs([tmp_path / "empty"])


def test_cli_curves_with_a_reference(tmp_path, capsys):
    a = _run(tmp_path / "a", 0, [30.0, 20.0])
    (a / "run.json").write_text(json.dumps({"env_id": "tunnelgym/TunnelMaintenanceSmall-v1",
                                            "env_kwargs": {"horizon_months": 3, "max_episode_steps": 3},
                                            "seed": 0, "eval_seed": 5, "eval_episodes": 2}))
    assert main(["curves", str(a), "--out", str(tmp_path / "f.png"), "--reference", "do-nothing"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("do-nothing: ") and "last 20 at 2000 steps, best 20" in out
    assert (tmp_path / "f.png").is_file()
