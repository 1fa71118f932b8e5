# The two commands of the README: `make run` and `make test`.
# Both create .venv from environment.txt when it is missing (Python 3.11).
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
CORES ?= all
SNAKEMAKE_ARGS ?=
# test files run in parallel worker processes, one file per worker (its module fixtures, such as
# a tiny workflow run, are built once); PYTEST_ARGS= runs them in this process, one by one
PYTEST_ARGS ?= -n auto --dist loadfile

.PHONY: run test lint format venv clean-results bench

venv: $(VENV)/.installed

$(VENV)/.installed: environment.txt pyproject.toml
	@test -n "$(PYTHON)" || { echo "error: no python3.11 found (set PYTHON=...)"; exit 1; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r environment.txt
	$(BIN)/python -m pip install --quiet --no-deps -e .
	touch $@

run: venv
	$(BIN)/snakemake --cores $(CORES) $(SNAKEMAKE_ARGS)

lint: venv
	$(BIN)/ruff check src tests workflow/scripts bench
	$(BIN)/ruff format --check src tests workflow/scripts bench
	$(BIN)/snakefmt --check workflow

format: venv
	$(BIN)/ruff check --fix src tests workflow/scripts bench
	$(BIN)/ruff format src tests workflow/scripts bench
	$(BIN)/snakefmt workflow

test: venv lint
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)

bench: venv
	$(BIN)/python bench/bench_seqslam.py
	$(BIN)/python bench/bench_matching.py --quick

clean-results:
	rm -rf results/tables results/matches results/evaluation results/baselines results/figures results/logs results/benchmarks
