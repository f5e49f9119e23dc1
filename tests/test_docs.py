"""The documentation site builds with --strict, and its generated pages are up to date.

The build (mkdocs.yml, pages in docs/, notebooks rendered from notebooks/ without executing
them, the API reference by mkdocstrings) runs as ``.venv``'s ``mkdocs build --strict`` in a
subprocess into a temporary directory: a broken link or anchor, a missing page or a docstring
mkdocstrings cannot render fails it, with the build's output in the message. About 10 s on 2 cores.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"

def _run(args: list[str], timeout: float = 300) -> subprocess.CompletedProcess:
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    return subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=timeout, env=env)


def test_site_builds_strict(tmp_path):
    for module in ("mkdocs", "material", "mkdocstrings_handlers.python", "mkdocs_jupyter"):
        pytest.importorskip(module)  # the docs extra (also in dev)
    site = tmp_path / "site"
    r = _run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)])
    assert r.returncode == 0, f"mkdocs build --strict failed (exit {r.returncode}):\n{r.stdout}\n{r.stderr}"
    for page in ("index.html", "model.html", "environment.html", "scenario_fields.html", "cli.html",
                 "agents.html", "calibration.html", "settlement_calibration.html", "testing.html", "speed.html",
                 "api/solver.html", "api/tunnelgym.html", "api/agents.html"):
        assert (site / page).is_file(), page
    # every notebook is rendered from notebooks/, as saved (with its outputs), none copied into docs/
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        html = site / "notebooks" / f"{nb.stem}.html"
        assert html.is_file(), nb.name
        assert "<img" in html.read_text(encoding="utf-8"), f"{nb.name}: rendered without its saved figures"
    assert not list(DOCS.rglob("*.ipynb"))
    # the API reference carries the docstrings of the modules it names
    assert "TunnelMaintenanceEnv" in (site / "api" / "tunnelgym.html").read_text(encoding="utf-8")


def test_scenario_fields_page_is_up_to_date():
    from tunnelgym.scenario_docs import COMMAND, markdown

    page = DOCS / "scenario_fields.md"
    assert page.read_text(encoding="utf-8") == markdown(), f"docs/scenario_fields.md is out of date: run `{COMMAND}`"


def test_scenario_fields_page_lists_every_field_with_a_source():
    import dataclasses

    from tunnelgym.scenario import Scenario, load_scenario
    from tunnelgym.scenario_docs import markdown

    text = markdown()
    sc = load_scenario("default")
    for f in dataclasses.fields(Scenario):
        if f.name in ("name", "description", "model"):
            continue
        for sf in dataclasses.fields(type(getattr(sc, f.name))):
            row = next((line for line in text.splitlines() if line.startswith(f"| `{sf.name}` |")), None)
            assert row is not None, f"{f.name}.{sf.name}"
            assert row.split("|")[5].strip() not in ("", "–") or "one month" in row, row


def test_scenario_fields_check_mode(tmp_path):
    from tunnelgym.scenario_docs import main

    out = tmp_path / "fields.md"
    assert main(["--out", str(out)]) == 0
    assert main(["--check", str(out)]) == 0
    out.write_text(out.read_text(encoding="utf-8") + "edited\n", encoding="utf-8")
    assert main(["--check", str(out)]) == 1


def test_cli_page_is_up_to_date():
    r = _run([sys.executable, "-m", "tunnelgym.cli.reference", "--check", "docs/cli.md"], timeout=120)
    assert r.returncode == 0, r.stderr


def test_getting_started_examples_are_the_readmes_tested_ones():
    """The Python examples of the getting-started page are blocks of the README, which
    tests/test_readme.py runs."""
    fence = re.compile(r"```python\n(.*?)```", re.S)
    readme = fence.findall((ROOT / "README.md").read_text(encoding="utf-8"))
    page = fence.findall((DOCS / "getting_started.md").read_text(encoding="utf-8"))
    assert len(page) == 3
    for block in page:
        assert block in readme, block[:200]
