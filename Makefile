# Set-up and common jobs. Override TORCH for a CUDA build, e.g.
#   make install TORCH="torch==2.13.0 --index-url https://download.pytorch.org/whl/cu126"
PYTHON ?= python
TORCH ?= torch==2.13.0
RUNS ?= multirun
OUT ?= report

.PHONY: install test test-slow train lint report bench

install:
	$(PYTHON) -m pip install $(TORCH)
	$(PYTHON) -m pip install -e ".[dev]"

test:
	$(PYTHON) -m pytest -q

test-slow:
	$(PYTHON) -m pytest -q -m slow

train:
	$(PYTHON) -m ail.train

lint:
	$(PYTHON) -m ruff check ail tests
	$(PYTHON) -m ruff format --check ail tests

report:
	$(PYTHON) -m ail.report $(RUNS) --out $(OUT)

bench:
	$(PYTHON) -m ail.bench --out bench.json
