# The two commands of the README: `make demo` (the main job end to end) and `make test`.
# Both create the local virtual environment when absent and bring it to the exact versions
# locked in uv.lock (everything, test tools included), so a fresh clone needs nothing but
# Python 3.11+ and the package registry.

PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= out

.PHONY: demo test test-under-load test-latest test-kernels lint typecheck unit realstack \
	bench mutate clean venv lock lock-upgrade lock-check docs

# uv itself, pinned, in a small venv of its own (.uv/, git-ignored): inside $(VENV) an exact
# `uv sync` would remove it, as it is not in the lock.
UV_VERSION := 0.13.15
UV_DIR     := .uv
UV         := $(UV_DIR)/bin/uv
# the interpreter $(PYTHON) names, never one uv would download
export UV_PYTHON_DOWNLOADS := never
$(UV):
	$(PYTHON) -m venv $(UV_DIR)
	$(UV_DIR)/bin/python -m pip install --quiet uv==$(UV_VERSION)

# The lock: uv.lock (every platform, Python >= 3.11) and its export for pip,
# requirements.lock (hashed). pyproject.toml keeps the broad ranges a library's users need.
#   make lock          re-resolve after pyproject.toml changed (other pins kept)
#   make lock-upgrade  every pin to the newest release the ranges allow
#   make lock-check    fails when either file is out of date with pyproject.toml (make test)
EXPORT = $(UV) export --quiet --locked --extra test --no-emit-project \
	--format requirements-txt --no-header
lock: | $(UV)
	$(UV) lock
	$(EXPORT) -o requirements.lock
lock-upgrade: | $(UV)
	$(UV) lock --upgrade
	$(EXPORT) -o requirements.lock
lock-check: | $(UV)
	@$(UV) lock --check || { echo "uv.lock is out of date with pyproject.toml: run make lock"; exit 1; }
	@$(EXPORT) | cmp -s - requirements.lock \
		|| { echo "requirements.lock is not uv.lock's export: run make lock"; exit 1; }
	@echo "lock: uv.lock and requirements.lock match pyproject.toml"

# The venv, at the lock's versions: `uv sync --locked` (exact: what the lock lacks is
# removed; it refuses a lock that is out of date with pyproject.toml). INSTALLER=pip, or a
# machine where uv cannot be had, installs the same pins from requirements.lock with pip
# (hashes required), then the project itself without build isolation (its build backend,
# setuptools, is among the pins). Re-run whenever pyproject.toml or the lock changes.
INSTALLER ?= uv
$(STAMP): pyproject.toml uv.lock requirements.lock
	@if [ -n "$(INSTALL_LATEST)" ]; then \
		$(MAKE) --no-print-directory $(UV) >/dev/null || exit 1; \
		echo "$(UV) pip install --upgrade -e '.[test]' (the newest releases, not the lock)"; \
		{ [ -x $(BIN)/python ] || $(UV) venv --quiet --python $(PYTHON) $(VENV); } && \
		$(UV) pip install --quiet --python $(BIN)/python --upgrade --compile-bytecode \
			-e '.[test]'; \
	elif [ "$(INSTALLER)" = uv ] && $(MAKE) --no-print-directory $(UV) >/dev/null 2>&1; then \
		echo "$(UV) sync --locked --extra test"; \
		UV_PROJECT_ENVIRONMENT=$(VENV) $(UV) sync --quiet --locked --extra test \
			--python $(PYTHON) --compile-bytecode; \
	else \
		echo "$(BIN)/python -m pip install --require-hashes -r requirements.lock"; \
		{ [ -x $(BIN)/python ] || $(PYTHON) -m venv $(VENV); } && \
		$(BIN)/python -m pip install --quiet --require-hashes --no-deps -r requirements.lock && \
		$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .; \
	fi
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/sitl-bridge demo --out $(OUT)

lint: $(STAMP)
	$(BIN)/ruff check mavquad sitl_bridge tests benchmarks tools examples

typecheck: $(STAMP)
	$(BIN)/mypy mavquad sitl_bridge

# Two streams at once. The tests whose outcome depends on this machine's timing (marked
# `alone`: real-time flights; and the `realstack_quick` ones: real PX4 / ArduPilot SITL) run
# one at a time at normal priority, while every other test runs beside them on $(WORKERS)
# xdist workers at nice $(BULK_NICE) (worksteal hands the long tail to an idle worker): the
# kernel gives a nice-0 process about 9 times the CPU share of a nice-10 one, so the timed
# tests get the CPU when they want it and the bulk fills the cores while they wait on the
# clock. The timed stream's output is printed when both have ended; the target fails if either
# did. Three workers: the bulk took 205 s against 237 s with two (fresh clones, quiet); its
# processes wait on the clock and the network a fifth of the time. WORKERS=1 runs the bulk in
# one process. The timed stream holds a machine-wide lock
# (flock, when the machine has it): two `make unit` runs on one machine would otherwise share
# its timing and PX4 / ArduPilot SITL's ports. Both share one directory (MAVQUAD_TEST_SHARED)
# where the designs the tests fly are computed once (tests/conftest.py). The tests start many
# Python processes: where PYTHONDONTWRITEBYTECODE is set (as on this machine) each would
# compile mavquad/ and sitl_bridge/ again (~0.06 s CPU each), so the run writes their bytecode
# (to __pycache__/, ignored by git).
WORKERS ?= 3
BULK_NICE ?= 10
unit: $(STAMP)
	@rc=0; shared=$$(mktemp -d); timed=$$(mktemp); export MAVQUAD_TEST_SHARED=$$shared; \
	unset PYTHONDONTWRITEBYTECODE; \
	lock=""; command -v flock >/dev/null && lock="flock $${TMPDIR:-/tmp}/mavquad-alone.lock"; \
	{ $$lock $(BIN)/python -m pytest -m "alone or realstack_quick" --durations=5 >$$timed 2>&1; } & \
	timed_pid=$$!; \
	nice -n $(BULK_NICE) $(BIN)/python -m pytest -n $(WORKERS) --dist worksteal \
		-m "not alone and not realstack and not realstack_quick" --durations=10 || rc=$$?; \
	wait $$timed_pid || rc=$$?; \
	echo "== the timed tests (alone, realstack_quick), run beside at normal priority:"; \
	cat $$timed; rm -rf $$shared $$timed; exit $$rc

# The numeric tests (design, certificate, identification and fits, pole checks) under each
# OpenBLAS kernel setting, one after another, with a line per kernel: OPENBLAS_CORETYPE
# changes the kernel on any x86-64 machine, and CI's machine may pick another than yours.
# Then tests/test_kernels.py once: the fits and pole checks compared across the five (it runs
# in `make test` too). Not part of `make test` itself.
KERNELS ?= unset Haswell Zen Sandybridge Prescott
KERNEL_TESTS ?= tests/test_mutants_axisfit.py tests/test_identify.py tests/test_stackloop.py \
	tests/test_mutants_identify.py tests/test_mutants_flownid.py tests/test_flown.py \
	tests/test_mutants_flown.py tests/test_verdict.py tests/test_mutants_verdict.py \
	tests/test_certify.py tests/test_mutants_certify.py tests/test_retention.py \
	tests/test_mutants_retention.py tests/test_kharitonov.py tests/test_mutants_kharitonov.py \
	tests/test_charpoly.py tests/test_spread.py tests/test_mutants_spread.py \
	tests/test_plant.py tests/test_mutants_plant.py tests/test_design.py \
	tests/test_mutants_design.py tests/test_reference_logs.py tests/test_real_logs.py \
	tests/test_realstack_fit.py tests/test_realstack_reference.py tests/test_vary_certified.py
test-kernels: $(STAMP)
	@rc=0; report=$$(mktemp); shared=$$(mktemp -d); export MAVQUAD_TEST_SHARED=$$shared; \
	for k in $(KERNELS); do \
		if [ $$k = unset ]; then unset OPENBLAS_CORETYPE; else export OPENBLAS_CORETYPE=$$k; fi; \
		arch=$$($(BIN)/python -c "import numpy, threadpoolctl; print(','.join(str(i.get('architecture')) for i in threadpoolctl.threadpool_info() if i.get('user_api') == 'blas'))"); \
		echo "== OPENBLAS_CORETYPE=$$k (OpenBLAS runs $$arch)"; start=$$(date +%s); \
		out=$$($(BIN)/python -m pytest -q -n $(WORKERS) $(KERNEL_TESTS) 2>&1); r=$$?; \
		echo "$$out" | tail -n 15; \
		line=$$(echo "$$out" | grep -E '(passed|failed|error)' | tail -n 1); \
		printf '%-12s %-12s %4s s  %s\n' "$$k" "$$arch" "$$(( $$(date +%s) - start ))" \
			"$$line" >>$$report; [ $$r = 0 ] || rc=1; \
	done; \
	unset OPENBLAS_CORETYPE; echo "== the fits compared across the five (tests/test_kernels.py)"; \
	start=$$(date +%s); out=$$($(BIN)/python -m pytest -q tests/test_kernels.py 2>&1); r=$$?; \
	echo "$$out" | tail -n 15; [ $$r = 0 ] || rc=1; \
	printf '%-12s %-12s %4s s  %s\n' "across" "all five" "$$(( $$(date +%s) - start ))" \
		"$$(echo "$$out" | grep -E '(passed|failed|error)' | tail -n 1)" >>$$report; \
	echo "== per kernel (setting, OpenBLAS's kernel, wall time, result):"; cat $$report; \
	rm -rf $$report $$shared; exit $$rc

# The suite against the newest releases that pyproject.toml's ranges allow, in a venv of its
# own (.venv-latest): drift caught before users meet it. Not part of CI, which runs the lock.
test-latest: | $(UV)
	rm -f .venv-latest/.installed
	$(MAKE) --no-print-directory test VENV=.venv-latest INSTALL_LATEST=1

# the real PX4 / ArduPilot SITL flights (#13): 14-25 min, one stack at a time
realstack: $(STAMP)
	$(BIN)/python -m pytest -m realstack

# The lock check, ruff and mypy run beside `make unit` (the cores wait on flights and process start-ups
# there), as niced as its bulk, their output printed once it ends; the target fails if any did.
test: $(STAMP)
	@rc=0; checks=$$(mktemp); \
	{ nice -n $(BULK_NICE) $(MAKE) --no-print-directory lock-check lint typecheck \
		>$$checks 2>&1; } & \
	checks_pid=$$!; \
	$(MAKE) --no-print-directory unit || rc=$$?; \
	wait $$checks_pid || rc=$$?; \
	echo "== make lock-check lint typecheck (run beside the tests):"; cat $$checks; \
	rm -f $$checks; exit $$rc

# `make test` while both cores are kept busy by two other processes (what a developer's
# machine running a SITL and a flight in another terminal looks like): the suite must pass so
# too. The two busy processes run in one session of their own (setsid, where the machine has
# it), as another terminal's programs do, so the kernel shares the CPU between that session and
# this one (about a core each); `make unit`'s own priorities (BULK_NICE) hold inside this one.
# (With each busy process in a session of its own this one got a third of the CPU, and a real
# PX4's heartbeat came 5 s late once.) They are killed when the run ends, however it ends, and
# stop by themselves after HOG_S s anyway. LOADED=unit (or any target) runs that instead.
HOG_S ?= 3600
LOADED ?= test
export HOG := import sys, time; end = time.monotonic() + float(sys.argv[1]); exec("while time.monotonic() < end: pass")
test-under-load: $(STAMP)
	@set -e; pg=$$(mktemp); \
	trap 'kill -- -$$(cat $$pg) 2>/dev/null || pkill -P $$(cat $$pg) 2>/dev/null || true; rm -f $$pg' \
		EXIT INT TERM; \
	s=""; command -v setsid >/dev/null && s=setsid; \
	$$s sh -c 'echo $$$$ >"$$0"; for i in 1 2; do "$$1" -c "$$HOG" "$$2" & done; wait' \
		$$pg $(BIN)/python $(HOG_S) & \
	while [ ! -s $$pg ]; do sleep 0.05; done; \
	echo "CPU load: 2 busy processes (process group $$(cat $$pg)$${s:+, own session}) for at most $(HOG_S) s"; \
	$(MAKE) --no-print-directory $(LOADED)

# Mutation testing of the pure core (not part of `make test` nor CI; configured in
# pyproject.toml [tool.mutmut]): a fresh run, then the survivors listed (docs/develop.md,
# "Mutation testing").
# `make mutate`: mutmut over the pure core, one module at a time, each against its fast tests
# ([tool.mutmut.per_module] in pyproject.toml); `make mutate MODULE=mavquad/charpoly.py`: one.
# Results and cache per module in mutants/<stem>/ (`rm -rf mutants` for a fresh count).
MUTATE_MODULES = mavquad/charpoly.py mavquad/kharitonov.py mavquad/retention.py \
	mavquad/certify.py mavquad/verdict.py mavquad/plant.py mavquad/spread.py mavquad/flown.py \
	mavquad/axisfit.py mavquad/flownid.py mavquad/identify.py mavquad/model.py \
	mavquad/airframe.py mavquad/response.py mavquad/stacks.py mavquad/_checks.py \
	mavquad/design.py mavquad/api.py mavquad/audit.py mavquad/plots.py mavquad/errors.py \
	mavquad/__init__.py mavquad/cli.py \
	sitl_bridge/params/gains.py
mutate: $(STAMP)
	UV_PROJECT_ENVIRONMENT=$(VENV) $(UV) sync --quiet --locked --extra test --extra mutate \
		--python $(PYTHON)
	for m in $(or $(MODULE),$(MUTATE_MODULES)); do \
		$(BIN)/python tools/mutate.py $$m run --max-children 2 || exit 1; \
		echo "== $$m: not killed"; $(BIN)/python tools/mutate.py $$m results || exit 1; \
	done

# The documentation site (docs/: the guides in MyST Markdown, the API reference generated from
# the docstrings) into $(OUT)/docs/html, offline, every warning an error (tests/test_docs.py
# builds it too). The generated API pages land in docs/reference/generated/ (git-ignored).
docs: $(STAMP)
	$(BIN)/sphinx-build -W --keep-going -b html -d $(OUT)/docs/doctrees docs $(OUT)/docs/html

bench: $(STAMP)
	$(BIN)/python benchmarks/spread.py

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache .hypothesis
