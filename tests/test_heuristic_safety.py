"""Every heuristic respects the emergency restriction: on the fragile line (results/v1/fragile.yaml,
Q/P limit 0.105, many incidents) a section held after an incident is asked for the lowest speed
level, and the env never overrides a heuristic's speed or a works choice the mask forbade."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import tunnelgym  # noqa: F401  (registers the ids)
from agents.evaluation import evaluate_policy_episodes
from agents.heuristics import HEURISTICS, make_heuristic

ENV_ID = "tunnelgym/TunnelMaintenanceSmall-v1"
FRAGILE = str(Path(__file__).resolve().parents[1] / "results" / "v1" / "fragile.yaml")
SEEDS = (3, 11)
MONTHS = 30

#: parameters that make each heuristic do works and restrict speeds often (more masks met)
BUSY = {
    "do-nothing": {},
    "speed-restriction": {"fraction": 0.5, "lift_ratio": 0.9},
    "threshold-maintenance": {"shim_chord_mm": 0.5, "grout_depth_mm": 5.0},
    "preventive-grouting": {"interval_months": 6.0, "min_depth_mm": 0.0},
    "practice-rules": {"shim_chord_mm": 0.5, "level1_chord_mm": 1.0, "level2_chord_mm": 2.0,
                       "level3_chord_mm": 3.0},
    "index-guard": {"fraction": 0.97, "lift_ratio": 0.95, "shim_chord_mm": 0.5},
}


@pytest.fixture(scope="module")
def env():
    e = gym.make(ENV_ID, scenario=FRAGILE, horizon_months=MONTHS)
    yield e
    e.close()


def run(env, policy, seed: int, use_mask: bool = True) -> dict:
    """One episode; per step the sections held before it, the speeds asked for there, and the
    env's overrides of the step."""
    base = env.unwrapped
    low = base.n_levels - 1
    obs, info = env.reset(seed=seed)
    held_before = np.asarray(info["emergency"], bool)
    out = {"held_steps": 0, "held_speeds": [], "speed_overridden": [], "masked_works": [],
           "mask_disagrees": 0, "works_in_held": 0, "steps": 0}
    done = False
    while not done:
        mask = base.action_masks()
        m = mask.reshape(base.n_sections, base.n_levels + 3)
        # the mask says what info["emergency"] says: only the lowest level where held
        out["mask_disagrees"] += int(np.any(held_before != (~m[:, :low].any(axis=1) & m[:, low])))
        action, _ = policy.predict(obs, action_masks=mask if use_mask else None)
        speeds = action[0::2]
        out["held_steps"] += int(held_before.sum())
        out["held_speeds"] += speeds[held_before].tolist()
        out["works_in_held"] += int(np.count_nonzero(action[1::2][held_before]))
        obs, _, term, trunc, info = env.step(action)
        out["speed_overridden"] += info["speed_overridden"]
        out["masked_works"] += [o for o in info["overridden"] if o["reason"] == "masked"]
        held_before = np.asarray(info["emergency"], bool)
        out["steps"] += 1
        done = term or trunc
    return out


@pytest.mark.parametrize("busy", [False, True], ids=["defaults", "busy"])
@pytest.mark.parametrize("name", sorted(HEURISTICS))
def test_heuristics_ask_for_the_lowest_level_where_held_and_are_never_overridden(env, name, busy):
    policy = make_heuristic(name, env, **(BUSY[name] if busy else {}))
    low = env.unwrapped.n_levels - 1
    held = 0
    for seed in SEEDS:
        got = run(env, policy, seed)
        assert got["steps"] == MONTHS
        assert got["mask_disagrees"] == 0
        assert got["held_speeds"] == [low] * got["held_steps"]
        assert got["speed_overridden"] == []
        assert got["masked_works"] == []
        held += got["held_steps"]
    assert held >= 10                     # the fragile line holds sections: the check bites


def test_without_the_mask_the_env_overrides_a_held_section(env):
    """The control: a policy that ignores the mask (do-nothing asks for line speed) is overridden
    in a held section, so an empty ``speed_overridden`` above is the heuristics' doing."""
    got = run(env, make_heuristic("do-nothing", env), SEEDS[0], use_mask=False)
    assert got["held_steps"] > 0
    assert len(got["speed_overridden"]) == got["held_steps"]
    assert {o["reason"] for o in got["speed_overridden"]} == {"emergency restriction"}


def test_works_in_a_held_section_lift_its_restriction(env):
    """The practice rules' shimming (at 0.5 mm here) lifts an emergency restriction the step
    after the works; the heuristic then chooses the section's speed again."""
    policy = make_heuristic("practice-rules", env, **BUSY["practice-rules"])
    lifted = 0
    for seed in SEEDS:
        obs, info = env.reset(seed=seed)
        held = np.asarray(info["emergency"], bool)
        done = False
        while not done:
            action, _ = policy.predict(obs, action_masks=env.unwrapped.action_masks())
            obs, _, term, trunc, info = env.step(action)
            works = info["works"]
            now = np.asarray(info["emergency"], bool)
            # held, works done, no new incident there: free the next step
            free = held & (works != 0) & ~np.isin(np.arange(now.size), info["incidents"])
            assert not now[free].any()
            lifted += int(free.sum())
            held = now
            done = term or trunc
    assert lifted > 0


def test_index_guard_has_the_incidents_it_has_on_the_fragile_line(env):
    """The index guard and the practice rules on the same fragile-line seeds: both meet incidents
    (the line is fragile) and both run the whole horizon (an incident ends nothing)."""
    stats = {name: evaluate_policy_episodes(make_heuristic(name, env), ENV_ID, 4, 20,
                                            env_kwargs={"scenario": FRAGILE, "horizon_months": MONTHS})
             for name in ("index-guard", "practice-rules")}
    for st in stats.values():
        assert st.safety_incidents.sum() > 0
        assert st.steps.tolist() == [MONTHS] * 4
    assert stats["index-guard"].restricted_section_months.sum() > 0
