# Set-up, checks and recipes. `make check` is what CI runs (see .ci/run).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# torch first: 2.13.0 is a CPU build on this project's machines (it lies on disk); elsewhere PyPI's Linux wheel is
# the CUDA build, so put a CPU torch in $(VENV) first for a CPU-only machine (README, Install). Any torch >= 2.8 works.
TORCH_SPEC ?= torch==2.13.0
PYTEST_WORKERS ?= 2
SOURCES := $(wildcard playground_env sb3_imagine tests examples scripts benchmarks)

.PHONY: setup format lint type test docs check demo clean

# The set-up says what it does: its quiet installs take about 1.5 minutes, once.
$(BIN)/python:
	@echo "setting up $(VENV): a virtual environment, then torch and this package (about 1.5 minutes, once)"
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	@echo "installing $(TORCH_SPEC) into $(VENV)"
	$(BIN)/python -m pip install -q "$(TORCH_SPEC)"
	@echo "installing this package with its extras for the tests (pip install -e \".[tests]\") into $(VENV)"
	$(BIN)/python -m pip install -q -e ".[tests]"
	touch $@
	@echo "$(VENV) is ready"

setup: $(VENV)/.installed

format: setup
	$(BIN)/ruff format $(SOURCES)
	$(BIN)/ruff check --fix $(SOURCES)

lint: setup
	$(BIN)/ruff format --check $(SOURCES)
	$(BIN)/ruff check $(SOURCES)

type: setup
	$(BIN)/mypy

test: setup
	$(BIN)/python -m pytest -n $(PYTEST_WORKERS) --durations=10

# The documentation site (docs/ and the API pages from the docstrings) into site/; any warning fails it.
docs: setup
	$(BIN)/mkdocs build --strict

check: lint type test docs

# A small IMAGINE run: the defaults, the onset grid's imagination onset and batch (512, so that it learns in about
# 10 minutes on a CPU without AMX too), a short budget and cheap evaluations every 300 episodes (2 episodes per goal,
# a few seconds each); one torch thread, as a second one slows it several-fold beside another busy process. Then a
# learning curve and a GIF of the agent beside the shipped one (scripts/demo_report.py).
demo: setup
	$(BIN)/python examples/train_imagine.py --total-episodes 1500 --imagination-onset 431 --batch-size 512 \
		--eval-freq 300 --eval-episodes 2 --checkpoint-freq 0 --final-eval-episodes 10 --torch-threads 1 \
		--output-dir runs/demo --overwrite
	$(BIN)/python scripts/demo_report.py --run-dir runs/demo
	@echo
	@echo "Evaluate an agent:"
	@echo "  $(BIN)/python examples/evaluate.py runs/demo/model.zip   # SR per goal set and family, R against the oracle"
	@echo "Watch an agent pursue any sentence of its words, as a GIF or in a window:"
	@echo "  $(BIN)/python examples/watch.py \"grasp blue cat\" --model runs/demo/model.zip   # -> grasp_blue_cat.gif"
	@echo "  $(BIN)/python examples/watch.py \"grasp any animal\" --human   # the shipped agent, in a window"

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache *.egg-info site
