# Two commands do all the set-up on a fresh machine:
#   make demo   runs the paper's experiments and writes figures + metrics to results/
#   make test   runs the whole test suite
# Each creates the virtual environment (and installs system packages) when missing.
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
STAMP   = $(VENV)/.installed

.PHONY: demo test test-fast bench lint docs cf2 clean

$(STAMP): pyproject.toml scripts/setup-system.sh
	@echo "set-up: Debian packages, then .venv with pip (its progress below; a few minutes)"
	sh scripts/setup-system.sh
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --progress-bar on --upgrade pip
	$(PY) -m pip install --progress-bar on -e ".[all,dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m psta.cli demo --out results

# two workers; tests that share one expensive build (xdist_group) run on one worker, the
# rest one test at a time to whichever worker is free, the slow ones first (tests/conftest.py)
PYTEST = $(PY) -m pytest -n 2 --dist loadgroup --timeout 900

test: $(STAMP)
	$(PY) -m ruff check src tests benchmarks
	$(PYTEST)

# the edit loop: every test but those marked slow (benchmark smoke runs, Dask, long flights)
test-fast: $(STAMP)
	$(PY) -m ruff check src tests benchmarks
	$(PYTEST) -m "not slow"

bench: $(STAMP)
	$(PY) benchmarks/laws.py

# the documentation site into site/ (git-ignored), warnings as errors
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict

# psta's out-of-tree Crazyflie app into cf2.bin, against the vendored firmware
# (docs/firmware/crazyflie.md); about 70 s on an idle 2-core machine
cf2: $(STAMP)
	$(PY) -m psta.crazyflie.oot --build results/crazyflie-app

lint: $(STAMP)
	$(PY) -m ruff check src tests benchmarks

clean:
	rm -rf $(VENV) results site
