# Every target works from a clean clone on a machine with only python3.
#
# The environment is built by uv from the lock file: `make install` puts exactly the
# versions of requirements.lock into .venv, `make lock` refreshes the lock from the ranges
# in pyproject.toml, and `make test-latest` runs the suite against the newest versions the
# ranges allow, in .venv-latest (docs/development.md).
PYTHON     ?= python3
# Python may write its bytecode caches (__pycache__) in .venv and the source tree, as it
# does by default: where the caller's environment forbids it, every process of a run, a
# comparison's workers and the suite's subprocesses would compile the ~500 modules they
# import again (about half a second each; the caches are git-ignored).
unexport PYTHONDONTWRITEBYTECODE
UV_VERSION := 0.13.15
TOOLS      := .venv-tools
UV         := $(TOOLS)/bin/uv
LOCK       := requirements.lock
BUILD_LOCK := requirements-build.lock
VENV       := .venv
BIN        := $(VENV)/bin
SYNCED     := $(VENV)/.synced
STAMP      := $(VENV)/.installed
LATEST     := .venv-latest
# pytest-xdist workers for the suite: one per CPU by default (`make test TEST_WORKERS=0`
# runs it in one process).
TEST_WORKERS ?= auto
# The lock is for this machine's interpreter and platform (docs/development.md).
LOCK_FLAGS := --python-version 3.11 --python-platform x86_64-manylinux_2_28 --quiet

.PHONY: install test test-latest lint typecheck imports unit bench demo lock clean

# uv is installed from the package index by the pip wheel that Python's ensurepip
# bundles, run from the wheel itself: a venv with pip would first install pip (seconds
# of unpacking and byte-compiling) only to run it once. Without a bundled wheel, the
# plain way.
PIP_WHEEL = $(PYTHON) -c 'import glob, os, ensurepip; \
	print(*glob.glob(os.path.join(os.path.dirname(ensurepip.__file__), "_bundled", "pip-*.whl"))[:1])'
$(UV):
	$(PYTHON) -m venv --without-pip $(TOOLS)
	whl=$$($(PIP_WHEEL) 2>/dev/null); \
	if [ -n "$$whl" ]; then \
		$(TOOLS)/bin/python "$$whl/pip" install --quiet --disable-pip-version-check uv==$(UV_VERSION); \
	else \
		$(PYTHON) -m venv $(TOOLS) && \
		$(TOOLS)/bin/python -m pip install --quiet --disable-pip-version-check uv==$(UV_VERSION); \
	fi

# Two steps: the locked packages (what the linters and mypy need), then the compiled
# kernels' warm-up (what the tests, the demo and the benchmarks need); `make test` runs
# mypy beside the warm-up.
$(SYNCED): $(LOCK) $(BUILD_LOCK) pyproject.toml | $(UV)
	test -x $(BIN)/python || $(PYTHON) -m venv --without-pip $(VENV)
	$(UV) pip sync --quiet --python $(BIN)/python $(LOCK)
	$(UV) pip install --quiet --python $(BIN)/python --no-deps \
		--build-constraints $(BUILD_LOCK) -e .
	touch $(SYNCED)

$(STAMP): $(SYNCED)
	$(BIN)/fusion warmup
	touch $(STAMP)

install: $(STAMP)

lock: | $(UV)
	$(UV) pip compile pyproject.toml --extra dev --extra dask $(LOCK_FLAGS) \
		--upgrade --output-file $(LOCK)
	printf 'setuptools>=77\nwheel\n' | $(UV) pip compile - $(LOCK_FLAGS) \
		--upgrade --output-file $(BUILD_LOCK)

lint: $(SYNCED)
	$(BIN)/ruff check --output-format concise fusion localizers rules tests bench

typecheck: $(SYNCED)
	$(BIN)/mypy

imports: $(SYNCED)
	$(BIN)/lint-imports

unit: install
	$(BIN)/pytest -q -n $(TEST_WORKERS)

# mypy (one process) runs beside the kernels' warm-up, which leaves most of a CPU idle,
# and the suite (one worker per CPU) after it.
test: lint imports
	$(MAKE) --no-print-directory -j2 typecheck unit

# The same suite with the newest releases the ranges in pyproject.toml allow; the lock is
# not consulted. A failure here is the early warning for the next `make lock`.
$(LATEST)/.installed: pyproject.toml | $(UV)
	test -x $(LATEST)/bin/python || $(PYTHON) -m venv --without-pip $(LATEST)
	$(UV) pip install --quiet --python $(LATEST)/bin/python --upgrade --reinstall-package hough-fusion \
		-e '.[dev,dask]'
	$(LATEST)/bin/fusion warmup
	touch $@

test-latest: | $(UV)
	rm -f $(LATEST)/.installed
	$(MAKE) $(LATEST)/.installed
	$(LATEST)/bin/ruff check --output-format concise fusion localizers rules tests bench
	$(LATEST)/bin/mypy
	$(LATEST)/bin/lint-imports
	FUSION_UNLOCKED=1 $(LATEST)/bin/pytest -q -n $(TEST_WORKERS)

bench: install
	$(BIN)/python -m bench

demo: install
	$(BIN)/fusion demo --out out/demo

clean:
	rm -rf $(VENV) $(LATEST) $(TOOLS) out .pytest_cache .mypy_cache .ruff_cache .hypothesis
