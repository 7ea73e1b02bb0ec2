# Two commands on a fresh machine: `make demo` and `make test`. Both create .venv and install
# the pinned requirements (Python 3.11, bpy 5.0.1 from PyPI) on first use.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# The Khronos glTF validator (npm, pinned in tests/engine_checks.py) under .node/, for the engine
# export's glTF checks: installed before the tests so that they run, never skip (needs node and npm).
VALIDATOR := $(PY) tests/engine_checks.py install-validator

.PHONY: demo test test-fast test-lts lint docs stress bench bench-quick bench-numpy bench-build package test-matrix assets clean

$(STAMP): requirements.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m parallax_addon demo --out out/demo

test: $(STAMP)
	$(VALIDATOR)
	$(PY) -m pytest -q

# The manual (MkDocs, docs/ -> out/site/): --strict, so a broken link or reference fails the build.
# The CLI reference is generated from the argparse parsers (docs/hooks/cli_reference.py).
docs: $(STAMP)
	$(PY) -m mkdocs build --strict --quiet

# ruff: lint and format check (CI runs it first)
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy  # the bpy-free core: files and settings in pyproject.toml's [tool.mypy]

test-fast: $(STAMP)
	$(VALIDATOR)
	$(PY) -m pytest -q -m "not eevee and not slow"

# numerical stress: every method at extreme views, scales and maps (numpy, Cycles, EEVEE)
stress: $(STAMP)
	$(PY) -m parallax_addon stress --json out/stress/stress-$$(date +%Y%m%d-%H%M%S).json

bench: $(STAMP)
	$(PY) -m parallax_addon bench --out out/bench

bench-quick: $(STAMP)
	$(PY) -m parallax_addon bench --quick --out out/bench-quick

bench-numpy: $(STAMP)
	$(PY) -m parallax_addon bench --numpy --out out/bench

bench-build: $(STAMP)
	$(PY) -m parallax_addon bench-build

package: $(STAMP)
	$(PY) scripts/package.py

test-matrix: $(STAMP)
	bash scripts/test_matrix.sh

# The smoke subset on the 4.2 and 4.5 LTS lines (CI runs it after `make test`).
test-lts:
	BLENDERS="4.2.23 4.5.15" bash scripts/test_matrix.sh

assets: $(STAMP)
	$(PY) assets/generate_assets.py

clean:
	rm -rf out dist .pytest_cache
