# ivy_async: every target makes its own virtual environment (.venv) when it is missing.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)

.PHONY: demo test lint bench soak docs clean

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	@rm -f $(VENV)/.installed-*
	@touch $(STAMP)

# The demo draws its timeline with matplotlib and has a live view in rich: the plot and live extras.
DEMO_STAMP := $(VENV)/.demo-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)

$(DEMO_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e '.[plot,live]'
	@rm -f $(VENV)/.demo-*
	@touch $(DEMO_STAMP)

demo: $(DEMO_STAMP)
	$(PY) -m ivy_async demo

test: $(STAMP)
	$(PY) -m pytest --cov=ivy_async --cov-report=term-missing --cov-fail-under=95 -p no:cacheprovider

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
	$(PY) -m pip install --quiet -e '.[dev,bench]'
	$(PY) -m benchmarks

DOCS_STAMP := $(VENV)/.docs-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)

$(DOCS_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e '.[dev,docs]'
	@rm -f $(VENV)/.docs-*
	@touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)
	NO_MKDOCS_2_WARNING=1 $(PY) -m mkdocs build --strict

clean:
	rm -rf $(VENV) .coverage .pytest_cache .mypy_cache .ruff_cache build dist site *.egg-info
