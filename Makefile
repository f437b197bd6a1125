# Two commands are all the set-up: `make run` and `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# The torch wheel to put in the venv before the project. The pyproject range (torch>=2.4) is what users get;
# this pin only makes the dev/CI environment reproducible. Override: make test TORCH_SPEC="torch==2.9.1".
TORCH_SPEC ?= torch==2.13.0
# Default dependency set: constraints/latest.txt (transformers 5). The other tested set:
#   make test CONSTRAINTS=constraints/transformers4.txt VENV=.venv-tf4
CONSTRAINTS ?= constraints/latest.txt
PYTEST_ARGS ?=
LINT_PATHS := $(wildcard chord_pipeline tests benchmarks demo notebooks app.py)

.PHONY: run notebooks test test-slow test-weights test-compat lint bench browser-deps clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

$(VENV)/.installed-%: pyproject.toml $(CONSTRAINTS) | $(BIN)/python
	$(BIN)/python -c "import torch" 2>/dev/null || $(BIN)/pip install -q "$(TORCH_SPEC)"
	$(BIN)/pip install -q -c $(CONSTRAINTS) -e ".[$*]"
	touch $@

# The app (app.py): offline on the classic estimator and procedural materials until weights are available.
run: $(VENV)/.installed-app
	$(BIN)/python app.py

# The tutorial notebooks in JupyterLab (installs the notebook extra first); they run offline on the embedded defaults.
notebooks: $(VENV)/.installed-notebooks
	$(BIN)/jupyter lab notebooks/

test: $(VENV)/.installed-dev,app,notebooks
	$(BIN)/ruff check $(LINT_PATHS)
	$(BIN)/python -m pytest -m "not slow and not weights" $(PYTEST_ARGS)

test-slow: $(VENV)/.installed-dev,app,notebooks
	$(BIN)/python -m pytest -m "slow" $(PYTEST_ARGS)

# Checks with the published weights (CHORD_CHECKPOINT=path/to/chord_v1.safetensors, or the hub cache).
test-weights: $(VENV)/.installed-dev,app,notebooks
	$(BIN)/python -m pytest -m "weights" -rs $(PYTEST_ARGS)

# The second tested dependency set (transformers 4.x, the authors' pins), in its own venv, without the app and
# notebook extras (gradio and jupyter follow the default set).
test-compat:
	$(MAKE) .venv-tf4/.installed-dev VENV=.venv-tf4 CONSTRAINTS=constraints/transformers4.txt
	.venv-tf4/bin/python -m pytest -m "not slow and not weights" $(PYTEST_ARGS)

lint: $(VENV)/.installed-dev,app,notebooks
	$(BIN)/ruff check $(LINT_PATHS)

bench: $(VENV)/.installed-dev
	$(BIN)/python benchmarks/bench_grid_search.py

# Debian's Chromium for the browser test (tests/test_app_browser.py); Playwright drives it, never its own download.
browser-deps:
	@command -v chromium >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; \
	  else sudo apt-get update -qq && sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; fi; }

clean:
	rm -rf $(VENV) .venv-tf4 build *.egg-info .pytest_cache
