# Set-up on a fresh machine: `make demo` runs the main job, `make test` runs the linter (ruff) and the tests.
# Each creates .venv and installs what it needs (CPU torch from the pinned wheel).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-slow bench docs clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e ".[dev,rl]"
	touch $(STAMP)

# The whole pipeline in a few minutes on 2 cores, everything written under $(DEMO):
# the published case, a fast threshold table, the benchmark of the heuristics (and of any policy
# shipped for the id) on the small env, and a what-if plan. Sweep results are cached
# ($TUNNELGYM_CACHE_DIR or ~/.cache/tunnelgym): a second run is faster.
# `make demo DEMO_EPISODES=100` benchmarks on more episodes.
DEMO := outputs/demo
DEMO_EPISODES ?= 40

demo: $(STAMP)
	@mkdir -p $(DEMO)/published $(DEMO)/thresholds
	@echo "== 1/4 published case: 100 km/h over a 40 m, 150 mm trough, german-low irregularity, seed 1"
	$(BIN)/tunnelgym simulate --speed 100 --wavelength 40 --depth 0.15 --irregularity german-low --seed 1 \
		--plot $(DEMO)/published/histories.png > $(DEMO)/published/indices.txt && cat $(DEMO)/published/indices.txt
	$(BIN)/tunnelgym simulate --speed 100 --wavelength 40 --depth 0.15 --irregularity german-low --seed 1 \
		--json > $(DEMO)/published/indices.json
	@echo "== 2/4 threshold table, fast mode: 80 and 110 km/h, wavelengths 10-80 m"
	$(BIN)/tunnelgym thresholds --mode fast --speeds 80,110 --wavelengths 10,20,30,40,50,60,70,80 --no-progress \
		--csv $(DEMO)/thresholds/thresholds.csv --plot $(DEMO)/thresholds/thresholds.png \
		> $(DEMO)/thresholds/thresholds.txt && cat $(DEMO)/thresholds/thresholds.txt
	@echo "== 3/4 benchmark on tunnelgym/TunnelMaintenanceSmall-v1: $(DEMO_EPISODES) episodes of 120 months, reset seeds from 1000"
	$(BIN)/tunnelgym bench --env tunnelgym/TunnelMaintenanceSmall-v1 --episodes $(DEMO_EPISODES) --seed 1000 \
		--out $(DEMO)/bench
	@echo "== 4/4 what-if plan tunnelgym/plans/example.yaml, seed 0"
	$(BIN)/tunnelgym whatif --plan tunnelgym/plans/example.yaml --seed 0 --out $(DEMO)/whatif
	@echo ""
	@echo "Demo written to $(DEMO)/:"
	@echo "  published/   histories.png (time histories), indices.txt (table with limits), indices.json (SI units)"
	@echo "  thresholds/  thresholds.txt (comfort and safety tables), thresholds.csv, thresholds.png"
	@echo "  bench/       bench.md (the table), bench.csv, bench.json, bench.png"
	@echo "  whatif/      months.csv, sections.csv, summary.json, settlement.png, indices.png, cost.png"

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_solver.py
	$(BIN)/python benchmarks/bench_fast.py
	$(BIN)/python benchmarks/bench_thresholds.py
	$(BIN)/python benchmarks/bench_rail_operator.py
	$(BIN)/python benchmarks/bench_env.py
	$(BIN)/python benchmarks/bench_agents.py
	$(BIN)/python benchmarks/bench_calibration.py

# The documentation site (mkdocs.yml, pages in docs/) built into site/ with --strict: a broken link,
# a docstring mkdocstrings cannot render or a missing page fails the build. The generated pages are
# written first (the scenario fields from tunnelgym/scenarios/default.yaml, the CLI reference from
# the parsers); the notebooks are rendered from notebooks/ as saved (docs/hooks.py), never executed.
# Open site/index.html, or serve it with `$(BIN)/mkdocs serve`.
docs: $(STAMP)
	$(BIN)/python -m tunnelgym.scenario_docs --out docs/scenario_fields.md
	$(BIN)/python -m tunnelgym.cli.reference --write docs/cli.md
	$(BIN)/mkdocs build --strict --site-dir site

clean:
	rm -rf $(VENV) outputs .pytest_cache site
