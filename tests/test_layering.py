"""Imports point one way: agents -> tunnelgym -> solver; the command line (tunnelgym.__main__ and
the package tunnelgym.cli) is the one place allowed to import all three; solver never imports
gymnasium or torch; inside solver, the sweeps (solver.sweeps) and the inverse problem (calibration,
sensitivity, targets) sit on top of the physics, which never imports them; and no module of solver,
tunnelgym and agents imports itself through others (no import cycle).

The rules are the import contracts of ``[tool.importlinter]`` in pyproject.toml, checked by
``lint-imports`` (import-linter: every import statement counts, function-level ones too). Beside
them: the contracts' module lists name every module of solver and tunnelgym (import-linter checks
the modules it is given, and a new module would be left out); each contract breaks on the import
it forbids (the real contracts on a copy of the packages in a tmp dir); and, at run time, importing
the solver loads no gymnasium or torch, not even through a third-party package or importlib (which
import-linter does not read).

Cycles: import-linter has no cycle contract in every 2.x version, so :func:`import_cycles` reads
the import graph of grimp (import-linter's own graph builder), which holds every import statement
too (function-level, ``if TYPE_CHECKING:``): a lazy import cannot hide a cycle from it.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import grimp
import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: import-linter brings tomli
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("solver", "tunnelgym", "agents")

#: every solver module the run-time check imports (the physics, the evaluators, the sweeps)
SOLVER_MODULES = ("solver", "solver.excitation", "solver.simulate", "solver.model", "solver.fast",
                  "solver.full_evaluator", "solver.sweeps.driver", "solver.sweeps.parallel",
                  "solver.sweeps.result_cache", "solver.sweeps.thresholds",
                  "solver.sweeps.surfaces")
#: the physics: the run's excitation, the model, the time-domain run, the fast evaluator
PHYSICS_MODULES = ("solver", "solver.excitation", "solver.model", "solver.kernel",
                   "solver.simulate", "solver.fast", "solver.indices")

#: solver modules that are not physics: the sweeps and the inverse problem
SOLVER_ABOVE_PHYSICS = ("solver.calibration", "solver.sensitivity", "solver.targets",
                        "solver.target_model", "solver.param_space")


def _contracts(root: Path = ROOT) -> dict[str, dict]:
    """id -> contract of ``[tool.importlinter]`` in ``root``/pyproject.toml."""
    config = tomllib.loads((root / "pyproject.toml").read_text(encoding="utf-8"))
    return {c["id"]: c for c in config["tool"]["importlinter"]["contracts"]}


def _modules(root: Path, package: str) -> set[str]:
    """The dotted names of the modules of ``package`` under ``root`` (from the files)."""
    out = set()
    for path in (root / package).rglob("*.py"):
        parts = path.relative_to(root).with_suffix("").parts
        out.add(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return out


#: the command line: the package tunnelgym.cli (every module in it) and ``python -m tunnelgym``
CLI_PACKAGE = "tunnelgym.cli"
#: the layers contract's ignore rules, exactly: the command line's imports of agents
CLI_IGNORE_RULES = {"tunnelgym.__main__ -> agents.**", "tunnelgym.cli -> agents.**", "tunnelgym.cli.** -> agents.**"}


def _is_cli(module: str) -> bool:
    return module in ("tunnelgym.__main__", CLI_PACKAGE) or module.startswith(CLI_PACKAGE + ".")


def unplaced_modules(root: Path = ROOT) -> list[str]:
    """What the contracts' module lists get wrong: a module of solver or tunnelgym that no list
    places, a listed module that does not exist, a command-line module listed as not one, an ignore
    rule of the layers contract other than the command line's (:data:`CLI_IGNORE_RULES`)."""
    c = _contracts(root)
    problems = []
    solver, tunnelgym = _modules(root, "solver"), _modules(root, "tunnelgym")
    physics = set(c["physics-below-sweeps"]["source_modules"])
    above = {m for m in solver if m == "solver.sweeps" or m.startswith("solver.sweeps.")
             or m in SOLVER_ABOVE_PHYSICS}
    problems += [f"{m}: neither physics (physics-below-sweeps source_modules) nor sweeps/inverse problem"
                 for m in sorted(solver - physics - above)]
    problems += [f"{m}: listed as physics, but " + ("it does not exist" if m not in solver else "it is above it")
                 for m in sorted(physics - (solver - above))]
    rest = set(c["tunnelgym-without-agents"]["source_modules"])
    cli = {m for m in tunnelgym if _is_cli(m)}
    problems += [f"{m}: neither command line nor listed in tunnelgym-without-agents source_modules"
                 for m in sorted(tunnelgym - cli - rest)]
    problems += [f"{m}: listed in tunnelgym-without-agents, but " + (
        "it does not exist" if m not in tunnelgym else "it is a command-line module")
        for m in sorted(rest - (tunnelgym - cli))]
    rules = set(c["layers"]["ignore_imports"])
    problems += [f"`{r}`: missing from the ignore rules of the layers contract"
                 for r in sorted(CLI_IGNORE_RULES - rules)]
    problems += [f"`{r}`: an ignore rule of the layers contract beyond the command line's"
                 for r in sorted(rules - CLI_IGNORE_RULES)]
    return problems


def lint_imports(cwd: Path) -> subprocess.CompletedProcess:
    """``lint-imports`` of this interpreter's environment, run in ``cwd`` on its pyproject.toml
    (no cache written; wide, plain output so that each contract's verdict stays on one line)."""
    script = Path(sys.executable).with_name("lint-imports")
    cmd = ([str(script)] if script.is_file() else
           [sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command; "
                                  "sys.exit(lint_imports_command())"])
    env = {**os.environ, "COLUMNS": "250", "NO_COLOR": "1", "TERM": "dumb", "PYTHONPATH": str(cwd)}
    return subprocess.run([*cmd, "--no-cache", "--no-logo"], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=120)


def verdicts(out: subprocess.CompletedProcess, root: Path = ROOT) -> dict[str, str]:
    """contract id -> 'KEPT' or 'BROKEN', from the report."""
    by_name = {c["name"]: cid for cid, c in _contracts(root).items()}
    found = {}
    for line in out.stdout.splitlines():
        m = re.match(r"^(.*) (KEPT|BROKEN)\b", line.strip())
        if m and m.group(1) in by_name:
            found[by_name[m.group(1)]] = m.group(2)
    return found


def test_import_contracts_hold():
    out = lint_imports(ROOT)
    report = out.stdout + out.stderr
    assert out.returncode == 0, "lint-imports: a contract of [tool.importlinter] is broken\n" + report
    assert verdicts(out) == dict.fromkeys(_contracts(), "KEPT"), report


def test_contract_module_lists_name_every_module():
    assert unplaced_modules() == []


def _copy_packages(dest: Path) -> None:
    """solver, tunnelgym, agents (the .py files) and pyproject.toml, copied into ``dest``."""
    def not_source(directory: str, names: list[str]) -> list[str]:
        return [n for n in names if not n.endswith(".py") and not (Path(directory) / n).is_dir()
                or n == "__pycache__"]

    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, dest / pkg, ignore=not_source)
    shutil.copy(ROOT / "pyproject.toml", dest / "pyproject.toml")


#: (file, the import appended to it inside a function, the import the report names, the contracts
#: that must break: indirect imports count, e.g. tunnelgym reaches what solver imports)
VIOLATIONS = [
    ("solver/model.py", "import torch", "solver.model -> torch",
     {"solver-standalone", "tunnelgym-without-agents"}),
    ("solver/validation.py", "from tunnelgym import json_output", "solver.validation -> tunnelgym.json_output",
     {"solver-standalone", "layers"}),
    ("solver/simulate.py", "from .sweeps import thresholds", "solver.simulate -> solver.sweeps.thresholds",
     {"physics-below-sweeps"}),
    ("solver/params.py", "from . import calibration", "solver.params -> solver.calibration",
     {"physics-below-sweeps"}),
    # the one ignored import (full_evaluator -> sweeps.parallel) lets no other through
    ("solver/full_evaluator.py", "from .sweeps import thresholds",
     "solver.full_evaluator -> solver.sweeps.thresholds", {"physics-below-sweeps"}),
    ("tunnelgym/env.py", "from agents import heuristics", "tunnelgym.env -> agents.heuristics",
     {"tunnelgym-without-agents", "layers"}),
    # agents reached through the command line (whose own imports of agents are allowed)
    ("tunnelgym/works.py", "from .cli import evaluation", "tunnelgym.works -> tunnelgym.cli.evaluation",
     {"tunnelgym-without-agents"}),
    ("tunnelgym/scenario.py", "import stable_baselines3", "tunnelgym.scenario -> stable_baselines3",
     {"tunnelgym-without-agents"}),
]


@pytest.fixture(scope="module")
def packages_copy(tmp_path_factory) -> Path:
    dest = tmp_path_factory.mktemp("layering")
    _copy_packages(dest)
    return dest


@pytest.mark.parametrize(("path", "statement", "edge", "broken"), VIOLATIONS, ids=[v[0] for v in VIOLATIONS])
def test_a_forbidden_import_breaks_its_contract(packages_copy, path, statement, edge, broken):
    """The real contracts on a copy of the packages with one forbidden, function-level import."""
    target = packages_copy / path
    original = target.read_text(encoding="utf-8")
    target.write_text(original + f"\n\ndef _forbidden():\n    {statement}  # noqa\n", encoding="utf-8")
    try:
        out = lint_imports(packages_copy)
    finally:
        target.write_text(original, encoding="utf-8")
    report = out.stdout + out.stderr
    assert out.returncode == 1, report
    expected = {cid: "BROKEN" if cid in broken else "KEPT" for cid in _contracts(packages_copy)}
    assert verdicts(out, packages_copy) == expected, report
    assert edge in report, report       # the report names the import


def test_the_copy_keeps_the_contracts(packages_copy):
    """The copy without a forbidden import keeps every contract (the checks above run on the copy)."""
    out = lint_imports(packages_copy)
    assert out.returncode == 0, out.stdout + out.stderr
    assert verdicts(out, packages_copy) == dict.fromkeys(_contracts(), "KEPT")


def test_a_module_the_lists_leave_out_is_reported(tmp_path):
    _copy_packages(tmp_path)
    assert unplaced_modules(tmp_path) == []
    (tmp_path / "solver" / "new_physics.py").write_text("")
    (tmp_path / "tunnelgym" / "new_env.py").write_text("")
    (tmp_path / "tunnelgym" / "cli_new.py").write_text("")          # beside the package: not the CLI
    (tmp_path / "tunnelgym" / "cli" / "new_commands.py").write_text("")  # inside it: placed by the package
    (tmp_path / "tunnelgym" / "costs.py").unlink()
    assert unplaced_modules(tmp_path) == [
        "solver.new_physics: neither physics (physics-below-sweeps source_modules) nor sweeps/inverse problem",
        "tunnelgym.cli_new: neither command line nor listed in tunnelgym-without-agents source_modules",
        "tunnelgym.new_env: neither command line nor listed in tunnelgym-without-agents source_modules",
        "tunnelgym.costs: listed in tunnelgym-without-agents, but it does not exist",
    ]
    pyproject = tmp_path / "pyproject.toml"
    text = pyproject.read_text(encoding="utf-8")
    pyproject.write_text(text.replace('"tunnelgym.cli.** -> agents.**",', '"tunnelgym.works -> agents.**",'),
                         encoding="utf-8")
    assert unplaced_modules(tmp_path)[-2:] == [
        "`tunnelgym.cli.** -> agents.**`: missing from the ignore rules of the layers contract",
        "`tunnelgym.works -> agents.**`: an ignore rule of the layers contract beyond the command line's",
    ]


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)


def test_solver_imports_no_gym_or_torch():
    """At run time (third-party packages and importlib included, which import-linter does not read)."""
    code = (f"import sys, {', '.join(SOLVER_MODULES)}; "
            "bad = [m for m in ('gymnasium', 'torch', 'stable_baselines3', 'tunnelgym', 'agents') "
            "if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)")
    out = _run(code)
    assert out.returncode == 0, out.stdout + out.stderr


def test_physics_imports_no_sweeps():
    """At run time: importing the physics loads no module of the sweeps."""
    code = (f"import sys, {', '.join(PHYSICS_MODULES)}; "
            "bad = sorted(m for m in sys.modules if m.startswith('solver.sweeps')); "
            "print(bad); sys.exit(1 if bad else 0)")
    out = _run(code)
    assert out.returncode == 0, out.stdout + out.stderr


# ----------------------------------------------------------------------------- import cycles
def import_cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    """Every import cycle of ``graph`` as the modules on it, shortest for each import that closes
    one, each once (rotated to start at its smallest module), sorted: ``[["pkg.a", "pkg.b"]]`` for
    ``pkg.a -> pkg.b -> pkg.a``. An import ``a -> b`` closes a cycle when ``b`` imports ``a``, directly
    or through others; a module's import of its own package counts like any other."""
    found = set()
    for importer in graph.modules:
        for imported in graph.find_modules_directly_imported_by(importer):
            if imported == importer or not graph.chain_exists(imported, importer):
                continue
            cycle = [importer, *graph.find_shortest_chain(imported, importer)[:-1]]
            k = cycle.index(min(cycle))
            found.add(tuple(cycle[k:] + cycle[:k]))
    return [list(c) for c in sorted(found)]


def _cycles_text(cycles: list[list[str]]) -> str:
    return "\n".join(" -> ".join([*c, c[0]]) for c in cycles)


def test_no_import_cycles():
    """No module of solver, tunnelgym or agents imports itself through others, whatever the position
    of the imports (module level, in a function, under ``if TYPE_CHECKING:``)."""
    cycles = import_cycles(grimp.build_graph(*PACKAGES, cache_dir=None))
    assert cycles == [], "import cycles (break each by moving the shared piece down, not by a lazy " \
                         "import):\n" + _cycles_text(cycles)


def test_a_cycle_is_found_even_through_a_lazy_import(tmp_path, monkeypatch):
    """A tiny package with the cycle a -> b -> a (a's import of b inside a function) and c -> b,
    which closes none; the check finds the one cycle and names its modules."""
    pkg = tmp_path / "cyclepkg_layering"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f():\n    from . import b\n\n    return b\n")
    (pkg / "b.py").write_text("from . import a\n")
    (pkg / "c.py").write_text("from .b import a\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    cycles = import_cycles(grimp.build_graph(pkg.name, cache_dir=None))
    assert cycles == [["cyclepkg_layering.a", "cyclepkg_layering.b"]]
    assert _cycles_text(cycles) == "cyclepkg_layering.a -> cyclepkg_layering.b -> cyclepkg_layering.a"
    (pkg / "a.py").write_text("")  # the cycle broken: none left
    assert import_cycles(grimp.build_graph(pkg.name, cache_dir=None)) == []
