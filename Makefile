# Set-up on a fresh machine: `make demo` runs the main job, `make test` runs the tests.
# Each creates .venv and installs what it needs (CPU torch from the pinned wheel).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-slow bench clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e ".[dev,rl]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/tunnelgym simulate --speed 100 --wavelength 40 --depth 0.15 --irregularity german-low --seed 1 --plot outputs/demo.png

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_solver.py
	$(BIN)/python benchmarks/bench_fast.py
	$(BIN)/python benchmarks/bench_thresholds.py
	$(BIN)/python benchmarks/bench_rail_operator.py
	$(BIN)/python benchmarks/bench_env.py

clean:
	rm -rf $(VENV) outputs .pytest_cache
