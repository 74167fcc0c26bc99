# The two commands of the README: `make demo` (simulated closed loop) and `make test`.
# Each sets up what it needs on a fresh machine: a virtualenv in .venv (and, for the
# tests, the Debian packages of the firmware toolchain and simavr).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup system-deps firmware demo test typecheck typecheck-baseline fuzz clean
setup: $(STAMP)

# pyright comes from npm (package.json, locked in package-lock.json) into node_modules/.
PYRIGHT := node_modules/.bin/pyright
$(PYRIGHT): package.json package-lock.json
	npm ci --no-audit --no-fund --loglevel=error
	touch $@

# Type check: zero unresolved imports, and no file above its count in scripts/pyright-baseline.json.
typecheck: setup $(PYRIGHT)
	$(BIN)/python scripts/typecheck.py --pyright $(PYRIGHT) --python $(BIN)/python

# After fixing type errors: lower the baseline (it never goes up).
typecheck-baseline: setup $(PYRIGHT)
	$(BIN)/python scripts/typecheck.py --pyright $(PYRIGHT) --python $(BIN)/python --update

# torch is pinned in constraints.txt: an unpinned torch pulls a multi-GB CUDA build.
$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -c constraints.txt -e ".[train,plot,daemon,sweep,dev]"
	touch $@

system-deps:
	bash scripts/install-system-deps.sh

firmware: system-deps
	$(MAKE) -C firmware all

demo: setup
	$(BIN)/pentabot demo

test: setup system-deps $(PYRIGHT)
	$(MAKE) -C firmware all
	$(BIN)/python -m pentabot.protocol.codegen --check
	$(BIN)/ruff check --output-format concise .
	$(BIN)/python scripts/typecheck.py --pyright $(PYRIGHT) --python $(BIN)/python
	$(BIN)/python scripts/run_serial_tests.py --reruns 1
	$(BIN)/python -m pytest -n auto --dist loadfile -m "not serial" --reruns 1

clean:
	rm -rf build
