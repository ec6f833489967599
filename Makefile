# Two commands do everything: `make demo` and `make test`. Each sets itself up, from
# the lock: lock/requirements.txt pins every package (the core and every extra) to
# one version with its hashes, so a fresh machine gets the same bits as the machine
# that made the shipped controllers, fixtures and results. pyproject.toml keeps the
# compatible ranges, for `pip install prefevo` as a library.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
LOCK := lock/requirements.txt
STAMP := $(VENV)/.installed
# `make lock` runs this uv, installed from the registry into its own environment
UV_VERSION := 0.13.15
LOCK_TOOLS := .lock-tools
LATEST := .venv-latest
ALL_EXTRAS := dev,plot,cluster,web,explain,export,video,gym,search,qd

.PHONY: demo test lint typecheck pytest bench lock test-latest test-engines record-engine clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# --no-deps: the lock is the whole environment, resolved by `make lock`; pip checks
# every file against its hash. The editable install needs no build isolation because
# the build backend is in the lock too.
$(STAMP): $(LOCK) pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --require-hashes --no-deps -r $(LOCK)
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $@

demo: $(STAMP)
	$(BIN)/prefevo demo

test: lint typecheck pytest

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks scripts
	$(BIN)/ruff format --check src tests benchmarks scripts

typecheck: $(STAMP)
	$(BIN)/mypy src

# on every core (pytest-xdist), a test file to a worker: a file's fixtures are made once
pytest: $(STAMP)
	$(BIN)/pytest -q -n auto --dist loadfile

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_evaluate.py

# Resolve pyproject.toml anew, the newest versions its ranges allow, under the pins in
# lock/pins.txt (MuJoCo among them: docs/upgrading.md says how to move it).
lock:
	test -x $(LOCK_TOOLS)/bin/uv || ($(PYTHON) -m venv $(LOCK_TOOLS) \
		&& $(LOCK_TOOLS)/bin/python -m pip install --quiet uv==$(UV_VERSION))
	$(LOCK_TOOLS)/bin/uv pip compile pyproject.toml lock/build.in --all-extras \
		--generate-hashes --universal --fork-strategy fewest --python-version 3.11 \
		--constraint lock/pins.txt --output-file $(LOCK) --quiet
	@echo "wrote $(LOCK); make test installs it"

# The suite against the newest versions pyproject.toml allows, MuJoCo included, in an
# environment of its own: what a release of a dependency would change. Not part of
# .ci/run. Engine-bound tests are skipped here with the sentence that names the
# fixtures' engines (their fixtures hold for the pinned engine); the bit-exact ones run.
test-latest:
	rm -rf $(LATEST)
	$(PYTHON) -m venv $(LATEST)
	$(LATEST)/bin/python -m pip install --quiet --upgrade pip
	$(LATEST)/bin/python -m pip install --quiet --upgrade --upgrade-strategy eager \
		-e ".[$(ALL_EXTRAS)]"
	$(LATEST)/bin/prefevo engine
	PREFEVO_UNLOCKED=1 $(LATEST)/bin/pytest -q -n auto --dist loadfile

# The engine-bound and bit-exact tests under every numpy SIMD level x OpenBLAS kernel
# this processor can emulate, and which trials the kernel decides: a table
# (tests/engines.py). Not part of .ci/run, where the machine's environment decides.
test-engines: $(STAMP)
	$(BIN)/python tests/engines.py matrix

# Add the running engine to the fixtures once its tests pass (tests/engines.py): run
# it under the environment to add (OPENBLAS_CORETYPE, NPY_DISABLE_CPU_FEATURES), then
# check `git diff tests/data`.
record-engine: $(STAMP)
	$(BIN)/python tests/engines.py record

clean:
	rm -rf $(VENV) $(LATEST) $(LOCK_TOOLS) .pytest_cache .mypy_cache .ruff_cache
