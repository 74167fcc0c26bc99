# The two commands of the README: `make demo` (simulated closed loop) and `make test`.
# Each sets up what it needs on a fresh machine: a virtualenv in .venv (and, for the
# tests, the Debian packages of the firmware toolchain and simavr).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup system-deps firmware demo test fuzz clean
setup: $(STAMP)

# torch is pinned in the `train` extra: an unpinned torch pulls a multi-GB CUDA build.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[train,dev]"
	touch $@

system-deps:
	bash scripts/install-system-deps.sh

firmware: system-deps
	$(MAKE) -C firmware all

demo: setup
	$(BIN)/pentabot demo

test: setup system-deps
	$(MAKE) -C firmware all
	$(BIN)/python -m pentabot.protocol.codegen --check
	$(BIN)/ruff check --output-format concise .
	$(BIN)/python -m pytest

clean:
	rm -rf build
