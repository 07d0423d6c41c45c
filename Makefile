# vista-exp: `make help` lists the targets.
TORCH ?= torch==2.13.0
PYTHON ?= python3
EXTRAS ?= test,plot,sim,import
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell echo '$(TORCH) $(EXTRAS)' | md5sum | cut -c1-8)
DEMO_DIR ?= outputs/demo
LIBERO_DIR ?= outputs/libero_spatial
LIBERO_DEMOS ?= 20
# the GPU profile needs CUDA; everywhere else the CPU profile runs
PROFILE ?= $(shell $(BIN)/python -c "import torch; print('gpu' if torch.cuda.is_available() else 'cpu')" 2>/dev/null || echo cpu)
export MUJOCO_GL ?= egl
TRAIN_ARGS ?=
EVAL_ARGS ?=

.PHONY: help install test demo libero-spatial bench clean

help: ## show this help
	@grep -E '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*## "} {printf "  %-16s %s\n", $$1, $$2}'
	@echo "  variables: TORCH=$(TORCH) (set e.g. TORCH=torch for a CUDA build), EXTRAS=$(EXTRAS)"

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install "$(TORCH)"
	$(BIN)/pip install -e ".[$(EXTRAS)]"
	touch $@

install: $(STAMP) ## create .venv (if missing) and install torch, then the package with its extras

test: $(STAMP) ## run the whole test suite (slow tests included)
	$(BIN)/python -m pytest

demo: $(STAMP) ## the main job: Meta-World demonstrations -> Stage 0 -> evaluation with a blind baseline (CPU, ~15 min)
	$(BIN)/vista-demos experiment=metaworld_demo demos.per_task=20 data.path=$(DEMO_DIR)/store
	$(BIN)/vista-train experiment=metaworld_demo profile=cpu logger=csv data.path=$(DEMO_DIR)/store hydra.run.dir=$(DEMO_DIR)/train $(TRAIN_ARGS)
	$(BIN)/vista-eval policy=$(DEMO_DIR)/train/policy eval.episodes_per_task=10 eval.max_steps=200 eval.blind_baseline=true hydra.run.dir=$(DEMO_DIR)/eval $(EVAL_ARGS)
	@echo "greedy-decode action error (validation, normalized units):"; grep -o '"val/action_l1": [0-9.]*' $(DEMO_DIR)/train/train_summary.json
	@echo "results: $(DEMO_DIR)/eval/results.md, videos in $(DEMO_DIR)/eval/videos/"

libero-spatial: $(STAMP) ## LIBERO-Spatial: scripted demonstrations -> Stage 0 -> evaluation on the suite's initial states
	@echo "profile: $(PROFILE) ($(if $(filter command line,$(origin PROFILE)),set on the command line,$(if $(filter gpu,$(PROFILE)),CUDA is available,no CUDA device: the CPU profile; PROFILE=gpu on a GPU machine)))"
	$(BIN)/vista-demos data=libero_spatial demos.per_task=$(LIBERO_DEMOS) data.path=$(LIBERO_DIR)/store
	$(BIN)/vista-train data=libero_spatial trainer=$(if $(filter gpu,$(PROFILE)),gpu,cpu) profile=$(PROFILE) logger=csv data.path=$(LIBERO_DIR)/store hydra.run.dir=$(LIBERO_DIR)/train $(TRAIN_ARGS)
	$(BIN)/vista-eval policy=$(LIBERO_DIR)/train/policy eval=libero $(if $(filter cpu,$(PROFILE)),eval.episodes_per_task=10,) hydra.run.dir=$(LIBERO_DIR)/eval $(EVAL_ARGS)

bench: $(STAMP) ## run every script in benchmarks/ and write benchmarks/results.md
	$(BIN)/python benchmarks/run_all.py

clean: ## remove run outputs (not .venv, not data)
	rm -rf outputs multirun benchmarks/out
