"""Episode evaluation: reproducible, paired by seed, bootstrap summaries, argument errors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import tunnelgym  # noqa: F401  (registers the ids)
from agents.evaluation import EpisodeStats, bootstrap_ci, evaluate_policy_episodes, paired_difference, summarize
from agents.heuristics import DoNothing, PracticeRules, ThresholdMaintenance

ENV_ID = "tunnelgym/TunnelMaintenanceSmall-v1"
KW = {"horizon_months": 12}


@pytest.fixture(scope="module")
def env():
    e = gym.make(ENV_ID, **KW)
    yield e
    e.close()


@pytest.fixture(scope="module")
def do_nothing_stats(env):
    return evaluate_policy_episodes(DoNothing.for_env(env), ENV_ID, 4, seed=0, env_kwargs=KW)


@pytest.fixture(scope="module")
def busy_stats(env):
    pol = ThresholdMaintenance.for_env(env, shim_chord_mm=2.0)
    return evaluate_policy_episodes(pol, ENV_ID, 8, seed=0, env_kwargs=KW)


def test_same_seed_same_statistics(env, do_nothing_stats):
    again = evaluate_policy_episodes(DoNothing.for_env(env), ENV_ID, 4, seed=0, env_kwargs=KW)
    assert do_nothing_stats.seeds.tolist() == [0, 1, 2, 3]
    for a, b in zip(do_nothing_stats.rows(), again.rows()):
        assert a == b
    assert np.all(do_nothing_stats.cost > 0)
    # v1: every episode runs to the horizon and ends there as terminated
    assert np.all(do_nothing_stats.steps == 12) and np.all(do_nothing_stats.terminated)


def hand_roll(env, pol, seed):
    """The statistics of one episode, collected by a plain loop over the env."""
    sf = env.unwrapped.scenario.safety
    obs, _ = env.reset(seed=seed)
    got = dict(cost=0.0, comfort_exceedances=0, safety_incidents=0, restricted_section_months=0,
               works=0, steps=0)
    done = term = False
    while not done:
        a, _ = pol.predict(obs, action_masks=env.unwrapped.action_masks())
        obs, r, term, trunc, info = env.step(a)
        got["cost"] -= r
        got["comfort_exceedances"] += int((info["indices"]["car_body_acc"] > sf.car_body_acc_limit_m_s2).sum())
        got["safety_incidents"] += len(info["incidents"])
        got["restricted_section_months"] += int((info["speed_kmh"] < 80.0).sum())
        got["works"] += int((info["works"] != 0).sum())
        got["steps"] += 1
        done = term or trunc
    got["terminated"] = bool(term)
    return got


def assert_row_matches(row, got):
    assert row["cost"] == pytest.approx(got.pop("cost"), rel=1e-12)
    assert {k: row[k] for k in got} == got


def test_matches_a_hand_rolled_loop(env, busy_stats):
    """Every statistic of episode 1 equals what a plain loop over the env collects."""
    pol = ThresholdMaintenance.for_env(env, shim_chord_mm=2.0)
    row = busy_stats.rows()[1]
    assert row["seed"] == 1
    assert_row_matches(row, hand_roll(env, pol, 1))
    assert busy_stats.works.sum() > 0


@pytest.mark.parametrize("terminate", [False, True])
def test_incidents_and_comfort_counted(terminate):
    """Tight limits (Q/P 0.105, car-body acceleration 0.2 m/s^2): incidents and comfort exceedances
    counted as a hand roll counts them; with ``terminate_on_incident`` the episodes end early."""
    sc = {"safety": {"derailment_coefficient_limit": 0.105, "car_body_acc_limit_m_s2": 0.2,
                     "terminate_on_incident": terminate}}
    kw = {"horizon_months": 12, "scenario": sc}
    e = gym.make(ENV_ID, **kw)
    pol = DoNothing.for_env(e)
    st = evaluate_policy_episodes(pol, ENV_ID, 2, seed=26, env_kwargs=kw)
    assert st.safety_incidents.min() > 0 and st.comfort_exceedances.min() > 0
    assert st.terminated.all()
    assert np.all(st.steps < 12) if terminate else np.all(st.steps == 12)
    for i, row in enumerate(st.rows()):
        assert_row_matches(row, hand_roll(e, pol, 26 + i))
    e.close()


def test_restrictions_counted(env):
    pol = PracticeRules.for_env(env, level1_chord_mm=0.0, level2_chord_mm=0.0, level3_chord_mm=0.0)
    st = evaluate_policy_episodes(pol, ENV_ID, 2, seed=5, env_kwargs=KW)
    assert st.restricted_section_months.tolist() == (4 * st.steps).tolist()


def test_paired_difference_with_itself_is_zero(do_nothing_stats):
    d = paired_difference(do_nothing_stats, do_nothing_stats)
    assert d["mean"] == 0.0 and (d["ci_low"], d["ci_high"]) == (0.0, 0.0)
    assert np.all(d["differences"] == 0.0)


def test_paired_difference_sign_and_seeds(env, do_nothing_stats, busy_stats):
    dn8 = evaluate_policy_episodes(DoNothing.for_env(env), ENV_ID, 8, seed=0, env_kwargs=KW)
    d = paired_difference(busy_stats, dn8, metric="works")
    assert d["mean"] == pytest.approx(busy_stats.works.mean()) and d["ci_low"] <= d["mean"] <= d["ci_high"]
    with pytest.raises(ValueError, match="seeds differ"):
        paired_difference(busy_stats, do_nothing_stats)
    shifted = evaluate_policy_episodes(DoNothing.for_env(env), ENV_ID, 4, seed=1, env_kwargs=KW)
    with pytest.raises(ValueError, match="seeds differ"):
        paired_difference(shifted, do_nothing_stats)
    with pytest.raises(ValueError, match="metric"):
        paired_difference(do_nothing_stats, do_nothing_stats, metric="reward")


def test_summary_and_bootstrap_ci(busy_stats):
    s = summarize(busy_stats, seed=0)
    assert s["n_episodes"] == 8 and s["mean_cost"] == pytest.approx(busy_stats.cost.mean())
    assert s["se_cost"] == pytest.approx(busy_stats.cost.std(ddof=1) / np.sqrt(8))
    assert s["ci_low"] <= s["mean_cost"] <= s["ci_high"]
    assert s["mean_works"] == pytest.approx(busy_stats.works.mean())
    assert summarize(busy_stats, seed=0) == s                              # seeded
    rng = np.random.default_rng(0)
    x = rng.gamma(2.0, 3.0, 40)
    lo, hi = bootstrap_ci(x, seed=1)
    assert lo < x.mean() < hi
    assert bootstrap_ci(x, seed=1) == (lo, hi)
    lo50, hi50 = bootstrap_ci(x, confidence_level=0.5, seed=1)
    assert lo < lo50 < hi50 < hi
    assert bootstrap_ci([2.5] * 5) == (2.5, 2.5)
    assert all(np.isnan(bootstrap_ci([1.0])))


def test_action_masks_passed_only_when_accepted(env):
    calls = []

    class WithMasks:
        def predict(self, obs, state=None, episode_start=None, deterministic=True, action_masks=None):
            calls.append(("masks", action_masks is not None))
            return np.zeros(8, np.int64), state

    class WithoutMasks:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            calls.append(("plain", True))
            return np.zeros((1, 8), np.int64), state                    # a batch of one is accepted

    def factory(**kw):
        return gym.make(ENV_ID, **kw)

    evaluate_policy_episodes(WithMasks(), factory, 1, seed=0, env_kwargs={"horizon_months": 3})
    evaluate_policy_episodes(WithoutMasks(), ENV_ID, 1, seed=0, env_kwargs={"horizon_months": 3})
    assert calls == [("masks", True)] * 3 + [("plain", True)] * 3


@pytest.mark.parametrize("kwargs, exc, match", [
    ({"n_episodes": 0}, ValueError, "n_episodes"),
    ({"n_episodes": 1.5}, ValueError, "n_episodes"),
    ({"seed": -1}, ValueError, "seed"),
    ({"env_kwargs": [1]}, TypeError, "env_kwargs"),
    ({"env_id_or_factory": 3}, TypeError, "env_id_or_factory"),
    ({"policy": object()}, TypeError, "predict"),
])
def test_bad_arguments(env, kwargs, exc, match):
    args = {"policy": DoNothing.for_env(env), "env_id_or_factory": ENV_ID, "n_episodes": 1, "seed": 0,
            "env_kwargs": KW, **kwargs}
    with pytest.raises(exc, match=match):
        evaluate_policy_episodes(**args)


def test_bad_summary_arguments(busy_stats):
    with pytest.raises(TypeError, match="EpisodeStats"):
        summarize({"cost": [1.0]})
    with pytest.raises(ValueError, match="confidence_level"):
        summarize(busy_stats, confidence_level=1.5)
    with pytest.raises(ValueError, match="n_resamples"):
        bootstrap_ci([1.0, 2.0], n_resamples=0)
    assert isinstance(busy_stats, EpisodeStats) and len(busy_stats) == 8


def test_batched_bootstrap_equals_one_block(monkeypatch):
    import scipy.stats as sps

    import agents.evaluation as ev

    x = np.random.default_rng(3).gamma(2.0, 90.0, 3000)  # 3000 x 9999 values: 30 batches of 333
    lo, hi = bootstrap_ci(x, seed=4)
    one = sps.bootstrap((x,), np.mean, n_resamples=9999, method="BCa", rng=np.random.default_rng(4),
                        vectorized=True)
    assert (lo, hi) == (float(one.confidence_interval.low), float(one.confidence_interval.high))
    monkeypatch.setattr(ev, "BOOTSTRAP_BLOCK", 10**12)  # one block
    assert bootstrap_ci(x, seed=4) == (lo, hi)


def _hand_stats(incidents, steps, cost=None):
    """EpisodeStats built by hand (seeds 0..n-1), nothing but the given arrays varying."""
    n = len(incidents)
    zeros = np.zeros(n, np.int64)
    return EpisodeStats(seeds=np.arange(n, dtype=np.int64),
                        cost=np.asarray(cost if cost is not None else np.linspace(1.0, 2.0, n), float),
                        comfort_exceedances=zeros, safety_incidents=np.asarray(incidents, np.int64),
                        restricted_section_months=zeros, works=zeros, steps=np.asarray(steps, np.int64),
                        terminated=np.ones(n, bool), policy="hand")


def _wilson_closed_form(k, n, z=1.959963984540054):
    """Wilson (1927): (p + z²/2n ± z sqrt(p(1-p)/n + z²/4n²)) / (1 + z²/n)."""
    p = k / n
    centre, half = p + z * z / (2 * n), z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (centre - half) / (1 + z * z / n), (centre + half) / (1 + z * z / n)


def test_safety_summary_of_hand_built_episodes():
    """3 of 10 episodes with an incident (6 incidents in all), every episode 120 months."""
    incidents = [0, 0, 2, 0, 1, 0, 0, 0, 3, 0]
    st = _hand_stats(incidents, [120] * 10)
    s = summarize(st, seed=3)
    assert s["mean_safety_incidents"] == pytest.approx(0.6)
    assert (s["safety_incidents_ci_low"], s["safety_incidents_ci_high"]) == bootstrap_ci(incidents, seed=3)
    assert 0.0 <= s["safety_incidents_ci_low"] < 0.6 < s["safety_incidents_ci_high"]
    assert s["incident_fraction"] == 0.3
    lo, hi = _wilson_closed_form(3, 10)
    assert (s["incident_fraction_ci_low"], s["incident_fraction_ci_high"]) == pytest.approx((lo, hi), rel=1e-12)
    assert (lo, hi) == pytest.approx((0.10779126740630102, 0.6032218525388546), rel=1e-12)
    assert (s["mean_months"], s["months_ci_low"], s["months_ci_high"]) == (120.0, 120.0, 120.0)
    assert "terminated_fraction" not in s and "mean_steps" not in s


def test_safety_summary_without_incidents_and_uneven_months():
    steps = [12, 12, 7, 12, 3, 12, 12, 9]
    s = summarize(_hand_stats([0] * 8, steps), seed=0)
    assert s["mean_safety_incidents"] == 0.0 and s["safety_incidents_ci_low"] == s["safety_incidents_ci_high"] == 0.0
    # Wilson at k = 0: [0, z²/(n + z²)], not the bootstrap's point
    z2 = 1.959963984540054 ** 2
    assert s["incident_fraction"] == 0.0 and s["incident_fraction_ci_low"] == pytest.approx(0.0, abs=1e-15)
    assert s["incident_fraction_ci_high"] == pytest.approx(z2 / (8 + z2), rel=1e-12)
    assert s["mean_months"] == pytest.approx(np.mean(steps))
    assert (s["months_ci_low"], s["months_ci_high"]) == bootstrap_ci(steps, seed=0)
    assert s["months_ci_low"] < s["mean_months"] < s["months_ci_high"] <= 12.0
    full = summarize(_hand_stats([1] * 8, steps), seed=0)      # every episode: Wilson [z²/(n + z²) below 1, 1]
    assert full["incident_fraction"] == 1.0 and full["incident_fraction_ci_high"] == pytest.approx(1.0)
    assert full["incident_fraction_ci_low"] == pytest.approx(8 / (8 + z2), rel=1e-12)


def test_wilson_ci_and_its_errors():
    from scipy.stats import binomtest

    from agents.evaluation import wilson_ci

    for k, n, cl in [(3, 10, 0.95), (0, 1, 0.95), (17, 1000, 0.9)]:
        ci = binomtest(k, n).proportion_ci(confidence_level=cl, method="wilson")
        assert wilson_ci(k, n, cl) == (ci.low, ci.high)
    assert wilson_ci(3, 10) == pytest.approx(_wilson_closed_form(3, 10), rel=1e-12)
    with pytest.raises(ValueError, match="n=0"):
        wilson_ci(0, 0)
    with pytest.raises(ValueError, match="k=11"):
        wilson_ci(11, 10)
    with pytest.raises(ValueError, match="k=-1"):
        wilson_ci(-1, 10)
    with pytest.raises(ValueError, match="confidence_level"):
        wilson_ci(1, 10, 1.0)


def test_paired_difference_of_incidents():
    a = _hand_stats([0, 2, 1, 0, 3], [12] * 5)
    b = _hand_stats([1, 0, 1, 0, 0], [12] * 5)
    d = paired_difference(a, b, metric="safety_incidents", n_resamples=999)
    assert d["differences"].tolist() == [-1.0, 2.0, 0.0, 0.0, 3.0] and d["mean"] == pytest.approx(0.8)
    assert d["ci_low"] <= d["mean"] <= d["ci_high"]
