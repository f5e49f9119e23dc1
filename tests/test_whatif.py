"""What-if plans (agents.whatif, tunnelgym whatif): the outputs follow the plan month by month,
bad plans fail with a named error before anything runs, the CLI writes its files.

Small env (4 sections), horizons of 8-12 months: each run takes well under a second once the
evaluator is compiled.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import tunnelgym  # noqa: F401  (registers the ids)
from agents.heuristics import make_heuristic
from agents.whatif import PlanError, WhatIfWarning, load_plan, run_whatif
from tunnelgym.cli import main
from tunnelgym.env import WORKS_NAMES, TunnelMaintenanceEnv
from tunnelgym.scenario import load_scenario

ENV_ID = "tunnelgym/TunnelMaintenanceSmall-v1"
H = 8
PLAN = {
    "horizon_months": H,
    "actions": [
        {"month": 2, "section": 0, "works": "shim"},
        {"month": 2, "section": 2, "speed_kmh": 60},          # holds to the end
        {"month": 3, "section": [1], "speed_kmh": 45},        # holds for months 3-5
        {"month": 6, "section": 1, "speed_kmh": "rest"},      # back to line speed (no rest policy)
        {"month": 4, "section": 3, "works": "grout"},
    ],
}


def _expected_actions(levels: list[float]) -> np.ndarray:
    """The PLAN's actions month by month, written out by hand."""
    lvl = {v: k for k, v in enumerate(levels)}
    a = np.zeros((H, 8), np.int64)
    a[1, 1] = WORKS_NAMES.index("shim")                       # month 2, section 0
    a[1:, 2 * 2] = lvl[60.0]                                  # section 2 from month 2
    a[2:5, 2 * 1] = lvl[45.0]                                 # section 1 months 3-5
    a[3, 2 * 3 + 1] = WORKS_NAMES.index("grout")              # month 4, section 3
    return a


def test_outputs_follow_the_plan_month_by_month(tmp_path):
    res = run_whatif(PLAN, seed=5, out_dir=tmp_path)
    rows = res.rows
    assert [r["month"] for r in rows] == list(range(1, H + 1))
    speed = np.array([[r[f"s{i}_speed_kmh"] for i in range(4)] for r in rows])
    works = np.array([[r[f"s{i}_works"] for i in range(4)] for r in rows])
    # planned speeds in exactly the planned months, line speed elsewhere
    assert np.all(speed[:, 2] == [80, 60, 60, 60, 60, 60, 60, 60])
    assert np.all(speed[:, 1] == [80, 80, 45, 45, 45, 80, 80, 80])
    assert np.all(speed[:, [0, 3]] == 80)
    # works in exactly the planned month and section
    assert works[1, 0] == "shim" and works[3, 3] == "grout"
    done = [(r["month"], i) for r in rows for i in range(4) if r[f"s{i}_works"] != "none"]
    assert done == [(2, 0), (4, 3)]
    assert [r["s1_planned_speed_kmh"] for r in rows] == [None, None, 45.0, 45.0, 45.0, None, None, None]
    # the delay cost follows the restrictions; works cost jumps in the works months
    assert rows[0]["cost_delay"] == 0.0 and all(r["cost_delay"] > 0 for r in rows[1:])
    survey = rows[0]["cost_works"]
    assert [r["cost_works"] > survey for r in rows] == [m in (2, 4) for m in range(1, H + 1)]
    assert res.overridden == [] and res.summary["works"] == {"shim": 1, "grout": 1}

    # the same actions stepped by hand on the same seed give the same costs and indices
    env = gym.make(ENV_ID, horizon_months=H, max_episode_steps=H)
    env.reset(seed=5)
    expected = _expected_actions(list(env.unwrapped.levels_kmh))
    cumulative = 0.0
    for m in range(H):
        _, reward, _, _, info = env.step(expected[m])
        r = rows[m]
        assert info["month"] == r["month"]
        for part in ("works", "delay", "comfort", "safety"):
            assert r[f"cost_{part}"] == -info["reward_parts"][part]
        cumulative -= reward
        assert r["cost_cumulative"] == pytest.approx(cumulative, rel=1e-12)
        for i in range(4):
            assert r[f"s{i}_car_body_acc_m_s2"] == info["indices"]["car_body_acc"][i]
            assert r[f"s{i}_derailment_coefficient"] == info["indices"]["derailment_coefficient"][i]
            assert r[f"s{i}_settlement_max_m"] == info["settlement"][i].max()
    env.close()

    # months.csv: one row per month, equal to the returned records; sections.csv long format
    with open(tmp_path / "months.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert len(table) == H
    for got, want in zip(table, rows):
        assert list(got) == list(want)
        for k, v in want.items():
            if v is None:
                assert got[k] == ""
            elif isinstance(v, float):
                assert float(got[k]) == v, k
            else:
                assert got[k] == str(v), k
    with open(tmp_path / "sections.csv", newline="") as f:
        long = list(csv.DictReader(f))
    assert len(long) == 4 * H
    assert [(int(r["month"]), int(r["section"])) for r in long if r["works"] != "none"] == [(2, 0), (4, 3)]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["months_run"] == H and summary["cost"]["total"] == pytest.approx(rows[-1]["cost_cumulative"])
    for name in ("settlement.png", "indices.png", "cost.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob(".*.tmp"))
    # reproducible
    assert run_whatif(PLAN, seed=5).rows == rows


def _rest_works(seed: int, horizon: int) -> tuple[tuple[int, int, str], list]:
    """(month, section, works) of the first works the threshold rules order on their own, and the rows."""
    base = run_whatif({"horizon_months": horizon, "rest": "threshold-maintenance"}, seed=seed)
    hits = [(r["month"], i, r[f"s{i}_works"]) for r in base.rows for i in range(4)
            if r[f"s{i}_works"] != "none"]
    assert hits, "the threshold rules order no works in this horizon: lengthen it"
    return hits[0], base.rows


def test_rest_policy_acts_where_the_plan_is_silent():
    (m, s, _), base_rows = _rest_works(seed=1, horizon=12)
    res = run_whatif({"horizon_months": 12, "rest": "threshold-maintenance",
                      "actions": [{"month": m, "section": s, "works": "none"}]}, seed=1)
    assert res.rows[:m - 1] == base_rows[:m - 1]           # the rest policy's own months
    assert res.rows[m - 1][f"s{s}_works"] == "none" and res.rows[m - 1][f"s{s}_planned_works"] == "none"

    # a policy stepped by hand with the same overlay gives the same months
    env = gym.make(ENV_ID, horizon_months=12)
    pol = make_heuristic("threshold-maintenance", env)
    obs, _ = env.reset(seed=1)
    for row in res.rows:
        a, _ = pol.predict(obs, action_masks=env.unwrapped.action_masks())
        if row["month"] == m:
            a[2 * s + 1] = 0
        obs, _, _, _, info = env.step(a)
        assert [WORKS_NAMES[w] for w in info["works"]] == [row[f"s{i}_works"] for i in range(4)]
        assert row["cost_total"] == pytest.approx(-sum(info["reward_parts"].values()), rel=1e-12)
    env.close()


def test_planned_works_displace_the_rest_policy_beyond_capacity():
    (m, s, w), _ = _rest_works(seed=1, horizon=12)
    cap = load_scenario().works.capacity_per_month
    others = [i for i in range(4) if i != s][:cap]
    res = run_whatif({"horizon_months": 12, "rest": "threshold-maintenance",
                      "actions": [{"month": m, "section": others, "works": "shim"}]}, seed=1)
    row = res.rows[m - 1]
    assert [row[f"s{i}_works"] for i in others] == ["shim"] * cap and row[f"s{s}_works"] == "none"
    assert {"month": m, "section": s, "requested": w, "applied": "none",
            "reason": "displaced by the plan", "origin": "rest"} in res.overridden
    assert res.summary["overridden_planned"] == 0 and res.summary["overridden_rest"] >= 1


def test_overridden_planned_works_are_reported():
    plan = {"horizon_months": 6, "actions": [
        {"month": 1, "section": 0, "works": "grout"},
        {"month": 2, "section": 0, "works": "grout"},            # within the minimum interval
        {"month": 4, "section": [1, 2, 3], "works": "shim"}]}    # one more than the capacity
    with pytest.warns(WhatIfWarning, match=r"month 2, section 0: planned grout became none \(masked\)"):
        res = run_whatif(plan, seed=1)
    over = res.summary["overridden"]
    assert {"month": 2, "section": 0, "requested": "grout", "applied": "none", "reason": "masked",
            "origin": "plan"} in over
    cap = [o for o in over if o["reason"] == "capacity"]
    assert len(cap) == 1 and cap[0]["month"] == 4 and cap[0]["origin"] == "plan"
    row = res.rows[3]
    assert sorted(row[f"s{i}_works"] for i in (1, 2, 3)) == ["none", "shim", "shim"]
    assert row[f"s{cap[0]['section']}_works"] == "none"
    assert res.summary["overridden_planned"] == 2 and res.rows[1]["s0_works"] == "none"


def test_an_incident_holds_the_planned_speed_at_the_lowest_level():
    """After an incident the env's emergency restriction overrides the plan's speed (reported)."""
    plan = {"horizon_months": 4, "scenario": {"safety": {"wheel_unloading_limit": 0.001}},
            "actions": [{"month": 1, "section": 0, "speed_kmh": 60}]}
    with pytest.warns(WhatIfWarning, match="planned 60 km/h became 25 km/h \\(emergency restriction\\)"):
        res = run_whatif(plan, seed=0)
    s = res.summary
    assert s["months_run"] == 4 and s["terminated_month"] is None      # the incident ends nothing
    assert res.rows[0]["s0_speed_kmh"] == 60.0 and res.rows[0]["incidents"] > 0
    assert [r["s0_speed_kmh"] for r in res.rows[1:]] == [25.0, 25.0, 25.0]
    held = [o for o in res.overridden if o["reason"] == "emergency restriction" and o["section"] == 0]
    assert [o["month"] for o in held] == [2, 3, 4] and all(o["origin"] == "plan" for o in held)


def test_an_incident_ends_the_run_and_later_entries_are_reported():
    plan = {"horizon_months": 6, "scenario": {"safety": {"wheel_unloading_limit": 0.001,
                                                         "terminate_on_incident": True}},
            "actions": [{"month": 1, "section": 0, "speed_kmh": 60},
                        {"month": 5, "section": 1, "works": "shim"}]}
    with pytest.warns(WhatIfWarning, match="1 plan entries later than that were not applied"):
        res = run_whatif(plan, seed=0)
    s = res.summary
    assert len(res.rows) == s["months_run"] == 1 and s["terminated_month"] == 1
    assert s["not_applied"] == [{"entry": 1, "month": 5}] and s["incidents"]
    assert res.rows[0]["s0_speed_kmh"] == 60.0 and res.rows[0]["incidents"] == len(s["incidents"])


@pytest.fixture
def no_steps(monkeypatch):
    def boom(self, *a, **k):
        raise AssertionError("the env was reset or stepped before the plan was checked")

    monkeypatch.setattr(TunnelMaintenanceEnv, "reset", boom)
    monkeypatch.setattr(TunnelMaintenanceEnv, "step", boom)


def _entry(**kw):
    return {"horizon_months": 12, "actions": [{"month": 2, "section": 1, **kw}]}


@pytest.mark.parametrize("plan,message", [
    (_entry(section=4, works="shim"), "actions[0].section=4 is out of range: must be >= 0 and <= 3"),
    (_entry(section=[0, 9], works="shim"), "actions[0].section=9 is out of range: must be >= 0 and <= 3"),
    ({"horizon_months": 12, "actions": [{"month": 13, "section": 0, "works": "shim"}]},
     "actions[0].month=13 is out of range: must be >= 1 and <= 12 (months count from 1"),
    ({"horizon_months": 12, "actions": [{"month": 0, "section": 0, "works": "shim"}]},
     "actions[0].month=0 is out of range: must be >= 1 and <= 12"),
    (_entry(works="tamp"), "actions[0].works='tamp' is invalid: must be one of ['none', 'shim', 'grout']"),
    (_entry(speed_kmh=50), "actions[0].speed_kmh=50 is invalid: must be one of the scenario's speed "
                           "levels (80, 60, 45, 25 km/h)"),
    (_entry(speed_kmh="slow"), "actions[0].speed_kmh='slow' is invalid"),
    ({"actions": [{"month": 1, "section": 0, "speed": 60}]}, "actions[0]: unknown key(s) ['speed']"),
    ({"actions": [{"section": 0, "works": "shim"}]}, "actions[0] has no 'month'"),
    (_entry(), "actions[0] sets nothing"),
    ({"horizon_months": 12, "actions": [{"month": 2, "section": 1, "works": "shim"},
                                        {"month": 2, "section": [0, 1], "works": "grout"}]},
     "actions[0] and actions[1] both set works of section 1 in month 2"),
    ({"rest": "nope"}, "rest='nope' is invalid: not a heuristic"),
    ({"rest": "no/such/policy.json"}, "rest='no/such/policy.json' is invalid"),
    ({"env": "tunnelgym/Nope-v0"}, "env='tunnelgym/Nope-v0' is not a registered id"),
    ({"action": []}, "unknown key(s) ['action']"),
    ({"horizon_months": 0}, "horizon_months=0 is out of range"),
    ({"scenario": "no_such_scenario.yaml"}, "scenario='no_such_scenario.yaml' is invalid"),
])
def test_bad_plans_fail_before_any_step(plan, message, tmp_path, no_steps):
    out = tmp_path / "out"
    with pytest.raises(PlanError) as err:
        run_whatif(plan, seed=0, out_dir=out)
    assert message in str(err.value)
    with pytest.raises(PlanError):
        load_plan(plan)
    assert not out.exists()


def test_scenario_override_checks_speeds_against_its_levels(no_steps):
    plan = _entry(speed_kmh=60)
    load_plan(plan)                                          # 60 km/h is a default level
    with pytest.raises(PlanError, match=r"speed_kmh=60 is invalid: .*\(70, 35 km/h\)"):
        run_whatif(plan, seed=0, scenario={"speeds": {"levels_kmh": [70, 35]}})


def test_bad_saved_policy_fails_before_any_step(tmp_path, no_steps):
    pytest.importorskip("agents.policy_io")
    pytest.importorskip("torch")
    bogus = tmp_path / "policy.json"
    bogus.write_text("{}")
    (tmp_path / "plan.yaml").write_text(yaml.safe_dump({"rest": "policy.json"}))  # beside the plan
    with pytest.raises(PlanError, match="cannot load the saved policy"):
        run_whatif(tmp_path / "plan.yaml", seed=0)


# ----------------------------------------------------------------------------- CLI
def _plan_file(tmp_path: Path, plan: dict) -> str:
    p = tmp_path / "plan.yaml"
    p.write_text(yaml.safe_dump(plan))
    return str(p)


def test_cli_writes_the_outputs_and_prints_a_summary(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["whatif", "--plan", _plan_file(tmp_path, PLAN), "--seed", "5", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    for key in ("cost: works", "cost: delay", "cost: total", "safety incidents", "works", "overridden"):
        assert key in text
    with open(out / "months.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert [t["s1_speed_kmh"] for t in table] == ["80.0", "80.0", "45.0", "45.0", "45.0", "80.0", "80.0", "80.0"]
    assert table == [{k: ("" if v is None else str(v)) for k, v in r.items()}
                     for r in run_whatif(PLAN, seed=5).rows]
    for name in ("sections.csv", "summary.json", "settlement.png", "indices.png", "cost.png"):
        assert (out / name).is_file()


def test_cli_json_scenario_override_and_warnings(tmp_path, capsys):
    plan = {"horizon_months": 4, "actions": [{"month": 1, "section": 0, "works": "grout"},
                                             {"month": 2, "section": 0, "works": "grout"}]}
    argv = ["whatif", "--plan", _plan_file(tmp_path, plan), "--out", str(tmp_path / "o"), "--json"]
    assert main(argv + ["--scenario", "stable"]) == 0
    out, err = capsys.readouterr()
    s = json.loads(out)
    assert s["scenario"] == "stable" and s["seed"] == 0 and s["months_run"] == 4
    assert s["overridden_planned"] == 1
    assert "tunnelgym: warning: month 2, section 0: planned grout became none (masked)" in err


def test_cli_errors(tmp_path, capsys):
    bad = _plan_file(tmp_path, {"actions": [{"month": 1, "section": 7, "works": "shim"}]})
    assert main(["whatif", "--plan", bad, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tunnelgym: error: ") and "actions[0].section=7 is out of range" in err
    assert not (tmp_path / "o").exists()
    assert main(["whatif", "--plan", str(tmp_path / "none.yaml"), "--out", str(tmp_path / "o")]) == 2
    assert "none.yaml' is invalid: no such file" in capsys.readouterr().err
    assert main(["whatif", "--plan", bad, "--out", str(tmp_path / "o"), "--seed", "-1"]) == 2


def test_example_plan_runs(tmp_path, capsys):
    example = Path(tunnelgym.__file__).parent / "plans" / "example.yaml"
    plan = load_plan(example)
    assert plan.rest == "practice-rules" and plan.actions
    assert main(["whatif", "--plan", str(example), "--seed", "0", "--out", str(tmp_path)]) == 0
    assert "cost: total" in capsys.readouterr().out
    assert json.loads((tmp_path / "summary.json").read_text())["months_run"] == plan.horizon_months
