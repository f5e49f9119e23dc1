"""Every notebook in notebooks/ runs top to bottom in a real Jupyter kernel (nbclient, ipykernel).

The kernel is ipykernel's ``python3`` started by this interpreter (checked: it runs in this
interpreter's ``sys.prefix``, the project's .venv), with matplotlib on Agg and the sweep cache
and the notebooks' output folder in a tmp dir; ``notebooks/execute.py`` provides the runner.
Each notebook ends with a cell asserting what it computed. The notebooks are kept with their
outputs (``.venv/bin/python notebooks/execute.py`` writes them): a second test checks that the
saved copies were executed in full, without errors.
"""

from __future__ import annotations

import importlib.util
import pathlib
import sys

import pytest

NB_DIR = pathlib.Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NB_DIR.glob("*.ipynb"))
EXPECTED = {"solver_tour.ipynb", "thresholds_and_surfaces.ipynb", "environment_tour.ipynb",
            "training_ppo.ipynb", "whatif_plan.ipynb"}
NOTEBOOK_TIMEOUT_S = 240   # each notebook is meant to run in under 2 minutes on 2 cores
CELL_TIMEOUT_S = 180
CHECKS_PASSED = "all checks passed"
MAX_SAVED_KIB = 400


def _runner():
    spec = importlib.util.spec_from_file_location("tunnelgym_notebooks_execute", NB_DIR / "execute.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _stream_text(cell) -> str:
    return "".join(o.get("text", "") for o in cell.get("outputs", []) if o.get("output_type") == "stream")


def test_the_notebooks_are_there():
    assert {p.name for p in NOTEBOOKS} == EXPECTED


#: the notebooks whose run takes over ~20 s on 2 cores: their kernel runs are in ``make test-slow``
#: (the default suite still checks that their saved copies ran in full, below)
LONG = {"solver_tour.ipynb", "thresholds_and_surfaces.ipynb", "training_ppo.ipynb"}


@pytest.mark.timeout(NOTEBOOK_TIMEOUT_S)
@pytest.mark.parametrize("path", [pytest.param(p, marks=pytest.mark.slow) if p.name in LONG else p
                                  for p in NOTEBOOKS], ids=lambda p: p.stem)
def test_notebook_runs_in_a_kernel(path, monkeypatch, tmp_path, record_property):
    monkeypatch.setenv("TUNNELGYM_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("TUNNELGYM_NOTEBOOK_OUT", str(tmp_path / "out"))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb, seconds, kernel = _runner().execute_notebook(path, timeout_s=CELL_TIMEOUT_S)
    record_property("seconds", round(seconds, 1))
    assert kernel["prefix"] == sys.prefix, (
        f"the kernel ran {kernel['executable']!r} in {kernel['prefix']!r}, not this interpreter's "
        f"prefix {sys.prefix!r}: a user-level 'python3' kernelspec shadows ipykernel's")
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and CHECKS_PASSED in _stream_text(code[-1])


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_saved_notebook_has_its_outputs(path):
    import nbformat

    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    counts = [c.execution_count for c in code]
    assert counts == list(range(1, len(code) + 1)), (
        f"{path.name} is not saved fully executed in order (execution counts {counts}): "
        f"run .venv/bin/python notebooks/execute.py {path.relative_to(NB_DIR.parent)}")
    errors = [o for c in code for o in c.outputs if o.output_type == "error"]
    assert not errors
    assert CHECKS_PASSED in _stream_text(code[-1])
    assert any("image/png" in o.get("data", {}) for c in code for o in c.outputs), "no figure saved"
    assert path.stat().st_size < MAX_SAVED_KIB * 1024
