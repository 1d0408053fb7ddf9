# Two commands do everything on a fresh clone: `make mission` and `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv mission paper sim test lint bench figures clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet -e ".[dev]"
	touch $(STAMP)

## the paper's mission, every process on this machine
mission: $(STAMP)
	$(VENV)/bin/formation up $(ARGS)

## the paper's open-loop experiment (Table III) and the single-process closed loop
paper: $(STAMP)
	$(VENV)/bin/formation paper
	$(VENV)/bin/formation sim

## docs/figures: the paper mission with process noise, nominal overlaid (docs/results.md)
figures: $(STAMP)
	$(VENV)/bin/formation up --noise process --run figures-process --out runs --quiet
	$(VENV)/bin/formation up --noise none --run figures-nominal --out runs --quiet
	$(VENV)/bin/formation report runs/figures-process runs/figures-nominal --out docs/figures

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

test: lint
	$(VENV)/bin/pytest

bench: $(STAMP)
	$(PY) -m bench.ocp
	$(PY) -m bench.mission

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache
