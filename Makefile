# Set-up and common jobs. Override TORCH for a CUDA build, e.g.
#   make install TORCH="torch==2.13.0 --index-url https://download.pytorch.org/whl/cu126"
PYTHON ?= python
TORCH ?= torch==2.13.0
RUNS ?= multirun
EXPERT_ENVS ?= hopper halfcheetah walker2d ant reacher bipedalwalker
OUT ?= report
RENDER_PACKAGES = libegl1 libegl-mesa0 libgl1-mesa-dri
SLURM_PACKAGES = slurm-wlm munge

.PHONY: install lock render-libs slurm test test-slow test-bench test-results test-slurm train lint report bench experts results

# Everything but torch at the exact versions of the committed lock (`make lock` refreshes it).
LOCK ?= requirements.lock

install: render-libs
	$(PYTHON) -m pip install $(TORCH)
	$(PYTHON) -m pip install -e ".[dev,slurm]" -c $(LOCK)

# The lock from the current environment (after upgrading something on purpose): every installed
# package's exact version but torch (installed first, by TORCH) and this package.
lock:
	$(PYTHON) -m pip freeze --exclude-editable | grep -v -i '^torch==' > $(LOCK)

# MuJoCo renders videos offscreen through EGL (Mesa's software renderer where there is no GPU);
# installed from the system's packages when missing and apt-get is there to do it, as root
# (anyone else is told how, and installs the rest: only videos need it).
render-libs:
	@if command -v apt-get >/dev/null && ! ldconfig -p | grep -q libEGL_mesa; then \
		if [ "$$(id -u)" != 0 ]; then \
			echo "note: EGL for videos is missing: sudo apt-get install $(RENDER_PACKAGES)"; \
		else apt-get install -y -q $(RENDER_PACKAGES) || \
			{ apt-get update -q && apt-get install -y -q $(RENDER_PACKAGES); }; fi; fi

# Every core runs test files (pytest-xdist); a file's tests share one worker and its fixtures.
test:
	$(PYTHON) -m pytest -q -n auto --dist loadfile

# The checks kept out of `make test` for their length: the learning, population-against-record,
# bf16 TD3, absorbing TD3 and real-report checks, and those of test-bench, test-results and
# test-slurm (which skips without SLURM: `make slurm` first, as root). CI runs it whole.
test-slow:
	$(PYTHON) -m pytest -q -m slow -n auto --dist loadfile

# The whole benchmark at tiny sizes, its bench.json checked (a minute or two; CI runs it).
test-bench:
	$(PYTHON) -m pytest -q -m slow tests/test_bench.py

# docs/results rebuilt from the committed record and compared: texts byte for byte, PNG figures
# pixel for pixel to within 0.1% of their pixels, PDFs present (a few minutes).
test-results:
	$(PYTHON) -m pytest -q -m slow tests/test_record.py

# SLURM's daemons and clients (Debian's packages) for tests/test_slurm.py, whose fixture starts
# a one-node cluster of its own (as root) and stops it; where they are missing the test skips.
slurm:
	@if command -v apt-get >/dev/null && ! dpkg -s $(SLURM_PACKAGES) >/dev/null 2>&1; then \
		export DEBIAN_FRONTEND=noninteractive; \
		apt-get install -y -q --no-install-recommends $(SLURM_PACKAGES) || \
		{ apt-get update -q && apt-get install -y -q --no-install-recommends $(SLURM_PACKAGES); }; fi

# The SLURM launcher on that cluster: a sweep whose jobs SLURM stops and requeues (a minute or two).
test-slurm: slurm
	$(PYTHON) -m pytest -q -m slow tests/test_slurm.py

train:
	$(PYTHON) -m ail.train

lint:
	$(PYTHON) -m ruff check ail tests
	$(PYTHON) -m ruff format --check ail tests

report:
	$(PYTHON) -m ail.report $(RUNS) --out $(OUT)

# The committed record (Table I, its reference rows, Fig. 3's slice, the absorbing-state
# ablation, the budget question, the README's first sweep and Fig. 2; finished jobs only) ->
# docs/results and the README's table.
RECORD = $$(git ls-files 'multirun/table1/*/summary.json' 'multirun/reference/*/summary.json' \
	'multirun/fig3/*/summary.json' 'multirun/absorbing/*/summary.json' \
	'multirun/budget/*/summary.json' 'multirun/headline/*/summary.json' \
	'multirun/fig2/*/summary.json' 'multirun/contact_forces/*/summary.json' | xargs -n1 dirname)
results:
	$(PYTHON) -m ail.report $(RECORD) --out docs/results --readme README.md

bench:
	$(PYTHON) -m ail.bench --out bench.json

# TD3 experts on the true reward, then 20 recorded trajectories each, into experts/<env>/.
# Hours per task on a CPU core; re-running resumes training from its last checkpoint.
experts:
	for env in $(EXPERT_ENVS); do \
		$(PYTHON) -m ail.experts train env=$$env && $(PYTHON) -m ail.experts record env=$$env || exit 1; \
	done
