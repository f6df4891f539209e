# ivy_async: every target makes its own virtual environment (.venv) when it is missing.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
# The pinned toolchain (linters, type checker, test, build and docs tools): every install below
# uses it, and CI runs these targets, so both get the same releases. Each stamp is keyed on
# pyproject.toml and the constraints together: changing either reinstalls.
CONSTRAINTS := constraints.txt
PIP_INSTALL := $(PY) -m pip install --quiet -c $(CONSTRAINTS)
SETUP_KEY := $(shell cat pyproject.toml $(CONSTRAINTS) | cksum | cut -d' ' -f1)
STAMP := $(VENV)/.installed-$(SETUP_KEY)

.PHONY: demo test test-long test-wheel lint bench soak docs clean

# The virtual environment, made fast: without pip's bundled copy (ensurepip installs and
# byte-compiles pip and setuptools, about 10 s), then pip put in by the system's pip when it
# can (`pip --python`, pip >= 22.3), else by ensurepip after all.
define make_venv
	@test -x $(PY) || $(PYTHON) -m venv --without-pip $(VENV)
	@$(PY) -m pip --version >/dev/null 2>&1 || \
	  $(PYTHON) -m pip --python $(PY) install --quiet --no-compile pip >/dev/null 2>&1 || \
	  $(PY) -m ensurepip --upgrade --default-pip >/dev/null
endef

$(STAMP): pyproject.toml $(CONSTRAINTS)
	$(make_venv)
	$(PIP_INSTALL) --upgrade pip
	$(PIP_INSTALL) -e '.[dev]'
	@rm -f $(VENV)/.installed-*
	@touch $(STAMP)

# Each target below installs only the extras it needs, once per pyproject.toml (its stamp), and
# nothing when `make lint` has installed everything already: `make demo` from a fresh clone
# needs matplotlib and none of the toolchain. PIP_NO_COMPILE: byte-compiling every file of numpy
# and matplotlib at install time costs more than the demo; Python compiles what it imports.
# The demo draws its timeline with matplotlib (the live view, `--live`, needs the live extra).
DEMO_STAMP := $(VENV)/.demo-$(SETUP_KEY)

$(DEMO_STAMP): pyproject.toml $(CONSTRAINTS)
	$(make_venv)
	@test -f $(STAMP) || PIP_NO_COMPILE=1 $(PIP_INSTALL) -e '.[plot]'
	@rm -f $(VENV)/.demo-*
	@touch $(DEMO_STAMP)

demo: $(DEMO_STAMP)
	$(PY) -m ivy_async demo

# The functional suite needs the test tools and the extras its tests use (plot, live, nt,
# robotpy), not the linters.
TEST_STAMP := $(VENV)/.test-$(SETUP_KEY)

$(TEST_STAMP): pyproject.toml $(CONSTRAINTS)
	$(make_venv)
	@test -f $(STAMP) || PIP_NO_COMPILE=1 $(PIP_INSTALL) -e '.[test,plot,live,nt,robotpy]'
	@rm -f $(VENV)/.test-*
	@touch $(TEST_STAMP)

# The whole functional suite, on asyncio and trio, on both cores (pytest-xdist), with the
# coverage gate; the stateful suite at 100 general and 50 suspension scenarios per backend.
# The long runs (the soak, and the stateful suite at CI's size) are `make test-long`.
STATEFUL_EXAMPLES ?= 100

test: $(TEST_STAMP)
	IVY_STATEFUL_EXAMPLES=$(STATEFUL_EXAMPLES) $(PY) -m pytest -n 2 -m "not long" \
	  --cov=ivy_async --cov-report=term-missing --cov-fail-under=95 -p no:cacheprovider

# The long runs: the soak (25,000 ticks of churn per backend), the stateful suite at the size
# CI has always run it (2,000 general and 1,000 suspension scenarios per backend), and the real
# Ctrl+C runs at ten tries each (busy and forgotten-await bodies, asyncio, trio, the sync bridge).
LONG_STATEFUL_EXAMPLES ?= 2000

test-long: $(TEST_STAMP)
	IVY_STATEFUL_EXAMPLES=$(LONG_STATEFUL_EXAMPLES) $(PY) -m pytest -n 2 -p no:cacheprovider \
	  tests/test_soak.py tests/test_stateful.py
	$(PY) -m pytest -n 2 -p no:cacheprovider -m long tests/test_sigint.py

# The package as a user gets it. A copy of the checkout's files (as a fresh clone has them: no
# build leftovers) is built with `python -m build`: the sdist, and from the sdist the wheel
# (pinned setuptools, no download). The wheel goes into a fresh venv with the extras the suite
# uses; then the copy's ivy_async/ is deleted and the functional suite runs from the copy against
# the installed package, so a module or a data file missing from the wheel fails here. No
# coverage gate (`make test` has it).
WHEEL_DIR := build/wheel
WHEEL_PY := $(WHEEL_DIR)/venv/bin/python

test-wheel:
	$(make_venv)
	$(PIP_INSTALL) build setuptools
	rm -rf $(WHEEL_DIR) && mkdir -p $(WHEEL_DIR)/clone
	git ls-files -z --cached --others --exclude-standard | xargs -0 cp --parents -t $(WHEEL_DIR)/clone
	$(PY) -m build --no-isolation --outdir $(WHEEL_DIR)/dist $(WHEEL_DIR)/clone \
	  >$(WHEEL_DIR)/build.log 2>&1 || { cat $(WHEEL_DIR)/build.log; exit 1; }
	@ls $(WHEEL_DIR)/dist
	$(PYTHON) -m venv --without-pip $(WHEEL_DIR)/venv
	PIP_NO_COMPILE=1 $(PY) -m pip --python $(WHEEL_PY) install --quiet -c $(CONSTRAINTS) \
	  "$$(ls $(WHEEL_DIR)/dist/*.whl)[test,plot,live,nt,robotpy]"
	rm -rf $(WHEEL_DIR)/clone/ivy_async $(WHEEL_DIR)/clone/*.egg-info
	cd $(WHEEL_DIR)/clone && IVY_TEST_INSTALLED=1 IVY_STATEFUL_EXAMPLES=$(STATEFUL_EXAMPLES) \
	  $(CURDIR)/$(WHEEL_PY) -m pytest -n 2 -m "not long" -p no:cacheprovider

lint: $(STAMP)
	$(PY) -m ruff check ivy_async tests benchmarks
	$(PY) -m ruff format --check ivy_async tests benchmarks
	$(PY) -m mypy
	$(VENV)/bin/lint-imports

# The long soak (benchmarks/soak.py: 1,000,000 ticks of churn on asyncio, 200,000 on trio; memory,
# tasks and tables must stay flat) and the stateful suite: 10,000 general and 5,000 suspension
# scenarios per backend.
soak: $(STAMP)
	$(PY) -m benchmarks.soak --ticks 1000000 --backend asyncio
	$(PY) -m benchmarks.soak --ticks 200000 --backend trio
	IVY_STATEFUL_EXAMPLES=10000 IVY_STATEFUL_TIMEOUT=3000 $(PY) -m pytest -q -p no:cacheprovider tests/test_stateful.py

bench: $(STAMP)
	$(PIP_INSTALL) -e '.[dev,bench]'
	$(PY) -m benchmarks

DOCS_STAMP := $(VENV)/.docs-$(SETUP_KEY)

$(DOCS_STAMP): $(STAMP)
	$(PIP_INSTALL) -e '.[dev,docs]'
	@rm -f $(VENV)/.docs-*
	@touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)
	NO_MKDOCS_2_WARNING=1 $(PY) -m mkdocs build --strict

clean:
	rm -rf $(VENV) .coverage .pytest_cache .mypy_cache .ruff_cache build dist site *.egg-info
