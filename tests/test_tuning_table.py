"""The tuned-heuristics table: one row per optimise file, figures as the file holds them."""

import pytest

from agents.optimise import optimise_heuristic
from agents.tuning_table import main, tuning_markdown

ENV = "tunnelgym/TunnelMaintenanceSmall-v1"
KW = {"horizon_months": 6, "max_episode_steps": 6}


@pytest.fixture(scope="module")
def result_file(tmp_path_factory):
    res = optimise_heuristic("threshold-maintenance", ENV, n_trials=3, n_episodes=3, seed=0, env_kwargs=KW,
                             params_to_search=["shim_chord_mm"], validation_seed=500, validation_episodes=4)
    path = tmp_path_factory.mktemp("tuned") / "tuned.json"
    res.to_json(path)
    return res, path


def test_row_holds_the_files_figures(result_file):
    res, path = result_file
    text = tuning_markdown([path])
    header, rule, row = text.strip().splitlines()
    assert header.count("|") == rule.count("|") == row.count("|")
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[:4] == ["tuned.json", "threshold-maintenance", "TunnelMaintenanceSmall-v1", f"{res.n_trials} x 3"]
    assert cells[4].startswith(f"{res.tuning['best']['mean_cost']:.4g} [")
    assert cells[5].startswith(f"{res.validation['best']['mean_cost']:.4g} [") and "(4 eps)" in cells[5]
    assert cells[6] == ("yes" if res.validation_within_tuning_ci else "no")
    assert cells[7] == f"{res.validation['best']['mean_cost'] - res.tuning['best']['mean_cost']:+.4g}"
    assert cells[9].startswith(f"{res.validation['difference']['cost']['mean']:.4g}")
    gain_t = res.tuning["best"]["mean_cost"] - res.tuning["default"]["mean_cost"]
    assert cells[10] == f"{gain_t:.4g}"
    assert cells[11] == f"{res.validation['difference']['cost']['mean'] - gain_t:+.4g}"


def test_cli_writes_the_table_and_refuses_a_file_without_validation(result_file, tmp_path, capsys):
    res, path = result_file
    out = tmp_path / "t.md"
    assert main([str(path), "--out", str(out)]) == 0
    assert out.read_text() == tuning_markdown([path])
    bare = optimise_heuristic("threshold-maintenance", ENV, n_trials=1, n_episodes=2, seed=0, env_kwargs=KW,
                              params_to_search=["shim_chord_mm"], validation_episodes=0)
    bare.to_json(tmp_path / "bare.json")
    assert main([str(tmp_path / "bare.json")]) == 2
    assert "has no validation" in capsys.readouterr().err
