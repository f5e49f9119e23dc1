"""The environment replays its recorded seeded episodes (tests/reference/episode_recording.json):
bit for bit on the machine that recorded them, to rounding elsewhere. A refactor that changes
what any step returns fails here, naming the case and the first step that differs."""

import copy
import json

from reference.recording import CASES, HARNESS, RECORDING, compare, record_all


def test_the_recorded_episodes_replay():
    old = json.loads(RECORDING.read_text())
    assert set(old["cases"]) == {c[0] for c in CASES} | {h[0] for h in HARNESS}
    assert compare(old, record_all()) == []


def test_compare_names_the_first_step_that_differs():
    old = json.loads(RECORDING.read_text())
    name = CASES[0][0]
    new = copy.deepcopy(old)
    new["cases"][name][3]["digest"] = "0" * 16
    new["cases"][name][5]["summary"][0] += 1.0
    assert compare(old, new) == [f"{name}: step 3 differs (digest {old['cases'][name][3]['digest']} recorded, "
                                 f"{'0' * 16} now)"]
    other = dict(new, machine={"cpu": "another"})            # elsewhere only the summaries count
    assert len(compare(old, other)) == 1 and "step 5 differs (summary" in compare(old, other)[0]
    del new["cases"][name][-1]
    assert f"{name}: {len(old['cases'][name])} steps recorded" in compare(old, new)[0]
