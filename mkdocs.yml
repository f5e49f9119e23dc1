# The documentation site: `make docs` builds it with --strict into site/ (pages in docs/; the
# scenario fields and the CLI reference are generated, the notebooks read from notebooks/).
site_name: tunnelgym
site_description: >-
  Coupled vehicle-track-tunnel dynamics under shield-tunnel settlement, and Gymnasium
  maintenance environments
docs_dir: docs
site_dir: site
use_directory_urls: false  # the site opens from the file system (site/index.html) as well as served
exclude_docs: |
  *.py
nav:
  - Home: index.md
  - Getting started: getting_started.md
  - The model: model.md
  - The environment:
      - environment.md
      - Scenario fields: scenario_fields.md
      - Surveys and works history: survey.md
  - Agents and training: agents.md
  - Calibration:
      - calibration.md
      - Settlement calibration: settlement_calibration.md
  - Notebooks:
      - Solver tour: notebooks/solver_tour.ipynb
      - Thresholds and surfaces: notebooks/thresholds_and_surfaces.ipynb
      - Environment tour: notebooks/environment_tour.ipynb
      - Training PPO: notebooks/training_ppo.ipynb
      - What-if plan: notebooks/whatif_plan.ipynb
  - Results: results.md
  - Command line: cli.md
  - Testing: testing.md
  - Speed: speed.md
  - API reference:
      - solver: api/solver.md
      - tunnelgym: api/tunnelgym.md
      - agents: api/agents.md
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    scheme: default
hooks:
  - docs/hooks.py
plugins:
  - search
  - mkdocs-jupyter:
      include: ["*.ipynb"]
      execute: false
      include_source: false
      cache: false
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            # the docstrings are plain prose with reST-style ``code`` and :func: roles, not a
            # Google / NumPy section layout: rendered as written, no section parsing
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
            heading_level: 2
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
