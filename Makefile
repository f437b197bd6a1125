# Two commands are all the set-up: `make run` and `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# Locked dependency sets (constraints/<set>.txt, exact versions for Linux, macOS and Windows, resolved by `make lock`
# from the pyproject's ranges narrowed by constraints/<set>.in). Every install below takes its versions from a lock:
#   default (transformers 5):                     constraints/default.txt       (make run, make test)
#   the authors' set (transformers 4.57.1):       constraints/transformers4.txt (make test-compat)
# LOCK= (empty) installs the newest releases the pyproject admits (make test-latest).
LOCK ?= constraints/default.txt
# The torch wheel put in the venv before the project: the lock's release (override: TORCH_SPEC="torch==2.9.1").
TORCH_SPEC ?= $(if $(LOCK),$(shell sed -n 's/^\(torch==[^ ;]*\).*/\1/p' $(LOCK)),torch)
LOCK_PYTHON ?= 3.10
LOCK_EXTRAS_default := dev app notebooks
LOCK_EXTRAS_transformers4 := dev
PYTEST_ARGS ?=
# pytest-xdist workers for the suites (`auto`: one per core; whole files per worker, so a module's app or training
# run is built once; each worker's torch gets its share of the cores, see tests/conftest.py). 0 runs in one process.
PYTEST_WORKERS ?= auto
XDIST = -n $(PYTEST_WORKERS) --dist loadfile
LINT_PATHS := $(wildcard chord_pipeline tests benchmarks demo notebooks app.py)

.PHONY: run notebooks test test-fast test-slow test-weights test-compat test-latest lock lint bench browser-deps clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

$(VENV)/.installed-%: pyproject.toml $(LOCK) | $(BIN)/python
	$(BIN)/python -c "import torch" 2>/dev/null || $(BIN)/pip install -q "$(TORCH_SPEC)"
	$(BIN)/pip install -q $(if $(LOCK),-c $(LOCK)) -e ".[$*]"
	touch $@

# The app (app.py): offline on the classic estimator and procedural materials until weights are available.
run: $(VENV)/.installed-app
	$(BIN)/python app.py

# The tutorial notebooks in JupyterLab (installs the notebook extra first); they run offline on the embedded defaults.
notebooks: $(VENV)/.installed-notebooks
	$(BIN)/jupyter lab notebooks/

# Every test (CI runs this). The browser test needs `make browser-deps` once.
test: $(VENV)/.installed-dev,app,notebooks
	$(BIN)/ruff check $(LINT_PATHS)
	CHORD_LOCK=$(LOCK) $(BIN)/python -m pytest $(XDIST) -m "not weights" $(PYTEST_ARGS)

# The edit-test loop: everything but the tests marked slow (subprocesses, the browser, notebooks, the load test,
# training runs, the app session).
test-fast: $(VENV)/.installed-dev,app,notebooks
	CHORD_LOCK=$(LOCK) $(BIN)/python -m pytest $(XDIST) -m "not slow and not weights" $(PYTEST_ARGS)

test-slow: $(VENV)/.installed-dev,app,notebooks
	$(BIN)/python -m pytest $(XDIST) -m "slow and not weights" $(PYTEST_ARGS)

# Checks with the published weights (CHORD_CHECKPOINT=path/to/chord_v1.safetensors, or the hub cache).
test-weights: $(VENV)/.installed-dev,app,notebooks
	$(BIN)/python -m pytest -m "weights" -rs $(PYTEST_ARGS)

# The second tested dependency set (transformers 4.x, the authors' pins), in its own venv, without the app and
# notebook extras (gradio and jupyter follow the default set).
test-compat:
	$(MAKE) .venv-tf4/.installed-dev VENV=.venv-tf4 LOCK=constraints/transformers4.txt
	CHORD_LOCK=constraints/transformers4.txt .venv-tf4/bin/python -m pytest $(XDIST) -m "not weights" $(PYTEST_ARGS)

# The suite on the newest releases the pyproject admits, in its own venv: the check before moving the locks
# (`make lock`). Its torch is the newest too unless TORCH_SPEC says otherwise.
test-latest:
	rm -rf .venv-latest
	$(MAKE) .venv-latest/.installed-dev,app,notebooks VENV=.venv-latest LOCK=
	.venv-latest/bin/python -m pytest $(XDIST) -m "not weights" $(PYTEST_ARGS)

# Re-resolve every lock from the pyproject and constraints/<set>.in: the newest releases that fit, for Linux, macOS
# and Windows from Python $(LOCK_PYTHON) on (uv comes with the dev extra). Then run `make test test-compat`.
lock_set = $(BIN)/uv pip compile pyproject.toml $(foreach e,$(LOCK_EXTRAS_$(1)),--extra $(e)) --universal \
	--python-version $(LOCK_PYTHON) -c constraints/$(1).in --upgrade --quiet --custom-compile-command "make lock" \
	-o constraints/$(1).txt
lock: $(VENV)/.installed-dev,app,notebooks
	$(call lock_set,default)
	$(call lock_set,transformers4)

lint: $(VENV)/.installed-dev,app,notebooks
	$(BIN)/ruff check $(LINT_PATHS)

bench: $(VENV)/.installed-dev
	$(BIN)/python benchmarks/bench_grid_search.py
	$(BIN)/python benchmarks/bench_procedural.py

# Debian's Chromium for the browser test (tests/test_app_browser.py); Playwright drives it, never its own download.
browser-deps:
	@command -v chromium >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; \
	  else sudo apt-get update -qq && sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; fi; }

clean:
	rm -rf $(VENV) .venv-tf4 .venv-latest build *.egg-info .pytest_cache
