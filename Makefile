# Two commands do everything on a fresh clone: `make mission` and `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv mission paper sim test lint bench figures compose-up clean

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

## pytest-xdist workers: the integration tests wait on the processes they spawn part of the
## time, so on two cores three workers keep them busy (two left them 82 % busy: user + sys
## over wall of `make test`); the tests hold whatever the load
TEST_WORKERS ?= 3
test: lint
	$(VENV)/bin/pytest -n $(TEST_WORKERS)

bench: $(STAMP)
	$(PY) -m bench.ocp
	$(PY) -m bench.mission

## `docker compose up` for real, under podman in a namespace of its own (this machine has no
## Docker engine): ../shared/tools/compose/compose-up.  Not part of `make test`.
COMPOSE_UP ?= ../shared/tools/compose/compose-up
compose-up:
	@test -f $(COMPOSE_UP) || { echo "make compose-up: no $(COMPOSE_UP) here (run docker compose up --exit-code-from logger)"; exit 2; }
	bash $(COMPOSE_UP)

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache
