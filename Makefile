# Two commands do everything on a fresh machine:
#   make test      create .venv (Python >= 3.12), install the package, lint (ruff, import-linter, mypy), run pytest
#   make validate  the main job: the validation suite and its report under results/validation
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
SRC := dlsm_plugin coupling tests benchmarks examples
export NUMBA_THREADING_LAYER ?= omp
export PYVISTA_OFF_SCREEN ?= true

.PHONY: test test-fast lint validate validate-quick bench env clean

$(STAMP): pyproject.toml
	@test -x $(PY) || $$(.ci/find-python) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[all]'
	@touch $(STAMP)

env: $(STAMP)

test: $(STAMP) lint
	$(PY) -m pytest -q

# the suite without the tests marked slow (over ~5 s each)
test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

# style and structure: ruff (lint and format), the layer contracts (import-linter), types (mypy)
lint: $(STAMP)
	$(VENV)/bin/ruff check $(SRC)
	$(VENV)/bin/ruff format --check $(SRC)
	$(VENV)/bin/lint-imports
	$(VENV)/bin/mypy

validate: $(STAMP)
	$(VENV)/bin/dlsm validate --out results/validation

validate-quick: $(STAMP)
	$(VENV)/bin/dlsm validate --quick --out results/validation-quick

bench: $(STAMP)
	$(VENV)/bin/dlsm bench --particles 1000000 --json

clean:
	rm -rf $(VENV) results runs .pytest_cache
