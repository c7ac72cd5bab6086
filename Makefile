# The two commands of the README: `make demo` (the main job end to end) and `make test`.
# Both create the local virtual environment when absent and (re)install the project from
# pyproject.toml, so a fresh clone needs nothing but Python 3.11+.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= out

.PHONY: demo test lint typecheck unit realstack bench clean venv

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# Reinstall whenever pyproject.toml changes (the stamp is older than it).
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/sitl-bridge demo --out $(OUT)

lint: $(STAMP)
	$(BIN)/ruff check mavquad sitl_bridge tests benchmarks

typecheck: $(STAMP)
	$(BIN)/mypy mavquad

unit: $(STAMP)
	$(BIN)/python -m pytest -m "not realstack"

# the real PX4 / ArduPilot SITL flights (#13): about 15 min, one stack at a time
realstack: $(STAMP)
	$(BIN)/python -m pytest -m realstack

test: lint typecheck unit

bench: $(STAMP)
	$(BIN)/python benchmarks/spread.py

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache .hypothesis
