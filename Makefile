# sgcli: `make demo` runs the pipeline on the embedded synthetic default, `make test` runs the tests.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
SGCLI := $(BIN)/sgcli
DEMO_DIR ?= demo
STAMP := $(VENV)/.installed

.PHONY: install test lint demo clean

install: $(STAMP)

# Re-install when the project's dependencies change.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check sgcli tests benchmarks
	$(BIN)/ruff format --check sgcli tests benchmarks

demo: $(STAMP)
	$(SGCLI) synth $(DEMO_DIR)/graspnet --scenes 8 --frames 4 --classes 8 --seed 0
	$(SGCLI) data info graspnet --root $(DEMO_DIR)/graspnet
	$(SGCLI) data episodes graspnet --root $(DEMO_DIR)/graspnet --split 10i --fold 0 --shots 1 -n 5 --seed 0

clean:
	rm -rf $(DEMO_DIR) .pytest_cache
