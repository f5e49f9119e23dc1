"""agents.optimise: optuna search of heuristic parameters under common random numbers."""

from __future__ import annotations

import concurrent.futures as cf
import json
import multiprocessing
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

import tunnelgym  # noqa: F401  (registers the ids)
from agents.evaluation import evaluate_policy_episodes, paired_difference, summarize
from agents.heuristics import HEURISTICS, make_heuristic
from agents.optimise import (
    BENCHMARK_SEEDS,
    DEFAULT_TUNING_EPISODES,
    DEFAULT_VALIDATION_EPISODES,
    DEFAULT_VALIDATION_SEED,
    FORMAT,
    TRAINING_EVAL_SEED,
    OptimisationResult,
    check_seed_sets,
    optimise_heuristic,
)
from solver.sweeps.parallel import InProcessExecutor

ENV = "tunnelgym/TunnelMaintenanceSmall-v1"
KW = {"horizon_months": 6, "max_episode_steps": 6}
ROOT = Path(__file__).resolve().parents[1]
VAL = dict(validation_seed=40, validation_episodes=5)


@pytest.fixture(scope="module")
def result() -> OptimisationResult:
    return optimise_heuristic("practice-rules", ENV, n_trials=5, n_episodes=3, seed=3, env_kwargs=KW, **VAL)


def test_first_trial_is_defaults_and_best_not_worse(result):
    defaults = {k: v[0] for k, v in HEURISTICS["practice-rules"].param_specs().items()}
    assert result.trials[0]["params"] == {k: defaults[k] for k in result.searched}
    assert result.trials[0]["mean_cost"] == result.default_value
    assert result.best_value <= result.default_value
    assert len(result.trials) == 5
    assert "capacity" not in result.searched and result.best_params["capacity"] == defaults["capacity"]
    # the defaults' value is the defaults evaluated on the same seeds
    stats = evaluate_policy_episodes(make_heuristic("practice-rules", gym.make(ENV, **KW)), ENV, 3,
                                     seed=3, env_kwargs=KW)
    assert result.default_value == pytest.approx(float(stats.cost.mean()), rel=0, abs=1e-12)
    # the search moved away from the defaults at least once
    assert any(t["params"] != result.trials[0]["params"] for t in result.trials[1:])


def test_best_value_equals_reevaluation_of_best_params(result):
    env = gym.make(ENV, **KW)
    stats = evaluate_policy_episodes(result.policy(env), ENV, result.n_episodes, seed=result.seed,
                                     env_kwargs=KW)
    assert stats.seeds.tolist() == result.episode_seeds == [3, 4, 5]
    assert float(stats.cost.mean()) == pytest.approx(result.best_value, rel=0, abs=1e-12)
    assert result.best_value == min(t["mean_cost"] for t in result.trials if t["mean_cost"] is not None)


def test_same_seed_same_trials(result):
    again = optimise_heuristic("practice-rules", ENV, n_trials=5, n_episodes=3, seed=3, env_kwargs=KW, **VAL)
    assert again.trials == result.trials
    assert again.best_params == result.best_params
    assert again.validation == result.validation and again.tuning == result.tuning
    other = optimise_heuristic("practice-rules", ENV, n_trials=3, n_episodes=3, seed=4, env_kwargs=KW,
                               validation_episodes=0)
    assert other.trials[1]["params"] != result.trials[1]["params"]


def test_order_constraints_repaired(result):
    for t in result.trials:
        p = {**result.default_params, **t["params"]}
        assert p["level1_chord_mm"] <= p["level2_chord_mm"] <= p["level3_chord_mm"]
        assert p["grout_reserve_mm"] <= p["shim_reserve_mm"]
        HEURISTICS["practice-rules"]._validate(p)


def test_params_to_search_restricts(result):
    r = optimise_heuristic("threshold-maintenance", ENV, n_trials=4, n_episodes=2, seed=0, env_kwargs=KW,
                           params_to_search=["shim_chord_mm"], validation_episodes=0)
    assert r.searched == ["shim_chord_mm"]
    specs = HEURISTICS["threshold-maintenance"].param_specs()
    for k, v in r.best_params.items():
        if k != "shim_chord_mm":
            assert v == specs[k][0]
    assert all(set(t["params"]) == {"shim_chord_mm"} for t in r.trials)
    assert len({t["params"]["shim_chord_mm"] for t in r.trials}) == 4


def test_executor_does_not_change_results():
    args = dict(n_trials=3, n_episodes=4, seed=1, env_kwargs=KW, **VAL)
    ref = optimise_heuristic("threshold-maintenance", ENV, executor=InProcessExecutor(), **args)
    with cf.ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        par = optimise_heuristic("threshold-maintenance", ENV, executor=pool, **args)
    assert par.best_value == ref.best_value
    assert par.trials == ref.trials
    assert par.validation == ref.validation and par.tuning == ref.tuning
    none = optimise_heuristic("threshold-maintenance", ENV, **args)
    assert none.trials == ref.trials


def test_json_round_trip(result, tmp_path):
    path = tmp_path / "sub" / "tuned.json"
    text = result.to_json(path)
    assert path.read_text() == text
    data = json.loads(text)
    assert data["heuristic"] == "practice-rules" and data["best_value"] == result.best_value
    assert data["format"] == FORMAT == "tunnelgym-optimised-heuristic/2"
    assert data["validation"]["best"]["n_episodes"] == 5 and data["validation_seed"] == 40
    back = OptimisationResult.from_json(path)
    assert back == result
    assert OptimisationResult.from_json(text) == result
    env = gym.make(ENV, **KW)
    assert back.policy(env).params == result.policy(env).params == result.best_params
    with pytest.raises(ValueError, match="format"):
        OptimisationResult.from_json("{}")
    with pytest.raises(ValueError, match="format 'tunnelgym-optimised-heuristic/9' must be one of"):
        OptimisationResult.from_json(json.dumps({**data, "format": "tunnelgym-optimised-heuristic/9"}))
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['extra'\]"):
        OptimisationResult.from_json(json.dumps({**data, "extra": 1}))


def test_format_1_files_still_load(result):
    """A version-1 file (no validation fields) loads; its validation is None."""
    old = {k: v for k, v in result.to_dict().items()
           if k not in ("validation_seed", "validation_episodes", "tuning", "validation", "study_name")}
    old["format"] = "tunnelgym-optimised-heuristic/1"
    back = OptimisationResult.from_json(json.dumps(old))
    assert back.best_params == result.best_params and back.trials == result.trials
    assert back.validation is None and back.tuning is None and back.validation_seeds == []
    assert back.validation_within_tuning_ci is None


@pytest.mark.parametrize("kwargs, match", [
    (dict(name="no-such"), "unknown heuristic"),
    (dict(params_to_search=["nope"]), "unknown parameter"),
    (dict(params_to_search=["capacity"]), "unknown parameter"),
    (dict(n_trials=0), "n_trials"),
    (dict(n_episodes=0), "n_episodes"),
    (dict(n_trials=1.5), "n_trials"),
    (dict(sampler="random"), "sampler"),
    (dict(name="do-nothing"), "no parameter"),
    (dict(validation_episodes=-1), "validation_episodes"),
    (dict(validation_seed=0, validation_episodes=3), "overlap the tuning seeds"),
    (dict(seed=990, n_episodes=20), "overlap the benchmark's seeds 1000..1999"),
    (dict(storage="study.db"), "storage='study.db' is invalid"),
    (dict(study_name="s"), "needs a storage"),
    (dict(storage="sqlite:///x.db", study_name=" "), "study_name"),
])
def test_bad_arguments(kwargs, match):
    args = dict(name="practice-rules", env_id=ENV, n_trials=2, n_episodes=1, seed=0, env_kwargs=KW,
                validation_episodes=2)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        optimise_heuristic(**args)


def test_cmaes_sampler_runs_or_explains():
    try:
        import cmaes  # noqa: F401
    except ImportError:
        with pytest.raises(ValueError, match="cmaes"):
            optimise_heuristic("practice-rules", ENV, 2, 1, 0, KW, sampler="cmaes")
        return
    r = optimise_heuristic("practice-rules", ENV, 4, 1, 0, KW, sampler="cmaes", validation_episodes=2)
    assert r.sampler == "cmaes" and r.best_value <= r.default_value
    assert len({json.dumps(t["params"], sort_keys=True) for t in r.trials}) == 4


def test_search_space_is_within_the_valid_ranges():
    for name, cls in HEURISTICS.items():
        specs = cls.param_specs()
        for k, (_d, lo, hi, _) in cls.search_space().items():
            assert specs[k][1] <= lo < hi <= specs[k][2], (name, k)
        assert "capacity" not in cls.search_space() and "shim_reserve_mm" not in cls.search_space()
    r = optimise_heuristic("threshold-maintenance", ENV, n_trials=3, n_episodes=1, seed=0, env_kwargs=KW,
                           validation_episodes=0)
    assert r.searched == list(HEURISTICS["threshold-maintenance"].SEARCH)
    for t in r.trials[1:]:
        for k, v in t["params"].items():
            lo, hi = HEURISTICS["threshold-maintenance"].SEARCH[k]
            assert lo <= v <= hi


# ---------------------------------------------------------------------- validation
def _stats(name, params, n, seed):
    env = gym.make(ENV, **KW)
    return evaluate_policy_episodes(make_heuristic(name, env, **params), ENV, n, seed=seed, env_kwargs=KW)


def test_tuning_and_validation_are_the_parameters_evaluated_again(result):
    """The summaries are those of the best parameters and the defaults evaluated on the tuning
    seeds (whose means are best_value and default_value) and on the validation seeds."""
    assert result.validation_seed == 40 and result.validation_seeds == [40, 41, 42, 43, 44]
    tuned_t = _stats("practice-rules", result.best_params, 3, 3)
    default_t = _stats("practice-rules", result.default_params, 3, 3)
    tuned_v = _stats("practice-rules", result.best_params, 5, 40)
    default_v = _stats("practice-rules", result.default_params, 5, 40)
    assert result.tuning["best"]["mean_cost"] == pytest.approx(result.best_value, rel=0, abs=1e-12)
    assert result.tuning["default"]["mean_cost"] == pytest.approx(result.default_value, rel=0, abs=1e-12)
    for block, stats, seed in ((result.tuning["best"], tuned_t, 3), (result.tuning["default"], default_t, 3),
                               (result.validation["best"], tuned_v, 40),
                               (result.validation["default"], default_v, 40)):
        ref = summarize(stats, seed=seed)
        for key in ("n_episodes", "mean_cost", "ci_low", "ci_high", "mean_safety_incidents", "incident_fraction",
                    "incident_fraction_ci_high"):
            assert block[key] == pytest.approx(ref[key], rel=0, abs=1e-12), key
    d = paired_difference(tuned_v, default_v, seed=40)
    assert result.validation["difference"]["cost"]["mean"] == pytest.approx(d["mean"], rel=0, abs=1e-12)
    assert result.validation["difference"]["cost"]["ci_low"] == pytest.approx(d["ci_low"], rel=0, abs=1e-12)
    assert result.validation["difference"]["safety_incidents"]["n_episodes"] == 5
    lo, hi = result.tuning["best"]["ci_low"], result.tuning["best"]["ci_high"]
    assert result.validation_within_tuning_ci == (lo <= result.validation["best"]["mean_cost"] <= hi)


def test_one_episode_intervals_are_none_and_the_json_is_valid(tmp_path):
    r = optimise_heuristic("threshold-maintenance", ENV, n_trials=2, n_episodes=1, seed=0, env_kwargs=KW,
                           validation_seed=10, validation_episodes=1, params_to_search=["shim_chord_mm"])
    assert r.tuning["best"]["ci_low"] is None and r.tuning["best"]["se_cost"] is None
    assert r.validation_within_tuning_ci is None
    r.to_json(tmp_path / "t.json")
    assert OptimisationResult.from_json(tmp_path / "t.json") == r
    none = optimise_heuristic("threshold-maintenance", ENV, n_trials=1, n_episodes=2, seed=0, env_kwargs=KW,
                              validation_episodes=0)
    assert none.validation is None and none.validation_seed is None and none.tuning["best"]["n_episodes"] == 2


def test_seed_sets():
    check_seed_sets(0, 50, 50, 10)                        # adjacent sets are disjoint
    check_seed_sets(0, 50, DEFAULT_VALIDATION_SEED, DEFAULT_VALIDATION_EPISODES)
    check_seed_sets(2000, 10, 990, 10)                    # just below and above the benchmark's seeds
    check_seed_sets(10, 5, None, 0)                       # no validation set
    assert (BENCHMARK_SEEDS[0], BENCHMARK_SEEDS[-1], TRAINING_EVAL_SEED) == (1000, 1999, 100_000)
    # the default validation set meets none of the others: the CLI's tuning seeds 0..49, the benchmark's,
    # the training evaluations'
    v = range(DEFAULT_VALIDATION_SEED, DEFAULT_VALIDATION_SEED + DEFAULT_VALIDATION_EPISODES)
    assert not set(v) & (set(range(50)) | set(BENCHMARK_SEEDS)) and v[-1] < TRAINING_EVAL_SEED
    for args, match in [((0, 50, 49, 10), r"validation seeds 49..58 .*overlap the tuning seeds 0..49"),
                        ((100, 10, 95, 6), "overlap the tuning seeds 100..109"),
                        ((0, 50, 1995, 10), r"validation seeds 1995..2004 .*overlap the benchmark's"),
                        ((1999, 1, 0, 10), r"tuning seeds 1999..1999 \(seed=1999, n_episodes=1\) overlap the bench"),
                        ((0, 10, 99_999, 2), "reach the training runs' evaluation seeds"),
                        ((TRAINING_EVAL_SEED, 5, 0, 5), "reach the training runs' evaluation seeds"),
                        ((0, 10, None, 3), "validation_seed=None is invalid"),
                        ((0, 0, 50, 1), "n_episodes=0 is invalid")]:
        with pytest.raises(ValueError, match=match):
            check_seed_sets(*args)


def test_cli_defaults_are_the_modules():
    from tunnelgym.cli import optimise as cli_optimise

    assert (cli_optimise.VALIDATION_SEED, cli_optimise.VALIDATION_EPISODES, cli_optimise.TUNING_EPISODES) == (
        DEFAULT_VALIDATION_SEED, DEFAULT_VALIDATION_EPISODES, DEFAULT_TUNING_EPISODES)


def test_cli_reports_validation_and_refuses_overlapping_sets(tmp_path, capsys):
    from tunnelgym.cli import main

    out = tmp_path / "tuned.json"
    assert main(["optimise", "--heuristic", "index-guard", "--trials", "2", "--episodes", "2", "--seed", "7",
                 "--horizon-months", "6", "--validation-seed", "30", "--validation-episodes", "3", "--workers", "1",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    res = OptimisationResult.from_json(out)
    assert "validation tuned" in text and "(seeds 30..32)" in text and "(seeds 7..8)" in text
    assert "tuned - defaults (paired)" in text
    assert f"{res.validation['best']['mean_cost']:.4g}" in text
    assert main(["optimise", "--heuristic", "index-guard", "--trials", "1", "--episodes", "5", "--seed", "28",
                 "--validation-seed", "30", "--validation-episodes", "3", "--out", str(tmp_path / "x.json")]) == 2
    assert "overlap the tuning seeds 28..32" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()


# ---------------------------------------------------------------------- a shared study
def _cli(tmp_path, name, trials, storage, study="shared", extra=()):
    return [sys.executable, "-m", "tunnelgym", "optimise", "--heuristic", "threshold-maintenance", "--env", ENV,
            "--trials", str(trials), "--episodes", "2", "--seed", "5", "--horizon-months", "6",
            "--validation-seed", "20", "--validation-episodes", "2", "--workers", "1", "--no-progress",
            "--storage", storage, "--study-name", study, "--out", str(tmp_path / f"{name}.json"), *extra]


def test_two_processes_share_one_sqlite_study(tmp_path):
    optuna = pytest.importorskip("optuna")
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    procs = [subprocess.Popen(_cli(tmp_path, name, trials, storage), cwd=ROOT, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for name, trials in (("a", 4), ("b", 3))]
    try:
        outs = [p.communicate(timeout=300) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err
        assert "validation" in out and "study 'shared'" in out
    study = optuna.load_study(study_name="shared", storage=storage)
    trials = study.get_trials()
    assert len(trials) == 7 and sorted(t.number for t in trials) == list(range(7))
    assert all(t.state == optuna.trial.TrialState.COMPLETE for t in trials)
    pids = {p.pid for p in procs}
    ran = [int(t.user_attrs["process"].rsplit(":", 1)[1]) for t in trials]
    assert set(ran) == pids and sorted(ran.count(pid) for pid in pids) == [3, 4]
    # the defaults ran once, and no two trials drew the same parameters
    assert sum(bool(t.user_attrs.get("defaults")) for t in trials) == 1
    assert len({json.dumps(t.params, sort_keys=True) for t in trials}) == 7
    # the process that finished last lists every trial
    results = [OptimisationResult.from_json(tmp_path / f"{n}.json") for n in ("a", "b")]
    last = max(results, key=lambda r: r.n_trials)
    assert last.n_trials == 7 and [t["number"] for t in last.trials] == list(range(7))
    assert last.study_name == "shared"
    assert last.best_value == min(t.value for t in trials)
    # joining with other settings is refused, naming what differs
    bad = subprocess.run(_cli(tmp_path, "c", 1, storage, extra=("--scenario", "stable")), cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "was made with other settings (env_kwargs=" in bad.stderr
    assert len(optuna.load_study(study_name="shared", storage=storage).trials) == 7


def test_a_storage_study_resumes_and_refuses_other_settings(tmp_path):
    storage = f"sqlite:///{tmp_path / 's.db'}"
    args = dict(n_trials=2, n_episodes=2, seed=0, env_kwargs=KW, validation_episodes=2,
                params_to_search=["shim_chord_mm"], storage=storage)
    first = optimise_heuristic("threshold-maintenance", ENV, **args)
    assert first.study_name == "tunnelgym-optimise:threshold-maintenance:" + ENV + ":seed=0:episodes=2"
    again = optimise_heuristic("threshold-maintenance", ENV, **args)
    assert again.n_trials == 4 and again.trials[:2] == first.trials
    assert sum(t["params"] == {"shim_chord_mm": 6.0} for t in again.trials) == 1      # defaults not re-run
    memory = optimise_heuristic("threshold-maintenance", ENV, **{**args, "storage": None, "n_trials": 4})
    assert again.trials == memory.trials        # the same trials as one process's run of 4
    with pytest.raises(ValueError, match=r"other settings \(searched=\['shim_chord_mm'\]; this run has searched"):
        optimise_heuristic("threshold-maintenance", ENV, **{**args, "params_to_search": ["grout_depth_mm"]})
    with pytest.raises(ValueError, match="could not be opened"):
        optimise_heuristic("threshold-maintenance", ENV, **{**args, "storage": "nosuchdialect://x"})
