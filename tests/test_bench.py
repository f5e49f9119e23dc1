"""tunnelgym bench / optimise: rows, files, the paired yardstick, the CLI."""

import csv
import json

import numpy as np
import pytest

import tunnelgym  # noqa: F401
from agents.bench import COLUMNS, bench_specs, markdown_table, run_bench, write_bench
from agents.evaluation import EpisodeStats, bootstrap_ci
from agents.heuristics import HEURISTICS
from tunnelgym.cli import main

SMALL = "tunnelgym/TunnelMaintenanceSmall-v1"
KW = {"horizon_months": 6, "max_episode_steps": 6}


@pytest.fixture(scope="module")
def rows():
    return run_bench(SMALL, 3, 7, env_kwargs=KW, policies=list(HEURISTICS), n_resamples=999)


def test_rows_and_yardstick(rows):
    assert [r["policy"] for r in rows] == list(HEURISTICS)
    best = min(rows, key=lambda r: r["mean_cost"])
    assert all(r["best_heuristic"] == best["policy"] for r in rows)
    assert best["diff_vs_best_heuristic"] == 0.0 and best["diff_ci_low"] == best["diff_ci_high"] == 0.0
    for r in rows:
        assert set(COLUMNS) <= set(r)
        assert r["diff_vs_best_heuristic"] >= 0.0  # the yardstick is the cheapest heuristic
        assert r["saving_vs_best_heuristic"] == pytest.approx(-r["diff_vs_best_heuristic"] / best["mean_cost"])
        assert r["ci_low"] <= r["mean_cost"] <= r["ci_high"]
        assert r["incident_fraction_ci_low"] <= r["incident_fraction"] <= r["incident_fraction_ci_high"]
        assert r["incident_fraction"] <= r["safety_incidents"] or r["safety_incidents"] == 0.0
        assert r["months"] == r["months_ci_low"] == r["months_ci_high"] == 6.0


def test_files(rows, tmp_path):
    paths = write_bench(rows, tmp_path, SMALL, 7)
    assert sorted(paths) == ["csv", "json", "md", "png"]
    with open(paths["csv"], newline="") as f:
        table = list(csv.DictReader(f))
    assert [t["policy"] for t in table] == [r["policy"] for r in rows]
    assert float(table[0]["mean_cost"]) == pytest.approx(rows[0]["mean_cost"])
    assert json.loads(paths["json"].read_text())[1]["policy"] == rows[1]["policy"]
    md = markdown_table(rows, SMALL, 7)
    assert md.count("\n| ") == len(rows) + 1 and "seeds 7..9" in md
    assert paths["png"].stat().st_size > 1000


def test_default_set_holds_the_heuristics():
    names = [s.name for s in bench_specs(SMALL)]
    assert names[:len(HEURISTICS)] == list(HEURISTICS)


def test_cli_bench_json(capsys, tmp_path):
    assert main(["bench", "--episodes", "2", "--horizon-months", "6", "--seed", "7", "--workers", "1",
                 "--policies", "do-nothing,practice-rules", "--json", "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [o["policy"] for o in out] == ["do-nothing", "practice-rules"]
    for o in out:
        for key in ("policy", "mean_cost", "ci_low", "ci_high", "safety_incidents", "comfort_exceedances",
                    "safety_incidents_ci_low", "safety_incidents_ci_high", "incident_fraction",
                    "incident_fraction_ci_low", "incident_fraction_ci_high", "months", "months_ci_low",
                    "months_ci_high"):
            assert key in o
        assert o["months"] == 6.0 and "terminated_fraction" not in o
    md = (tmp_path / "bench.md").read_text()
    assert "episodes with an incident [95 % CI]" in md and "incidents / ep. [95 % CI]" in md
    assert (tmp_path / "bench.md").is_file()
    assert main(["bench", "--policies", " , ", "--episodes", "1"]) == 2
    assert "names no policy" in capsys.readouterr().err


def test_cli_optimise_writes_a_policy_file(capsys, tmp_path):
    out = tmp_path / "tuned.json"
    assert main(["optimise", "--heuristic", "threshold-maintenance", "--trials", "2", "--episodes", "1",
                 "--horizon-months", "6", "--workers", "1", "--params", "shim_chord_mm", "--validation-episodes", "2",
                 "--out", str(out)]) == 0
    assert "written to" in capsys.readouterr().out
    assert main(["evaluate", "--policy", str(out), "--episodes", "1", "--horizon-months", "6", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["n_episodes"] == 1
    assert main(["optimise", "--heuristic", "nope", "--trials", "1", "--episodes", "1", "--out", str(out)]) == 2


def test_shipped_policies_load_on_their_env():
    import gymnasium as gym

    from agents.heuristics import HEURISTICS
    from agents.policy_spec import policy_spec, shipped_policies

    shipped = shipped_policies()
    for env_id in tunnelgym.ENV_IDS:       # the bench lists the heuristics, then what ships for the id
        specs = bench_specs(env_id)
        assert [s.name for s in specs[:len(HEURISTICS)]] == list(HEURISTICS)
        assert all(json.loads(shipped[s.name].read_text())["env_id"] == env_id for s in specs[len(HEURISTICS):])
    for name, path in shipped.items():
        spec = policy_spec(name)
        meta = json.loads(path.read_text())
        env_id = meta["env_id"]
        assert env_id in tunnelgym.ENV_IDS, f"{name} is for {env_id}, not a current id"
        assert spec.name == name and spec.kind == ("learnt" if meta["format"] == "tunnelgym-policy" else "heuristic")
        env = gym.make(env_id, horizon_months=2, max_episode_steps=2)
        policy = spec.build(env)  # a learnt one is hash-checked and matched to the env's spaces
        obs, _ = env.reset(seed=0)
        action, _ = policy.predict(obs, action_masks=env.unwrapped.action_masks())
        assert env.action_space.contains(np.asarray(action).astype(np.int64))
        env.close()


def _hand_stats(name, cost, incidents, steps):
    n = len(cost)
    zeros = np.zeros(n, np.int64)
    return EpisodeStats(seeds=7 + np.arange(n, dtype=np.int64), cost=np.asarray(cost, float),
                        comfort_exceedances=zeros, safety_incidents=np.asarray(incidents, np.int64),
                        restricted_section_months=zeros, works=np.ones(n, np.int64),
                        steps=np.asarray(steps, np.int64), terminated=np.ones(n, bool), policy=name)


@pytest.fixture
def hand_rows(monkeypatch):
    """Rows of two heuristics whose episodes are built by hand (no env run): do-nothing has
    incidents in 3 of 10 episodes and runs 120 months each; practice-rules none, 110.4 months."""
    import agents.bench as bench

    table = {"do-nothing": _hand_stats("do-nothing", np.linspace(10.0, 19.0, 10), [0, 0, 2, 0, 1, 0, 0, 0, 3, 0],
                                       [120] * 10),
             "practice-rules": _hand_stats("practice-rules", np.linspace(8.0, 12.5, 10), [0] * 10,
                                           [120, 96] * 5)}
    monkeypatch.setattr(bench, "evaluate_parallel", lambda spec, *args, **kwargs: table[spec.name])
    return run_bench(SMALL, 10, 7, policies=list(table), n_resamples=999), table


def test_safety_columns_of_hand_built_rows(hand_rows, tmp_path):
    from scipy.stats import binomtest

    rows, table = hand_rows
    dn, pr = rows
    assert dn["best_heuristic"] == "practice-rules"
    assert dn["safety_incidents"] == pytest.approx(0.6) and dn["incident_fraction"] == 0.3
    ci = binomtest(3, 10).proportion_ci(confidence_level=0.95, method="wilson")
    assert (dn["incident_fraction_ci_low"], dn["incident_fraction_ci_high"]) == (ci.low, ci.high)
    assert (dn["safety_incidents_ci_low"], dn["safety_incidents_ci_high"]) == bootstrap_ci(
        table["do-nothing"].safety_incidents, n_resamples=999, seed=7)
    assert dn["months"] == dn["months_ci_low"] == dn["months_ci_high"] == 120.0
    assert pr["safety_incidents"] == pr["safety_incidents_ci_low"] == pr["safety_incidents_ci_high"] == 0.0
    assert pr["incident_fraction"] == 0.0 and pr["incident_fraction_ci_low"] == pytest.approx(0.0, abs=1e-15)
    assert pr["months"] == pytest.approx(108.0) and pr["months_ci_low"] < 108.0 < pr["months_ci_high"]
    assert "terminated_fraction" not in COLUMNS and all("terminated_fraction" not in r for r in rows)

    paths = write_bench(rows, tmp_path, SMALL, 7)
    with open(paths["csv"], newline="") as f:
        table_csv = list(csv.DictReader(f))
    assert list(table_csv[0]) == list(COLUMNS)
    for key in ("safety_incidents_ci_low", "incident_fraction", "incident_fraction_ci_high", "months"):
        assert float(table_csv[0][key]) == pytest.approx(dn[key])
    js = json.loads(paths["json"].read_text())
    assert js[0]["incident_fraction_ci_low"] == pytest.approx(ci.low)
    assert js[1]["months_ci_high"] == pr["months_ci_high"]
    md = paths["md"].read_text()
    header = md.splitlines()[2]
    for title in ("mean cost [95 % CI]", "incidents / ep. [95 % CI]", "episodes with an incident [95 % CI]",
                  "months run", "difference vs best heuristic [95 % CI]"):
        assert title in header
    assert "terminated" not in md
    dn_line = next(line for line in md.splitlines() if line.startswith("| do-nothing |"))
    cells = [c.strip() for c in dn_line.strip("|").split("|")]
    assert cells[3] == (f"0.6 [{dn['safety_incidents_ci_low']:.3g}, {dn['safety_incidents_ci_high']:.3g}]")
    assert cells[4] == f"30 % [{100 * ci.low:.3g}, {100 * ci.high:.3g}]" == "30 % [10.8, 60.3]"
    assert cells[5] == "120"                       # equal months: the exact value, no interval
    assert paths["png"].stat().st_size > 1000


def test_plot_has_the_incident_panel(hand_rows, tmp_path, monkeypatch):
    """bench.png: cost and incidents per episode, each bar with its CI, in the rows' order."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agents.bench import plot_bench

    rows, _ = hand_rows
    figures, close = [], plt.close
    monkeypatch.setattr(plt, "close", figures.append)
    path = plot_bench(rows, tmp_path / "b.png", SMALL)
    assert path.stat().st_size > 1000
    ax_cost, ax_inc = figures[0].axes
    assert [t.get_text() for t in ax_cost.get_yticklabels()] == ["do-nothing", "practice-rules"]
    assert [p.get_width() for p in ax_cost.patches] == [r["mean_cost"] for r in rows]
    assert [p.get_width() for p in ax_inc.patches] == pytest.approx([0.6, 0.0])
    assert [p.get_facecolor() for p in ax_inc.patches] == [p.get_facecolor() for p in ax_cost.patches]
    assert "incidents" in ax_inc.get_xlabel()
    close(figures[0])


def test_interrupted_bench_reports_the_finished_policies(capsys, monkeypatch, tmp_path):
    import agents.parallel_evaluation as pe

    real = pe.evaluate_chunk
    calls = []

    def chunk(task):                                   # a Ctrl-C during the second chunk of the second policy
        calls.append(task)
        if len(calls) == 5:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(pe, "evaluate_chunk", chunk)
    argv = ["bench", "--episodes", "30", "--horizon-months", "6", "--seed", "7", "--workers", "1",
            "--policies", "do-nothing,practice-rules,threshold-maintenance", "--out", str(tmp_path / "b")]
    assert main(argv + ["--json"]) == 130
    captured = capsys.readouterr()
    rows = json.loads(captured.out)
    assert [(r["policy"], r["n_episodes"], r["seeds"]) for r in rows] == [("do-nothing", 30, "7..36"),
                                                                          ("practice-rules", 10, "7..16")]
    assert all(r["ci_low"] <= r["mean_cost"] <= r["ci_high"] for r in rows)
    assert "interrupted: 1 of the policies evaluated on all 30 episodes, 1 in part" in captured.err
    assert "nothing written to --out" in captured.err and not (tmp_path / "b").exists()
