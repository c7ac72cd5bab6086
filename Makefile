# The two commands of the README: `make demo` (the main job end to end) and `make test`.
# Both create the local virtual environment when absent and (re)install the project from
# pyproject.toml, so a fresh clone needs nothing but Python 3.11+.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= out

.PHONY: demo test test-under-load lint typecheck unit bench mutate clean venv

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

# Two runs: every test not marked `alone` on both cores (pytest-xdist), then the few whose
# outcome depends on this machine's timing, one at a time. Both always run; the target fails
# if either did. WORKERS=1 runs the first part in one process too.
WORKERS ?= 2
unit: $(STAMP)
	@rc=0; \
	$(BIN)/python -m pytest -n $(WORKERS) -m "not alone" --durations=10 || rc=$$?; \
	$(BIN)/python -m pytest -m alone --durations=5 || rc=$$?; \
	exit $$rc

test: lint typecheck unit

bench: $(STAMP)
	$(BIN)/python benchmarks/spread.py

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache .hypothesis
