# Every target sets itself up on a fresh machine: system packages (apt, when root),
# then a project virtualenv in .venv with the package installed editable.
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
export QT_QPA_PLATFORM ?= offscreen

.PHONY: demo test lint typecheck bench clean system-deps

$(STAMP): pyproject.toml scripts/system-deps.sh
	bash scripts/system-deps.sh
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

system-deps:
	bash scripts/system-deps.sh

lint: $(STAMP)
	$(VENV)/bin/ruff check .

typecheck: $(STAMP)
	$(VENV)/bin/mypy

# Two workers (the machine's two cores); a file's tests stay on one worker, so its
# module fixtures start once. Each worker starts its own throwaway PostgreSQL.
TEST_WORKERS ?= 2

test: $(STAMP) lint typecheck
	$(PY) -m pytest -n $(TEST_WORKERS) --dist loadfile

demo: $(STAMP)
	$(PY) -m app.demo

bench: $(STAMP)
	for b in bench/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache demo-out
