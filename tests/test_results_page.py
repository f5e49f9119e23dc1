"""The results page and the README's headline table come from the files under results/."""

import json

import pytest

from agents import results_page
from agents.results_page import END, START, main, readme_block, results_markdown, stale, write_all


def _row(policy, cost, diff, kind="heuristic"):
    return {"policy": policy, "kind": kind, "n_episodes": 7, "mean_cost": cost, "ci_low": cost - 1,
            "ci_high": cost + 1, "safety_incidents": 0.0, "diff_vs_best_heuristic": diff,
            "diff_ci_low": diff - 0.5, "diff_ci_high": diff + 0.5, "best_heuristic": "b"}


@pytest.fixture
def tree(tmp_path):
    for _t, _e, rel in results_page.BENCHES:
        d = tmp_path / rel
        d.mkdir(parents=True)
        rows = [_row("a", 12.5, 2.25), _row("b", 10.25, 0.0, "heuristic (tuned)")]
        (d / "bench.json").write_text(json.dumps(rows))
        (d / "bench.md").write_text(f"table of {rel}\n")
        (d / "bench.png").write_bytes(b"\x89PNG " + rel.encode())
    (tmp_path / "README.md").write_text(f"intro\n{START}\nold\n{END}\nafter\n")
    return tmp_path


def test_readme_block_holds_the_bench_rows(tree):
    block = readme_block(tree)
    assert block.startswith(START) and block.endswith(END)
    assert "| a | heuristic | 12.5 [11.5, 13.5] | 0 | 2.25 [1.75, 2.75] |" in block
    assert "| b | heuristic (tuned) | 10.25 [9.25, 11.25] | 0 | 0 [-0.5, 0.5] |" in block
    assert "7 episodes on reset seeds 1000-1006" in block and "best heuristic (b)" in block


def test_write_all_then_nothing_is_stale_and_a_changed_result_is(tree):
    assert stale(tree)                       # nothing generated yet
    write_all(tree)
    assert stale(tree) == []
    readme = (tree / "README.md").read_text()
    assert readme.startswith("intro\n" + START) and readme.endswith(END + "\nafter\n") and "old" not in readme
    page = (tree / "docs" / "results.md").read_text()
    for _t, env_id, rel in results_page.BENCHES:
        assert f"table of {rel}" in page
        slug = env_id.removeprefix("tunnelgym/").lower()
        assert (tree / "docs" / "img" / "results" / f"{slug}-bench.png").read_bytes() == b"\x89PNG " + rel.encode()
    rel = results_page.BENCHES[0][2]
    rows = json.loads((tree / rel / "bench.json").read_text())
    rows[0]["mean_cost"] = 99.0
    (tree / rel / "bench.json").write_text(json.dumps(rows))
    assert stale(tree) == [tree / "README.md"]


def test_missing_markers_and_missing_bench_are_errors(tree):
    (tree / "README.md").write_text("no markers\n")
    with pytest.raises(ValueError, match="markers"):
        write_all(tree)
    (tree / results_page.BENCHES[0][2] / "bench.json").unlink()
    with pytest.raises(FileNotFoundError, match="tunnelgym bench --out"):
        readme_block(tree)


def test_tuning_tables_come_from_the_optimise_files(tree):
    assert "## Shipped tuned heuristics" not in results_markdown(tree)    # no files, no section


def test_the_repository_is_up_to_date():
    assert main(["--check"]) == 0, "run `python -m agents.results_page`"
