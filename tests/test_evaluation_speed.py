"""The fast evaluation path changes no result: per-episode statistics of the harness (direct
stepping, no info profiles, the heuristics' compiled kernel, the cached irregularity sampler,
env reuse across chunks) equal to the bit those of a plain gymnasium loop over the reference
parts (the wrapped env with its profiles, the heuristics' numpy rules, the sampler as it was)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import solver.irregularity as irr
import tunnelgym  # noqa: F401  (registers the ids)
from agents import parallel_evaluation as pe
from agents.evaluation import METRICS, evaluate_policy_episodes
from agents.heuristics import HEURISTICS, PracticeRules, ThresholdMaintenance, make_heuristic
from agents.policy_spec import policy_spec
from solver.sweeps.parallel import make_executor

SMALL = "tunnelgym/TunnelMaintenanceSmall-v1"
STANDARD = "tunnelgym/TunnelMaintenance-v1"


def reference_sample_german_fft(length_m, dx_m, level_or_spectrum, rng, wavelength_min_m=1.0,
                                wavelength_max_m=80.0, x0_m=0.0):
    """solver.irregularity.sample_german_fft before its grid was cached (verbatim)."""
    import scipy.fft as sfft

    length, dx, lmin, lmax, x0 = irr._check_sample_args(length_m, dx_m, wavelength_min_m,
                                                        wavelength_max_m, x0_m, rng)
    spec = irr._resolve_spectrum(level_or_spectrum)
    n_pts = int(math.floor(length / dx * (1.0 + 1e-12))) + 1
    M = sfft.next_fast_len(2 * n_pts, real=True)
    dW = 2.0 * math.pi / (M * dx)
    k0 = max(1, int(math.ceil((2.0 * math.pi / lmax) / dW - 1e-9)))
    k1 = min((M - 1) // 2, int(math.floor((2.0 * math.pi / lmin) / dW + 1e-9)))
    k = np.arange(k0, k1 + 1)
    W = k * dW
    amp, phases = irr._terms(spec, W, dW, rng)
    C = np.zeros((len(irr.COMPONENTS), M // 2 + 1), complex)
    C[:, k] = 0.5 * M * amp * np.exp(1j * (phases + W * x0))
    eta = sfft.irfft(C, n=M, axis=1)[:, :n_pts]
    x = x0 + np.arange(n_pts, dtype=float) * dx
    z_v, theta_c, y_a, g = eta
    b = spec.b
    return irr.IrregularityProfile(x_m=x, left_vertical_m=z_v - b * theta_c,
                                   right_vertical_m=z_v + b * theta_c,
                                   left_lateral_m=y_a - 0.5 * g, right_lateral_m=y_a + 0.5 * g, b_m=b)


def plain_loop(env_id, name, seeds, params=None, env_kwargs=None):
    """Per-episode statistics by the plain gymnasium loop over the reference parts."""
    env = gym.make(env_id, **(env_kwargs or {}))
    assert env.unwrapped.info_profiles
    pol = make_heuristic(name, env, **(params or {}))
    sf = env.unwrapped.scenario.safety
    line = float(env.unwrapped.levels_kmh[0])
    rows = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        got = dict.fromkeys(METRICS, 0)
        got["cost"] = 0.0
        while True:
            a = pol._act_one(np.asarray(obs, float), env.unwrapped.action_masks())   # numpy rules
            obs, r, term, trunc, info = env.step(a)
            assert "settlement" in info
            got["cost"] -= float(r)
            got["comfort_exceedances"] += int(np.count_nonzero(info["indices"]["car_body_acc"]
                                                               > sf.car_body_acc_limit_m_s2))
            got["safety_incidents"] += len(info["incidents"])
            got["restricted_section_months"] += int(np.count_nonzero(info["speed_kmh"] < line))
            got["works"] += int(np.count_nonzero(info["works"]))
            got["steps"] += 1
            if term or trunc:
                break
        got["terminated"] = bool(term)
        rows.append(got)
    env.close()
    return rows


def rows_of(stats):
    return [{m: getattr(stats, m)[i].item() for m in METRICS} for i in range(len(stats))]


@pytest.fixture()
def reference_sampler(monkeypatch):
    monkeypatch.setattr(irr, "sample_german_fft", reference_sample_german_fft)


CASES = [(SMALL, name, (0, 7, 31)) for name in sorted(HEURISTICS)] + [(STANDARD, "threshold-maintenance", (3, 4)),
                                                                       (STANDARD, "practice-rules", (5,))]


@pytest.mark.parametrize("env_id, name, seeds", CASES)
def test_fast_path_equals_the_plain_loop(monkeypatch, env_id, name, seeds):
    with monkeypatch.context() as m:
        m.setattr(irr, "sample_german_fft", reference_sample_german_fft)
        ref = plain_loop(env_id, name, seeds)
    assert any(r["works"] or r["restricted_section_months"] for r in ref) or name == "do-nothing"
    env = gym.make(env_id)
    for seed in seeds:                                   # seeds one by one and as one run
        got = evaluate_policy_episodes(make_heuristic(name, env), env_id, 1, seed)
        assert rows_of(got) == [ref[seeds.index(seed)]]
    if list(seeds) == list(range(seeds[0], seeds[0] + len(seeds))):
        got = evaluate_policy_episodes(make_heuristic(name, env), env_id, len(seeds), seeds[0])
        assert rows_of(got) == ref
    env.close()


def test_pool_with_env_reuse_equals_the_plain_loop(reference_sampler):
    seeds = list(range(20, 29))
    params = {"shim_chord_mm": 3.0}
    ref = plain_loop(SMALL, "threshold-maintenance", seeds, params)
    spec = policy_spec("threshold-maintenance")
    spec = type(spec)(spec.kind, spec.name, params=params)
    with make_executor(workers=2) as ex:                 # 9 chunks on 2 workers: envs reused
        par = pe.evaluate_parallel(spec, SMALL, 9, 20, executor=ex, n_chunks=9)
    assert rows_of(par) == ref
    with make_executor(workers=1) as ex:                 # in-process chunks: no env kept after
        inproc = pe.evaluate_parallel(spec, SMALL, 9, 20, executor=ex, n_chunks=3)
    assert rows_of(inproc) == ref
    assert not pe._IDLE_ENVS


def test_other_wrappers_get_the_plain_loop():
    class Doubled(gym.Wrapper):
        def step(self, action):
            obs, r, term, trunc, info = self.env.step(action)
            return obs, 2.0 * r, term, trunc, info

    pol = ThresholdMaintenance.for_env(gym.make(SMALL))
    plain = evaluate_policy_episodes(pol, SMALL, 2, 0, env_kwargs={"horizon_months": 12})
    made = []

    def factory(**kw):
        made.append(Doubled(gym.make(SMALL, **kw)))
        return made[-1]

    doubled = evaluate_policy_episodes(pol, factory, 2, 0, env_kwargs={"horizon_months": 12})
    np.testing.assert_array_equal(doubled.cost, 2.0 * plain.cost)
    assert made[0].unwrapped.info_profiles                    # left as it was

    assert not made[0].unwrapped.lean_info                    # never switched on there

    env = gym.make(SMALL, horizon_months=12)
    seen = []

    class Peeking:                                           # sees lean_info during the run
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            seen.append(env.unwrapped.lean_info)
            return pol.predict(obs, state, episode_start, deterministic)

    evaluate_policy_episodes(Peeking(), lambda **_: env, 1, 0)
    assert seen and all(seen)                                # direct stepping: lean infos
    assert env.unwrapped.info_profiles                       # restored after the run
    assert not env.unwrapped.lean_info


def test_step_counts_equal_numpys():
    """The harness's per-step counts = count_nonzero of the info's arrays (NaN, other dtypes,
    lists)."""
    from agents.evaluation import _counts_of

    rng = np.random.default_rng(0)
    for trial in range(200):
        n = int(rng.integers(1, 30))
        acc = rng.uniform(0.0, 2.0, n)
        acc[rng.random(n) < 0.1] = np.nan
        speed = rng.choice([80.0, 60.0, 45.0, 25.0], n)
        works = rng.integers(0, 3, n)
        if trial % 3 == 1:
            acc, speed, works = acc.astype(np.float32), speed.astype(np.float32), works.astype(bool)
        elif trial % 3 == 2:
            acc, speed, works = acc.tolist(), speed.tolist(), works.tolist()
        info = {"indices": {"car_body_acc": acc}, "speed_kmh": speed, "works": works}
        ref = (int(np.count_nonzero(np.asarray(acc) > 0.9)),
               int(np.count_nonzero(np.asarray(speed) < 80.0)),
               int(np.count_nonzero(np.asarray(works))))
        assert _counts_of(info, 0.9, 80.0) == ref


def test_edited_heuristic_parameters_are_seen():
    """The kernel's parameter vector is kept while params are unchanged, remade when edited."""
    env = gym.make(STANDARD)
    pol = ThresholdMaintenance.for_env(env)
    obs = random_observations(np.random.default_rng(4), 64, 12, 4)
    before = pol.predict(obs)[0]
    assert (before[:, 1::2] == 1).any()                       # some shimming at 6 mm
    pol.params["shim_chord_mm"] = 500.0                      # never
    fresh = ThresholdMaintenance.for_env(env, shim_chord_mm=500.0)
    after = pol.predict(obs)[0]
    np.testing.assert_array_equal(after, fresh.predict(obs)[0])
    assert not np.array_equal(after, before)
    env.close()


def test_time_limit_counted_as_the_wrapper_counts(reference_sampler):
    for kw in ({"horizon_months": 12, "max_episode_steps": 5},     # the wrapper's limit first
               {"horizon_months": 4, "max_episode_steps": 9}):     # the env's horizon first
        ref = plain_loop(SMALL, "practice-rules", [0, 1, 2], {"level1_chord_mm": 1.0}, kw)
        got = evaluate_policy_episodes(PracticeRules.for_env(gym.make(SMALL), level1_chord_mm=1.0),
                                       SMALL, 3, 0, env_kwargs=kw)
        assert rows_of(got) == ref
        assert got.steps.max() == min(kw.values())


# ---------------------------------------------------------------------- heuristics' kernel
def random_observations(rng, k, n, L):
    obs = rng.uniform(0, 1.5, (k, 9 * n + 1)).astype(np.float32)
    obs[:, 3:-1:9] = rng.integers(0, L, (k, n)) / (L - 1)
    obs[: k // 2] = np.round(obs[: k // 2] * 4) / 4            # ties in the ranking and at thresholds
    obs[k // 4: k // 2, 1:-1:9] = 0.6                           # chord exactly at 6 mm in every section
    return obs


@pytest.mark.parametrize("env_id", [SMALL, STANDARD])
@pytest.mark.parametrize("name", sorted(HEURISTICS))
def test_kernel_decides_as_the_numpy_rules(env_id, name):
    env = gym.make(env_id)
    n, L = env.unwrapped.n_sections, env.unwrapped.n_levels
    cls = HEURISTICS[name]
    rng = np.random.default_rng(len(name) + n)
    tried = 0
    for trial in range(25):
        params = {}
        if trial:
            params = {k: float(rng.uniform(lo, hi)) for k, (_, lo, hi, _) in cls.search_space().items()}
            params["capacity"] = float(rng.integers(0, 5))
            levels = sorted(params.pop(f"level{i}_chord_mm") for i in (1, 2, 3) if f"level{i}_chord_mm" in params)
            params.update({f"level{i + 1}_chord_mm": v for i, v in enumerate(levels)})
        try:
            pol = make_heuristic(name, env, **params)
        except ValueError:
            continue
        assert pol._fast_kind >= 0
        tried += 1
        k = 48
        obs = random_observations(rng, k, n, L)
        masks = rng.random((k, n * (L + 3))) < 0.7
        if trial % 2:
            for i in range(n):
                masks[:, i * (L + 3):i * (L + 3) + L] = True
        ref = np.stack([pol._act_one(obs[j].astype(float), masks[j]) for j in range(k)])
        np.testing.assert_array_equal(pol.predict(obs, action_masks=masks)[0], ref)
        np.testing.assert_array_equal(pol.predict(obs.astype(float), action_masks=masks)[0], ref)
        np.testing.assert_array_equal(np.stack([pol.predict(obs[j], action_masks=masks[j])[0]
                                                for j in range(k)]), ref)
        one = np.stack([pol._act_one(obs[j].astype(float), masks[0]) for j in range(k)])
        np.testing.assert_array_equal(pol.predict(obs, action_masks=masks[0])[0], one)
        free = np.stack([pol._act_one(obs[j].astype(float), np.ones(n * (L + 3), bool)) for j in range(k)])
        np.testing.assert_array_equal(pol.predict(obs)[0], free)
    assert tried >= 20
    env.close()


def test_numpy_path_for_nan_and_overridden_rules():
    env = gym.make(SMALL)
    pol = PracticeRules.for_env(env)
    obs = random_observations(np.random.default_rng(0), 1, 4, 4)[0]
    obs[1] = np.nan
    called = []
    orig = pol._act_one
    pol._act_one = lambda o, m: called.append(1) or orig(o, m)
    pol.predict(obs)
    assert called                                       # a NaN: the numpy rules decide

    class Cautious(PracticeRules):
        def _rule(self, feats, time_left, levels):
            speed, shim, grout = super()._rule(feats, time_left, levels)
            return np.maximum(speed, 1), shim, grout

    c = Cautious.for_env(env)
    assert c._fast_kind == -1
    assert min(c.predict(obs * 0)[0][0::2]) == 1


# ---------------------------------------------------------------------- irregularity sampler
@pytest.mark.parametrize("args", [(1325.0, 0.5, "low", -70.0), (400.0, 0.25, "german-high", 0.0),
                                  (3.0, 0.5, "low", 1.5), (1000.0, 0.1, irr.GERMAN_HIGH, 12.3)])
def test_sampler_bit_identical_and_same_draws(args):
    length, dx, level, x0 = args
    for seed in (0, 1, 12345):
        r_ref, r_new = np.random.default_rng(seed), np.random.default_rng(seed)
        ref = reference_sample_german_fft(length, dx, level, r_ref, x0_m=x0)
        for _ in range(2):                               # cold and cached grid
            r_new = np.random.default_rng(seed)
            new = irr.sample_german_fft(length, dx, level, r_new, x0_m=x0)
            assert r_new.bit_generator.state == r_ref.bit_generator.state
            for f in ("x_m",) + irr._PROFILE_FIELDS:
                assert getattr(new, f).tobytes() == getattr(ref, f).tobytes(), f
            assert new.b_m == ref.b_m
            new.x_m[0] = 1e9                             # the profile owns its arrays
    assert not irr._fft_grid(*map(float, (length, dx, 1.0, 80.0, x0)),
                             irr._resolve_spectrum(level)).x.flags.writeable
