# Set-up and the main jobs. `make demo` and `make test` work on a fresh machine.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
# Optional extras to install for the tests as well (CI: EXTRAS=all).
EXTRAS ?=
comma := ,
DEV_EXTRAS := dev$(if $(EXTRAS),$(comma)$(EXTRAS),)
EXAMPLE_PLUGIN := plugins/vpi-marl-example-predictor

.PHONY: demo test lint typecheck unit bench baseline baseline-compare install dev clean train train-both

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed: $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e .
	touch $@

$(VENV)/.dev-installed-$(DEV_EXTRAS): $(BIN)/python pyproject.toml $(EXAMPLE_PLUGIN)/pyproject.toml
	$(BIN)/python -m pip install --quiet -e ".[$(DEV_EXTRAS)]" -e $(EXAMPLE_PLUGIN)
	touch $@ $(VENV)/.installed

install: $(VENV)/.installed

dev: $(VENV)/.dev-installed-$(DEV_EXTRAS)

demo: install
	$(BIN)/vpi-marl demo
	$(BIN)/vpi-marl baseline --episodes 2 --out results/demo --resume

baseline: install
	$(BIN)/vpi-marl baseline --preset paper --out results/baseline-paper --resume

# Both presets, and where their findings disagree (in results/baseline-paper/report.md).
baseline-compare: baseline
	$(BIN)/vpi-marl baseline --preset reference --out results/baseline-reference --resume
	$(BIN)/vpi-marl report results/baseline-paper --compare results/baseline-reference

lint: dev
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: dev
	$(BIN)/mypy vpi_marl

unit: dev
	SDL_VIDEODRIVER=dummy $(BIN)/python -m pytest -n 2 -q

test: lint typecheck unit

bench: dev
	$(BIN)/python benchmarks/bench.py
	if $(BIN)/python -c "import torchrl" 2>/dev/null; then $(BIN)/python benchmarks/torchrl_throughput.py; fi

# The documented training runs (the rl extra; docs/training.md): torch on one thread.
$(VENV)/.rl-installed: $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e ".[rl]"
	touch $@

train: $(VENV)/.rl-installed
	$(BIN)/python examples/train_torchrl.py --roles vehicle --out results/train-vehicle

train-both: $(VENV)/.rl-installed
	$(BIN)/python examples/train_torchrl.py --roles both --out results/train-both

clean:
	rm -rf $(VENV) build *.egg-info .mypy_cache .ruff_cache .pytest_cache
