# Two commands do all the set-up on a fresh machine: `make demo` and `make test`.
# Both create the virtual environment in .venv and install the project into it first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
LOCK := requirements.lock

.PHONY: demo test pytest lint docs format bench mutate clean lock upgrade

# Each step prints what it does; pip shows its own progress (the first install downloads about
# 1 GB: numpy, scipy, mujoco, rerun-sdk, gymnasium; a few minutes on a fresh machine).
# Everything is installed at the exact versions of requirements.lock, the ones CI tested, so a
# new release of any tool cannot break a fresh clone; `make upgrade` moves the lock forward.
$(STAMP): pyproject.toml $(LOCK)
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' || \
		{ echo "make: $(PYTHON) is older than Python 3.11, which mujoco 4 and scipy 1.17 need;" \
		"give another one: make PYTHON=python3.11 ..."; exit 1; }
	@echo "==> creating the virtual environment $(VENV) ($(PYTHON) -m venv)"
	$(PYTHON) -m venv $(VENV)
	@echo "==> installing pip at the locked version into $(VENV)"
	$(BIN)/pip install --progress-bar on "$$(grep '^pip==' $(LOCK))"
	@echo "==> installing the locked dependencies ($(LOCK)) into $(VENV) (about 1 GB on a first install)"
	$(BIN)/pip install --progress-bar on -r $(LOCK)
	@echo "==> installing h4-calib itself (editable, no further dependencies)"
	$(BIN)/pip install --no-deps --no-build-isolation -e .
	@touch $(STAMP)
	@echo "==> environment ready: $(BIN)/h4"

# requirements.lock: every package at one version, resolved from pyproject.toml's ranges.
# `make lock` adds what pyproject.toml newly names and keeps every other pin; `make upgrade`
# re-resolves everything to the newest versions: commit it alone, so its CI run shows what broke.
PIP_COMPILE = $(BIN)/pip-compile --quiet --extra dev --strip-extras --allow-unsafe \
	--no-emit-index-url --no-emit-find-links --output-file $(LOCK) pyproject.toml

lock: $(STAMP)
	@echo "==> resolving $(LOCK) from pyproject.toml, keeping the existing pins"
	$(PIP_COMPILE)

upgrade: $(STAMP)
	@echo "==> re-resolving $(LOCK) to the newest versions pyproject.toml allows"
	$(PIP_COMPILE) --upgrade

demo: $(STAMP)
	@echo "==> running the main experiment: h4 run table4 (simulates 90 + 90 tracker measurements" \
		"of the MuJoCo robot, fits the nominal robot and Models 1-5, writes runs/table4/<time>/)"
	$(BIN)/h4 run table4
	@echo "==> done. From a new shell, call h4 as $(BIN)/h4 (e.g. $(BIN)/h4 --help)," \
		"or first: source $(BIN)/activate"

# The lint and the site run beside the suite: the suite's two workers leave a core idle while
# mypy (about 35 s from a cold cache) and mkdocs used to run alone before it. Each line of the
# three is printed whole (--output-sync=line); a failure of any of them fails `make test`.
test: $(STAMP)
	@echo "==> lint (ruff, mypy), the documentation site and the test suite, side by side"
	@$(MAKE) --no-print-directory -j 3 --output-sync=line lint docs pytest

# The documentation site (mkdocs.yml, pages in docs/) into site/; --strict: a warning (a broken
# link or anchor, a page left out of the nav, a docstring mkdocstrings cannot render) is an error.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

# The whole suite on PYTEST_WORKERS processes (pytest-xdist), each test file on one of them
# (tests/conftest.py: XDIST_GROUPS, OWN_UNIT, LONG_FIRST; --no-loadscope-reorder keeps
# LONG_FIRST's order, which xdist would replace by the test count); `make pytest
# PYTEST_WORKERS=0` runs it in one.
PYTEST_WORKERS ?= 2
pytest: $(STAMP)
	$(BIN)/python -m pytest -n $(PYTEST_WORKERS) --dist loadgroup --no-loadscope-reorder

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_fit.py --quick
	$(BIN)/python benchmarks/bench_scale.py --sizes 100000 --no-whole
	$(BIN)/python benchmarks/bench_memory.py
	$(BIN)/python benchmarks/bench_models.py
	$(BIN)/python benchmarks/bench_sweep.py --seeds 0-7
	$(BIN)/python benchmarks/bench_equilibrium.py
	$(BIN)/python benchmarks/bench_compensate.py --quick
	$(BIN)/python benchmarks/bench_compensate.py --quick --model parallelogram+gravity \
		--out benchmarks/results/bench_compensate_gravity.json
	$(BIN)/python benchmarks/bench_pose_selection.py --quick
	$(BIN)/python benchmarks/bench_rejection.py --quick
	$(BIN)/python benchmarks/bench_env.py
	$(BIN)/python benchmarks/measure_testbed.py
	$(BIN)/python benchmarks/bench_startup.py

# Not part of `make test`: applies each mutation of scripts/mutate.py to a scratch copy of the
# repository and checks that the tests listed for it fail (a few minutes).
mutate: $(STAMP)
	$(BIN)/python scripts/mutate.py

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache site
