"""MkDocs hooks of the documentation site (``hooks:`` in mkdocs.yml).

The notebooks stay in ``notebooks/``: :func:`on_files` adds each ``notebooks/*.ipynb`` to the
site's files as ``notebooks/NAME.ipynb`` read from its place in the repository (no copy under
``docs/``), before mkdocs-jupyter (which runs after this hook) turns them into pages, rendered
as saved with their outputs and never executed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mkdocs.plugins import event_priority
from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parent.parent


@event_priority(100)  # before mkdocs-jupyter's on_files (priority 0), which wraps the notebooks
def on_files(files: Files, config: Any) -> Files:
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        files.append(File(f"notebooks/{nb.name}", src_dir=str(ROOT), dest_dir=config["site_dir"],
                          use_directory_urls=config["use_directory_urls"]))
    return files
