# Two commands do all the set-up on a fresh machine with Python 3.11 and make:
#   make demo   — the main job on the embedded default (no hardware)
#   make test   — the test suite
PY ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: test lint demo bench venv clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[all,dev]'
	touch $(STAMP)

# the numba kernels compiled and cached once here (`poda warm`, poda_hw/cli/warm.py), not at the first walk;
# a later `make venv` after a kernel edit compiles the changed sources' kernels again (cached: ~3 s). `test` and
# `demo` start with it: on a fresh clone the suite's two workers otherwise each compiled the kernels they met
# (the first `make test` took 11 min 23 s of pytest against 8 min 56 s for the next)
venv: $(STAMP)
	$(BIN)/poda warm

# worksteal: each worker starts on its own contiguous half (a module's fixtures built once per worker) and an
# idle worker takes tests from the end of the other's queue, so one long file no longer ends the run alone
# with bytecode written (a PYTHONDONTWRITEBYTECODE in the environment is dropped for the run; __pycache__ is
# ignored by git): each worker, and each `poda` or python the tests start, then loads the tests' rewritten
# asserts and poda_hw's modules compiled once instead of compiling every source again
test: venv lint
	PYTHONDONTWRITEBYTECODE= MUJOCO_GL=egl $(BIN)/python -m pytest -q -n 2 --dist worksteal

# ruff over the repository, mypy over poda_hw/ (both configured in pyproject.toml)
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

demo: venv
	MUJOCO_GL=egl $(BIN)/poda demo --out out

# the peers are optional: if one will not install, the bench runs without it (listed as skipped)
bench: $(STAMP)
	-$(BIN)/python -m pip install -q -e '.[bench]'
	$(BIN)/python -m bench

clean:
	rm -rf $(VENV) out build *.egg-info
