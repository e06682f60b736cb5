# Two entry points for people (README Quickstart): `make demo` and `make test`.
# Both create .venv on first use and install the project into it (editable,
# all extras), so a fresh machine needs only Python 3.11+, pip and make.

PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint typecheck paper bench clean

$(STAMP): pyproject.toml setup.py
	$(PYTHON) -c 'import sys; sys.exit("neurotrack needs Python 3.11+, found " + sys.version.split()[0]) if sys.version_info < (3, 11) else None'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[plot,test]'
	# MAVProxy is a third-party mission client for one interoperability test;
	# --no-deps because its GUI dependencies are not needed headless.
	$(BIN)/python -m pip install --quiet --no-deps 'mavproxy==1.8.75'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/neurotrack demo

test: $(STAMP)
	$(BIN)/python -m pytest
	$(BIN)/ruff check .
	$(BIN)/mypy

lint: $(STAMP)
	$(BIN)/ruff check .

typecheck: $(STAMP)
	$(BIN)/mypy

paper: $(STAMP)
	$(BIN)/neurotrack paper --json docs/paper_metrics.json

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache
