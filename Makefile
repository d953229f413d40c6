# mtlfd — the two README commands (`make test`, `make quickstart`) work on a fresh clone:
# they create .venv when missing, install the package with its dev tools, then run.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.mtlfd-installed
# torch is installed first, on its own, so pip takes the builds that lie on this machine's disk;
# override TORCH_SPEC elsewhere (e.g. TORCH_SPEC="torch torchvision").
TORCH_SPEC ?= torch==2.14.1 torchvision==0.29.1
PYTEST_ARGS ?=
QUICKSTART_DIR ?= outputs/quickstart

.PHONY: install lint format test test-slow quickstart clean

$(STAMP): pyproject.toml
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q $(TORCH_SPEC)
	$(PY) -m pip install -q -e ".[dev]"
	@touch $(STAMP)

install: $(STAMP)

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/lint-imports

format: install
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

test: lint
	$(PY) -m pytest -m "not slow" -q $(PYTEST_ARGS)

test-slow: install
	$(PY) -m pytest -m slow -q $(PYTEST_ARGS)

quickstart: install
	$(PY) scripts/quickstart.py --out $(QUICKSTART_DIR)

clean:
	rm -rf outputs multirun .pytest_cache
