# abts — the commands a user types.  `make train` and `make test` work on a fresh
# clone: they create .venv and install the pinned dependencies first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
NET ?= sumo_nets/intersection.net.xml
ARGS ?=
# pytest-xdist workers for `make test`: one per CPU by default (`make test WORKERS=0` runs in one process).
WORKERS ?= auto

.PHONY: install train train-full test test-fast lint format bench nets check-nets results clean

install: $(STAMP)

$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# torch first, pinned: the CPU build the registry serves (an unpinned one is a CUDA download)
	$(BIN)/pip install --quiet -r requirements.lock
	$(BIN)/pip install --quiet --no-deps -e .
	touch $(STAMP)

# `make train`: the shipped recipe on smaller networks (preset residual-fast, minutes); `make train-full`: the
# shipped recipe itself (preset residual, the networks of the paper's size). ARGS come last, so they override.
train: $(STAMP)
	$(BIN)/abts-train --net $(NET) --preset residual-fast $(ARGS)

train-full: $(STAMP)
	$(BIN)/abts-train --net $(NET) $(ARGS)

test: $(STAMP)
	$(BIN)/python -m pytest -q -n $(WORKERS) --dist worksteal $(ARGS)

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -n $(WORKERS) --dist worksteal -m "not slow" $(ARGS)

# ruff (pyproject.toml [tool.ruff]): lint and the formatter's check; `make format` rewrites in place.
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

nets: $(STAMP)
	$(BIN)/python tools/make_nets.py

check-nets: $(STAMP)
	$(BIN)/python tools/make_nets.py --check

bench: $(STAMP)
	$(BIN)/python tools/bench.py $(ARGS)

# Trains every scenario × preset × seed, evaluates, and (--publish) ships policies/ and writes docs/results.md.
results: $(STAMP)
	$(BIN)/python tools/results.py --publish $(ARGS)

clean:
	rm -rf $(VENV) .pytest_cache
