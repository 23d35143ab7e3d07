# Two commands on a fresh machine: `make run` (the whole job) and `make test` (lint + tests).
# Both create .venv in the repo root and install the project into it (editable) when needed.
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed-stamp
RUN_DIR ?= runs/default
N       ?= 500

.PHONY: setup test test-slow test-long run lint docs check-install clean

# constraints.txt: the exact versions the README's figures were made with (pip freeze of that .venv).
$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || python3 -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -c constraints.txt -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# The quick suite (lint + every test but the long end-to-end ones); CI runs both.
test: lint
	$(BIN)/pytest -q -n 2 --dist loadfile --durations=10 -m "not slow"

# The long end-to-end tests (marked slow: whole runs through Dask, kills, sweeps, retraining).
test-slow: $(STAMP)
	$(BIN)/pytest -q -n 2 --dist loadfile --durations=10 -m slow

# The property tests with the long hypothesis profile (>= 10,000 examples per property).
test-long: $(STAMP)
	BMPC_HYPOTHESIS=long $(BIN)/pytest -q tests/test_control_properties.py --timeout=1800

run: $(STAMP)
	test -f data/models/gap_acceptance.skops || $(BIN)/bmpc train-ped
	$(BIN)/bmpc simulate --n $(N) --out $(RUN_DIR) --resume
	$(BIN)/bmpc report $(RUN_DIR)

# The documentation site (docs/ and the docstrings) into site/; --strict: any warning fails the build.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet

check-install: $(STAMP)
	bash .ci/check-install

clean:
	rm -rf $(VENV) build site *.egg-info
