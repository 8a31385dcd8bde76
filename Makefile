# Set-up and the main jobs. `make demo` and `make test` work on a fresh machine.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
# Optional extras to install for the tests as well (CI: EXTRAS=all).
EXTRAS ?=
comma := ,
DEV_EXTRAS := dev$(if $(EXTRAS),$(comma)$(EXTRAS),)
EXAMPLE_PLUGIN := plugins/vpi-marl-example-predictor
# Inference is numpy only; with EXTRAS=all its [train] extra (torch) comes too.
LEARNED_PLUGIN := plugins/vpi-marl-learned-predictor
LEARNED_PLUGIN_SPEC := $(LEARNED_PLUGIN)$(if $(filter all,$(subst $(comma), ,$(EXTRAS))),[train],)

.PHONY: demo test lint typecheck unit bench baseline baseline-compare install dev clean docs docs-check
.PHONY: train train-pedestrian train-check train-both train-crowd

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed: $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e .
	touch $@

$(VENV)/.dev-installed-$(DEV_EXTRAS): $(BIN)/python pyproject.toml $(EXAMPLE_PLUGIN)/pyproject.toml $(LEARNED_PLUGIN)/pyproject.toml
	$(BIN)/python -m pip install --quiet -e ".[$(DEV_EXTRAS)]" -e $(EXAMPLE_PLUGIN) -e "$(LEARNED_PLUGIN_SPEC)"
	touch $@ $(VENV)/.installed

install: $(VENV)/.installed

dev: $(VENV)/.dev-installed-$(DEV_EXTRAS)

demo: install
	$(BIN)/vpi-marl demo
	$(BIN)/vpi-marl baseline --episodes 2 --out results/demo --resume
	$(BIN)/vpi-marl episode --vehicle mpc --d-front 16.5 --speed 10 --gap-threshold 4.27 \
		--ped-speed 1.59 --video results/demo/qualitative-mpc.gif --plot results/demo/qualitative-mpc.png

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

test: lint typecheck unit docs-check

# The documentation site, into site/ (strict: any warning fails). The check also fails
# if the built site loads anything from the network (web fonts, scripts, styles).
docs: dev
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet

docs-check: docs
	@! grep -rlE 'fonts\.(googleapis|gstatic)\.com|<(script|link)[^>]+(src|href)="(https?:)?//' site \
		|| (echo "site/ loads remote resources (see the files above)"; exit 1)

# The oldest Gymnasium the core supports (gymnasium>=1.0; the rllib extra pins 1.2.2 and a
# plain `make test` takes the latest), in its own venv.
GYMNASIUM_FLOOR := 1.0.0
FLOOR_BIN := .venv-gymnasium-$(GYMNASIUM_FLOOR)/bin
.PHONY: compat-gymnasium
compat-gymnasium:
	$(MAKE) dev VENV=.venv-gymnasium-$(GYMNASIUM_FLOOR) EXTRAS=
	$(FLOOR_BIN)/python -m pip install --quiet "gymnasium==$(GYMNASIUM_FLOOR)"
	$(FLOOR_BIN)/mypy vpi_marl
	SDL_VIDEODRIVER=dummy $(FLOOR_BIN)/python -m pytest -n 2 -q tests/test_single_role.py tests/test_crossing_v0.py

# The bench extra: VMAS and torchrl, the anchors of the batched engine's figures.
$(VENV)/.bench-installed: $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e ".[bench]"
	touch $@

bench: dev $(VENV)/.bench-installed
	$(BIN)/python benchmarks/bench.py
	$(BIN)/python benchmarks/torchrl_throughput.py

# The documented training runs (the rl extra; docs/training.md) in
# vpi_marl.torchrl.CrossingEnv (the batched engine), torch on one thread. `make train`
# and `make train-pedestrian` reproduce the shipped policies of vpi_marl/trained/ (the
# layers vehicle="ppo" and pedestrian="ppo") from the seed where torch computes as on
# the machine that trained them (docs/training.md); `make train-check` compares.
$(VENV)/.rl-installed: $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e ".[rl]"
	touch $@

TRAIN_BATCHES := --envs 1024 --frames-per-batch 32768 --minibatch-size 2048 --epochs 8 \
	--checkpoint-every 8
TRAIN_VEHICLE := $(TRAIN_BATCHES) --frames 4194304 --oversample 0.5 \
	--reward collision=140 --reward speed=0.6 --reward accel=0.1 --reward proximity=0 \
	--features time_to_obstruction --imitate mpc:w_u=0.3 --imitate-rounds 4 \
	--imitate-frames 65536 --imitate-weight 100 --critic-warmup 4 --seed 1

train: $(VENV)/.rl-installed
	$(BIN)/python examples/train_torchrl.py --roles vehicle $(TRAIN_VEHICLE) \
		--out results/train-vehicle

train-pedestrian: $(VENV)/.rl-installed
	$(BIN)/python examples/train_torchrl.py --roles pedestrian $(TRAIN_BATCHES) \
		--frames 1048576 --out results/train-pedestrian

# The policies of the last `make train` / `make train-pedestrian` against the shipped ones.
train-check: $(VENV)/.rl-installed
	$(BIN)/python -c 'import numpy as np; from vpi_marl.policies import SHIPPED_CHECKPOINTS as S; \
	same = {r: all(np.array_equal(np.load(f"results/train-{r}/final.npz")[k], v) \
	for k, v in np.load(S[r]).items() if k != "header") for r in S}; \
	print(same); assert all(same.values()), "not the shipped policies"'

train-both: $(VENV)/.rl-installed
	$(BIN)/python examples/train_torchrl.py --roles both --out results/train-both

# The crowd's vehicles trained among the social force crowd (docs/crowds.md).
train-crowd: $(VENV)/.rl-installed
	$(BIN)/python examples/train_crowd_torchrl.py --learn vehicles --out results/train-crowd

clean:
	rm -rf $(VENV) build site *.egg-info .mypy_cache .ruff_cache .pytest_cache
