# Two commands do everything on a fresh machine:
#   make test      create .venv (Python >= 3.12), install the package, lint (ruff check), run pytest
#   make validate  the main job: the validation suite and its report under results/validation
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export NUMBA_THREADING_LAYER ?= omp
export PYVISTA_OFF_SCREEN ?= true

.PHONY: test validate validate-quick bench env clean

$(STAMP): pyproject.toml
	@test -x $(PY) || $$(.ci/find-python) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[all]'
	@touch $(STAMP)

env: $(STAMP)

test: $(STAMP)
	$(VENV)/bin/ruff check dlsm_plugin coupling tests benchmarks examples
	$(PY) -m pytest -q

validate: $(STAMP)
	$(VENV)/bin/dlsm validate --out results/validation

validate-quick: $(STAMP)
	$(VENV)/bin/dlsm validate --quick --out results/validation-quick

bench: $(STAMP)
	$(VENV)/bin/dlsm bench --particles 1000000 --json

clean:
	rm -rf $(VENV) results runs .pytest_cache
