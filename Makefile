# The two commands of the README: `make demo` (the main job end to end) and `make test`.
# Both create the local virtual environment when absent and (re)install the project from
# pyproject.toml, so a fresh clone needs nothing but Python 3.11+.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= out

.PHONY: demo test test-under-load lint typecheck unit realstack bench mutate clean venv

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# Reinstall whenever pyproject.toml changes (the stamp is older than it). With uv (installed
# into the venv from the package registry when it can be; INSTALLER=pip skips it) the install
# takes 7-60 s instead of 105-180 s, bytecode compiled as pip does; without it, pip as before.
INSTALLER ?= uv
$(STAMP): pyproject.toml | $(BIN)/python
	@if [ "$(INSTALLER)" = uv ] && $(BIN)/python -m pip install --quiet uv 2>/dev/null; then \
		echo "$(BIN)/uv pip install --compile-bytecode -e '.[test]'"; \
		$(BIN)/uv pip install --quiet --python $(BIN)/python --compile-bytecode -e '.[test]' \
		|| { echo "uv failed: $(BIN)/python -m pip install -e '.[test]'"; \
		     $(BIN)/python -m pip install --quiet -e '.[test]'; }; \
	else \
		echo "$(BIN)/python -m pip install -e '.[test]'"; \
		$(BIN)/python -m pip install --quiet -e '.[test]'; \
	fi
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/sitl-bridge demo --out $(OUT)

lint: $(STAMP)
	$(BIN)/ruff check mavquad sitl_bridge tests benchmarks tools examples

typecheck: $(STAMP)
	$(BIN)/mypy mavquad sitl_bridge

# Two runs: every test not marked `alone` on two xdist workers (worksteal hands the long tail
# to an idle worker; WORKERS=3 was 21 s faster on a quiet machine, 237 against 258 s, but under
# a two-core CPU load it failed timing tests that two workers pass), then the few whose outcome
# depends on this machine's timing, one at a time. Both always run; the target fails if either did. WORKERS=1 runs the
# first part in one process too. The second part holds a machine-wide lock (flock, when the
# machine has it): two `make unit` runs on one machine would otherwise share its timing and
# PX4 / ArduPilot SITL's fixed ports. Both share one directory
# (MAVQUAD_TEST_SHARED) where the designs the tests fly are computed once (tests/conftest.py).
# The tests start many Python processes: where PYTHONDONTWRITEBYTECODE is set (as on
# this machine) each would compile mavquad/ and sitl_bridge/ again (~0.06 s CPU each), so the
# run writes their bytecode (to __pycache__/, ignored by git).
WORKERS ?= 2
unit: $(STAMP)
	@rc=0; shared=$$(mktemp -d); export MAVQUAD_TEST_SHARED=$$shared; unset PYTHONDONTWRITEBYTECODE; \
	$(BIN)/python -m pytest -n $(WORKERS) --dist worksteal -m "not alone and not realstack and not realstack_quick" --durations=10 || rc=$$?; \
	alone=""; command -v flock >/dev/null && alone="flock $${TMPDIR:-/tmp}/mavquad-alone.lock"; \
	$$alone $(BIN)/python -m pytest -m "alone or realstack_quick" --durations=5 || rc=$$?; \
	rm -rf $$shared; exit $$rc

# the real PX4 / ArduPilot SITL flights (#13): 14-25 min, one stack at a time
realstack: $(STAMP)
	$(BIN)/python -m pytest -m realstack

# ruff and mypy run beside the parallel part of `make unit` (the cores wait on flights and
# process start-ups there), their output printed once it ends; the target fails if any did.
test: $(STAMP)
	@rc=0; checks=$$(mktemp); \
	{ $(MAKE) --no-print-directory lint typecheck >$$checks 2>&1; } & checks_pid=$$!; \
	$(MAKE) --no-print-directory unit || rc=$$?; \
	wait $$checks_pid || rc=$$?; \
	echo "== make lint typecheck (run beside the tests):"; cat $$checks; rm -f $$checks; exit $$rc

# `make test` while both cores are kept busy by two other processes (what a developer's
# machine running a SITL and a flight looks like): the suite must pass so too. The hogs are
# killed when the run ends, however it ends, and each stops by itself after HOG_S s anyway.
# LOADED=unit (or any target) runs that instead of `test`.
HOG_S ?= 3600
LOADED ?= test
export HOG := import sys, time; end = time.monotonic() + float(sys.argv[1]); exec("while time.monotonic() < end: pass")
test-under-load: $(STAMP)
	@set -e; hogs=""; \
	trap 'kill $$hogs 2>/dev/null || true' EXIT INT TERM; \
	for i in 1 2; do $(BIN)/python -c "$$HOG" $(HOG_S) & hogs="$$hogs $$!"; done; \
	echo "CPU load: 2 busy processes (pids$$hogs) for at most $(HOG_S) s"; \
	$(MAKE) --no-print-directory $(LOADED)

# Mutation testing of the pure core (not part of `make test` nor CI; configured in
# pyproject.toml [tool.mutmut]): a fresh run, then the survivors listed (README, Testing).
# `make mutate`: mutmut over the pure core, one module at a time, each against its fast tests
# ([tool.mutmut.per_module] in pyproject.toml); `make mutate MODULE=mavquad/charpoly.py`: one.
# Results and cache per module in mutants/<stem>/ (`rm -rf mutants` for a fresh count).
MUTATE_MODULES = mavquad/charpoly.py mavquad/kharitonov.py mavquad/retention.py \
	mavquad/certify.py mavquad/verdict.py mavquad/plant.py mavquad/spread.py mavquad/flown.py \
	mavquad/axisfit.py mavquad/flownid.py mavquad/identify.py mavquad/model.py \
	mavquad/airframe.py mavquad/response.py mavquad/stacks.py mavquad/_checks.py \
	mavquad/design.py mavquad/api.py mavquad/audit.py mavquad/plots.py mavquad/errors.py \
	mavquad/__init__.py mavquad/cli.py \
	sitl_bridge/gains.py
mutate: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,mutate]'
	for m in $(or $(MODULE),$(MUTATE_MODULES)); do \
		$(BIN)/python tools/mutate.py $$m run --max-children 2 || exit 1; \
		echo "== $$m: not killed"; $(BIN)/python tools/mutate.py $$m results || exit 1; \
	done

bench: $(STAMP)
	$(BIN)/python benchmarks/spread.py

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache .hypothesis
