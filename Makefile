# logogeo: `make demo` runs the main job on the embedded default, `make test` runs the tests,
# `make lint` checks the style (ruff) and the import layering (import-linter).
# Each sets everything up on a fresh machine (see scripts/setup.sh) and are idempotent.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.logogeo-installed
export MUJOCO_GL ?= egl
export PYTHONHASHSEED ?= 0

.PHONY: setup demo test test-fast lint bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/setup.sh
	VENV=$(VENV) bash scripts/setup.sh
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/logogeo demo

test: $(STAMP)
	$(PY) -m pytest -q -n 2 --dist loadfile

test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/lint-imports

bench: $(STAMP)
	$(PY) bench/geometry.py
	$(PY) bench/sim.py
	$(PY) bench/localizers.py

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis .ruff_cache .import_linter_cache .grimp_cache build *.egg-info
