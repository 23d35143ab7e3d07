# Two commands on a fresh machine: `make run` (the whole job) and `make test` (lint + tests).
# Both create .venv in the repo root and install the project into it (editable) when needed.
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed-stamp
RUN_DIR ?= runs/default
N       ?= 500

.PHONY: setup test run lint check-install clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || python3 -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

test: lint
	$(BIN)/pytest -q

run: $(STAMP)
	test -f data/models/gap_acceptance.skops || $(BIN)/bmpc train-ped
	$(BIN)/bmpc simulate --n $(N) --out $(RUN_DIR) --resume
	$(BIN)/bmpc report $(RUN_DIR)

check-install: $(STAMP)
	bash .ci/check-install

clean:
	rm -rf $(VENV) build *.egg-info
