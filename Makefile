# stagelab: `make run` starts the console, `make test` runs every check. Both install into .venv first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install run test lint typecheck unit reproduce calibrate frontend frontend-test e2e chromium postgresql bench wheel clean

$(STAMP): pyproject.toml Makefile
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev,postgres,report]'
	touch $(STAMP)

install: $(STAMP)

frontend/node_modules/.installed: frontend/package-lock.json
	cd frontend && npm ci --no-audit --no-fund
	touch $@

# the front panel, built into backend/panel (served by the backend at /, carried by its wheel)
frontend: frontend/node_modules/.installed
	cd frontend && npm run build

run: install frontend
	$(BIN)/stagelab serve

# the TypeScript client must match the backend's OpenAPI schema; then the component tests
frontend-test: install frontend/node_modules/.installed
	cd frontend && npm run check-api && npm test

chromium:
	command -v chromium >/dev/null 2>&1 || (apt-get update && apt-get install -y --no-install-recommends chromium)

# Debian's PostgreSQL server: the records tests start a temporary cluster of it (tests/backend/postgres.py)
postgresql:
	ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || (apt-get update && apt-get install -y --no-install-recommends postgresql)

# end-to-end tests of the panel in headless Chromium against a real backend
e2e: install frontend chromium
	cd frontend && npm run e2e

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/lint-imports

typecheck: install
	$(BIN)/mypy simulation hardware backend reproduce

# tests/test_packaging.py builds the wheel, which carries the built panel
unit: install postgresql frontend
	$(BIN)/pytest

reproduce: install
	$(BIN)/stagelab reproduce --out reports/thesis

# rerun the solenoid's friction fit of the reproduction (Tables 7.2/7.3) and print it
calibrate: install
	$(BIN)/python -m reproduce.calibrate

test: lint typecheck unit frontend-test e2e reproduce

bench: install frontend chromium
	$(BIN)/python -m benchmarks
	$(BIN)/python -m benchmarks.identify
	$(BIN)/python -m benchmarks.streaming
	$(BIN)/python -m benchmarks.link
	$(BIN)/python -m benchmarks.recorder
	cd frontend && npm run bench

# the installable package, front panel included, in dist/
wheel: install frontend
	rm -rf build
	$(BIN)/pip wheel -q --no-deps -w dist .

clean:
	rm -rf $(VENV) reports .pytest_cache .mypy_cache .ruff_cache frontend/node_modules backend/panel dist build
